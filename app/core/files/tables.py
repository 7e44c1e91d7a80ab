"""CSV input and output with messages that name the file, row and column.

Input policy (explicit, not locale-dependent): fields are separated by
commas, the decimal mark is a point.  A comma decimal (``12,5``) is refused
with a message saying so, never guessed.  Lines starting with ``#`` are
comments (armcap writes units and conventions there).  Empty cells and the
literal ``NaN`` are missing values where a reader allows them.

Output: every file armcap writes starts with ``#`` lines giving units and
conventions, then one header line, and is written atomically.
"""
from __future__ import annotations

import csv
import io
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from app.core.errors import InputFileError
from app.core.files.atomic import atomic_write

UNIT_TO_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0}
_COMMA_DECIMAL = re.compile(r"^[+-]?\d+,\d+$")
#: Plausible size of a control frame, mm (the thesis's field was 800 mm).
FRAME_EXTENT_MM = (20.0, 5000.0)


@dataclass
class Table:
    path: Path
    header: list[str]
    rows: list[list[str]]
    row_numbers: list[int]       # 1-based line numbers in the file
    comments: list[str]


def read_table(path, expected: list[str] | None = None, allow_extra: bool = False,
               what: str = "table") -> Table:
    """Read a CSV; check its header against ``expected`` (exact names, in
    order; with ``allow_extra`` further columns may follow) and every row's
    column count."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise InputFileError(f"{what} file not found", path) from None
    except OSError as err:
        raise InputFileError(f"cannot read {what} file ({err.strerror})", path) from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputFileError(f"not a text file (expected a CSV {what})", path) from None
    comments, lines = [], []
    for i, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        if line.lstrip().startswith("#"):
            comments.append(line.lstrip()[1:].strip())
            continue
        lines.append((i, line))
    if not lines:
        raise InputFileError(f"empty {what} file (no header line)", path)
    first_no, first = lines[0]
    if ";" in first and "," not in first:
        raise InputFileError("fields are separated by ';' — armcap reads comma-separated files with a "
                             "decimal point (re-export the file as CSV with '.' decimals)", path, row=first_no)
    if "\t" in first and "," not in first:
        raise InputFileError("fields are separated by tabs — armcap reads comma-separated files with a "
                             "decimal point (re-export the file as CSV, or replace the tabs by commas)",
                             path, row=first_no)
    header = [h.strip() for h in next(csv.reader([first]))]
    if expected is not None:
        got = header[: len(expected)] if allow_extra else header
        if [h.lower() for h in got] != [e.lower() for e in expected] or (not allow_extra and len(header) != len(expected)):
            raise InputFileError(f"header is '{','.join(header)}'; expected '{','.join(expected)}'"
                                 + (" (further columns may follow)" if allow_extra else ""), path, row=first_no)
    rows, numbers = [], []
    for no, line in lines[1:]:
        cells = [c.strip() for c in next(csv.reader([line]))]
        if len(cells) != len(header):
            hint = ""
            if len(cells) > len(header) and any(re.fullmatch(r"\d+", c) for c in cells[1:]):
                hint = " — a comma used as decimal mark? armcap needs '.' decimals"
            raise InputFileError(f"{len(cells)} fields, the header has {len(header)}{hint}", path, row=no)
        rows.append(cells)
        numbers.append(no)
    return Table(path, header, rows, numbers, comments)


def parse_float(cell: str, path, row: int, column: str, allow_missing: bool = False) -> float:
    """A number cell -> float, or a clear error naming the cell."""
    c = cell.strip()
    if c == "" or c.lower() in ("nan", "na"):
        if allow_missing:
            return math.nan
        raise InputFileError("missing value", path, row=row, column=column)
    if _COMMA_DECIMAL.match(c):
        raise InputFileError(f"'{c}' uses a comma as decimal mark; armcap needs a point ('{c.replace(',', '.')}')",
                             path, row=row, column=column)
    try:
        v = float(c)
    except ValueError:
        raise InputFileError(f"'{c}' is not a number", path, row=row, column=column) from None
    if math.isinf(v):
        raise InputFileError(f"'{c}' is not a finite number", path, row=row, column=column)
    return v


def parse_int(cell: str, path, row: int, column: str) -> int:
    v = parse_float(cell, path, row, column)
    if v != int(v):
        raise InputFileError(f"'{cell}' is not a whole number", path, row=row, column=column)
    return int(v)


def _units_from_header(header: list[str], path) -> str | None:
    units = set()
    for h in header[1:4]:
        m = re.fullmatch(r"[XYZ](?:_(mm|cm|m))?", h.strip(), flags=re.I)
        if not m:
            raise InputFileError(f"column '{h}' should be X, Y, Z or X_mm / X_cm / X_m", path, row=1)
        units.add(m.group(1).lower() if m.group(1) else None)
    if len(units) > 1:
        raise InputFileError("X, Y and Z columns give different units", path, row=1)
    return units.pop()


def read_control_points(path, units: str | None = None):
    """Control points ``name,X,Y,Z`` (or ``X_mm`` etc.) -> (names, xyz_mm (n, 3), source_units).

    ``units`` (mm|cm|m) is required to agree with header units where both
    are given; with neither, mm.  A frame whose size is implausible in those
    units (e.g. a 10 m frame read as mm) is refused with the likely cause.
    """
    path = Path(path)
    t = read_table(path, what="control-point")
    if len(t.header) != 4 or t.header[0].lower() != "name":
        raise InputFileError(f"header is '{','.join(t.header)}'; expected 'name,X,Y,Z' "
                             "(units by --units or as X_mm,Y_mm,Z_mm)", path, row=1)
    if not t.rows:
        raise InputFileError("holds a header but no control points; add a row name,X,Y,Z per control point",
                             path)
    hu = _units_from_header(t.header, path)
    if units is not None and units not in UNIT_TO_MM:
        raise InputFileError(f"unknown units '{units}' (use mm, cm or m)", path)
    if hu and units and hu != units:
        raise InputFileError(f"the header says {hu} but the units given are {units}", path, row=1)
    u = hu or units or "mm"
    names, xyz = [], []
    for cells, no in zip(t.rows, t.row_numbers):
        if not cells[0]:
            raise InputFileError("empty point name", path, row=no, column="name")
        names.append(cells[0])
        xyz.append([parse_float(c, path, no, t.header[k + 1]) for k, c in enumerate(cells[1:4])])
    xyz_mm = np.array(xyz, float).reshape(-1, 3) * UNIT_TO_MM[u]
    if len(xyz_mm) >= 2:
        extent = float(np.max(xyz_mm.max(axis=0) - xyz_mm.min(axis=0)))
        lo, hi = FRAME_EXTENT_MM
        if extent > hi:
            raise InputFileError(
                f"the control frame spans {extent / 1000:.1f} m when read as {u} — implausible for a "
                f"calibration frame; are the coordinates in {'mm' if u != 'mm' else 'a smaller unit'}? "
                "(give the units with --units or in the header, e.g. X_mm)", path)
        if 0 < extent < lo:
            raise InputFileError(
                f"the control frame spans only {extent:.1f} mm when read as {u}; are the coordinates in "
                "cm or m? (give the units with --units or in the header, e.g. X_cm)", path)
    return names, xyz_mm, u


def read_pixels(path):
    """Image coordinates ``name,u_px,v_px`` -> (names, uv (n, 2)); each name once."""
    t = read_table(path, ["name", "u_px", "v_px"], what="pixel")
    if not t.rows:
        raise InputFileError("holds a header but no points; add a row name,u_px,v_px per control point", path)
    names, uv = [], []
    rows_of: dict[str, int] = {}
    for cells, no in zip(t.rows, t.row_numbers):
        if not cells[0]:
            raise InputFileError("empty point name", path, row=no, column="name")
        if cells[0] in rows_of:
            raise InputFileError(f"point {cells[0]} is given twice (rows {rows_of[cells[0]]} and {no}); keep one row",
                                 path, row=no)
        rows_of[cells[0]] = no
        names.append(cells[0])
        uv.append([parse_float(cells[1], path, no, "u_px"), parse_float(cells[2], path, no, "v_px")])
    return names, np.array(uv, float).reshape(-1, 2)


def match_names(cp_names, px_names, cp_path, px_path):
    """Index array putting the pixel rows in control-point order; a clear
    error for names present in one file only."""
    missing = [n for n in cp_names if n not in px_names]
    extra = [n for n in px_names if n not in cp_names]
    if extra:
        raise InputFileError(f"point(s) {', '.join(extra)} have pixels but no 3-D coordinates in {cp_path}",
                             px_path)
    if missing:
        raise InputFileError(f"no pixel coordinates for control point(s) {', '.join(missing)}", px_path)
    dup = {n for n in px_names if px_names.count(n) > 1}
    if dup:
        raise InputFileError(f"point(s) {', '.join(sorted(dup))} appear twice", px_path)
    return np.array([px_names.index(n) for n in cp_names])


def marker_rows(table, path, n_markers: int):
    """``(frame, marker, cells, row number)`` of each row of a ``frame,marker,...``
    table; a marker outside 1..n_markers or a (frame, marker) given twice names its row."""
    seen = set()
    for cells, no in zip(table.rows, table.row_numbers):
        f = parse_int(cells[0], path, no, "frame")
        m = parse_int(cells[1], path, no, "marker")
        if not 1 <= m <= n_markers:
            raise InputFileError(f"marker {m} outside 1..{n_markers}", path, row=no, column="marker")
        if (f, m) in seen:
            raise InputFileError(f"frame {f} marker {m} appears twice", path, row=no)
        seen.add((f, m))
        yield f, m, cells, no


def rows_at(have_frames, values, want_frames) -> np.ndarray:
    """``values`` (rows for ``have_frames``) re-ordered onto ``want_frames``; NaN rows where absent."""
    out = np.full((len(want_frames),) + values.shape[1:], np.nan)
    pos = {int(f): i for i, f in enumerate(have_frames)}
    for i, f in enumerate(want_frames):
        j = pos.get(int(f))
        if j is not None:
            out[i] = values[j]
    return out


def read_points2d(path, n_markers: int = 7):
    """2-D marker file ``frame,marker,u_px,v_px[,status,confidence]`` ->
    (frames (F,) sorted, uv (F, n_markers, 2) NaN where absent, extra dict).

    Markers are numbered 1..n_markers.  Empty or NaN pixels are gaps.
    """
    t = read_table(path, ["frame", "marker", "u_px", "v_px"], allow_extra=True, what="2-D points")
    rec = {}
    for f, m, cells, no in marker_rows(t, path, n_markers):
        rec[(f, m)] = (parse_float(cells[2], path, no, "u_px", allow_missing=True),
                       parse_float(cells[3], path, no, "v_px", allow_missing=True))
    frames = np.array(sorted({f for f, _ in rec}), dtype=np.int64)
    uv = np.full((len(frames), n_markers, 2), np.nan)
    index = {f: i for i, f in enumerate(frames)}
    for (f, m), p in rec.items():
        uv[index[f], m - 1] = p
    return frames, uv


_PAIRING = re.compile(r"^pairing:.*\boffset\s+(-?\d+),\s*ratio\s+([0-9.eE+-]+)")


def pairing_comment(offset: int, ratio: float = 1.0) -> str:
    """The header line of a file with per-camera frame numbers that says how they
    pair with camera 1's: ``own frame = camera-1 frame × ratio + offset``."""
    return (f"pairing: this camera's frame = camera-1 frame x ratio + offset (offset {int(offset)}, "
            f"ratio {float(ratio):.10g})")


def read_pairing(comments) -> tuple[int, float] | None:
    """``(offset, ratio)`` from a file's ``#`` comments (see :func:`pairing_comment`), None when absent."""
    for c in comments:
        m = _PAIRING.match(c.strip())
        if m:
            return int(m.group(1)), float(m.group(2))
    return None


def points2d_on_camera1_frames(paths, data):
    """Per-camera 2-D files -> their frames as camera-1 frames.

    ``data``: per file ``(frames (F,), uv)`` as read.  A file whose header
    carries a pairing line (``camera<k>_tracks.csv``: this camera's frame =
    camera-1 frame × ratio + offset) is mapped back through it; files without
    one pair by frame number - unless they are armcap track files (their
    frames are the camera's own), which are refused: the pairing is unknown.
    Returns per file the camera-1 frames (F,) int64 (-1 where a frame falls
    between camera-1 frames)."""
    from app.core.errors import ArmcapError
    out = []
    pairings = []
    for p in paths:
        t = read_table(p, None, allow_extra=True, what="2-D points")
        pr = read_pairing(t.comments)
        own = any(c.startswith("armcap") and "2-D tracks of camera" in c for c in t.comments)
        if pr is None and own:
            raise ArmcapError(f"{p}: holds camera frame numbers without the pairing (offset, ratio) in its header "
                              "(written by an older armcap); process the trial again to pair its frames")
        pairings.append(pr)
    for (frames, _), pr in zip(data, pairings):
        if pr is None:
            out.append(np.asarray(frames, np.int64))
            continue
        off, ratio = pr
        x = (np.asarray(frames, float) - off) / ratio
        k = np.rint(x)
        out.append(np.where(np.abs(x - k) < 1e-6, k, -1).astype(np.int64))
    return out


def fmt(x, digits: int = 4) -> str:
    """Number -> CSV cell: literal NaN for missing, ints as ints."""
    if x is None:
        return "NaN"
    if isinstance(x, (bool, np.bool_)):
        return str(int(x))
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        if not np.isfinite(x):
            return "NaN"
        return f"{float(x):.{digits}f}"
    return str(x)


def write_csv(path, header: list[str], rows, comments: list[str] = (), digits: int = 4) -> None:
    """Atomic CSV with ``#`` comment lines (units, conventions) before the header."""
    buf = io.StringIO()
    for c in comments:
        buf.write(f"# {c}\n")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([fmt(x, digits) for x in r])
    with atomic_write(path) as f:
        f.write(buf.getvalue())
