"""Data exports of a processed trial: CSV, C3D, OpenSim TRC / MOT, DLTdv8.

Every writer is atomic and refuses to replace an existing file unless
``overwrite=True`` (the CLI's ``--force``), naming the file.

Samples.  A trial holds F processed camera-1 frames, usually every k-th
frame.  C3D, TRC and MOT need a uniform rate, so their rows are the
uniform grid ``frames[0], frames[0] + k, …, frames[-1]`` (k = trial.json
``every``, or the gcd of the frame steps) at ``fps / k`` samples per
second; a grid frame that was not processed is a gap.  DLTdv8 puts one row
per *video* frame (rows 0 … last frame of camera 1), NaN where nothing was
digitised.

Conventions per format:

* CSV: armcap's own (docs/FORMATS.md), ``#`` lines with units and convention.
* C3D (ezc3d): points labelled ``1`` … ``7`` with the marker names as
  descriptions, units ``mm``, rate = sample rate, no analog channels.  A gap
  is an invalid sample (residual −1, coordinates 0, as the C3D format
  prescribes); a gap-filled sample has residual 0 (the C3D mark for a point
  not measured directly) and is listed in ``ARMCAP:FILLED`` (2 × n:
  sample index (0-based), marker number); measured samples carry the
  reprojection residual in *pixels* (``ARMCAP:RESIDUAL_UNITS``), quantised
  by ``POINT:SCALE``.  ``ARMCAP:FRAMES`` gives the camera-1 frame of each
  sample.
* TRC (OpenSim): tab-separated, PathFileType 4, markers ``M1_trunk1`` …,
  ``NaN`` where a marker is missing.  MOT (OpenSim storage): ``inDegrees=yes``,
  the angle columns and the 0/1 flag columns.
* DLTdv8: ``<prefix>xypts.csv`` (``pt1_cam1_X,pt1_cam1_Y,pt1_cam2_X,…``),
  ``xyzpts.csv``, ``xyzres.csv``, ``offsets.csv`` (``cam1_offset,…``, one row
  per frame) and ``<prefix>dltcoefs.csv`` (11 rows × cameras).  DLTdv counts
  pixels from 1 with the image origin at the *lower* left, so X = u + 1 and
  Y = H − v (H = image height from the calibration); the coefficients are
  converted to match, so DLTdv's own reconstruction of xypts gives xyzpts.
"""
from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from app import __version__
from app.core.errors import ArmcapError, InputFileError
from app.core.files.atomic import atomic_target, atomic_write_text
from app.core.files.tables import fmt, pairing_comment, write_csv
from app.core.formats.results import write_angles, write_points3d, write_summary
from app.core.kinematics.angles import FLAG_COLUMNS
from app.core.kinematics.markers import MARKER_NAMES

FORMATS = ("csv", "c3d", "trc", "dltdv")
TRC_NAMES = [f"M{k}_{MARKER_NAMES[k].replace(' ', '')}" for k in sorted(MARKER_NAMES)]


# --------------------------------------------------------------------------
# common
# --------------------------------------------------------------------------
def check_targets(paths, overwrite: bool) -> None:
    """Refuse (ArmcapError naming the file) when a target exists and
    ``overwrite`` is False."""
    if overwrite:
        return
    for p in paths:
        p = Path(p)
        if p.exists():
            raise ArmcapError(f"{p} already exists; add --force to replace it")


def stem_of(trial) -> str:
    """File-name stem of a trial: 'S01_drinking_1'."""
    parts = [str(x) for x in (trial.subject, trial.task, trial.trial) if str(x)]
    return "_".join(parts).replace("/", "_").replace(" ", "_") or "trial"


@dataclass
class Grid:
    frames: np.ndarray          # (G,) camera-1 frames of the uniform grid
    index: np.ndarray           # (F,) grid row of each processed sample
    step: int                   # camera frames per sample
    rate_hz: float
    time_s: np.ndarray          # (G,)


def uniform_grid(trial) -> Grid:
    """The uniform sample grid covering the trial's processed frames."""
    fr = np.asarray(trial.frames, np.int64)
    if not len(fr):
        raise ArmcapError(f"trial {trial.id} has no processed frames")
    d = np.diff(fr)
    step = int(trial.meta.get("every") or 0) or (int(np.gcd.reduce(d)) if len(d) else 1)
    if len(d) and np.any(d % step):
        step = int(np.gcd.reduce(d))
    step = max(step, 1)
    grid = np.arange(fr[0], fr[-1] + 1, step, dtype=np.int64)
    index = ((fr - fr[0]) // step).astype(int)
    return Grid(grid, index, step, trial.fps / step, _time_of(trial, grid))


def _time_of(trial, frames: np.ndarray) -> np.ndarray:
    """Seconds of camera-1 frames on the trial's own time axis (angles.csv time_s)."""
    if len(trial.angle_frames):
        return trial.time_s[0] + (np.asarray(frames) - trial.angle_frames[0]) / trial.fps
    return (np.asarray(frames) - frames[0]) / trial.fps


def _on_grid(values: np.ndarray, grid: Grid, fill=np.nan) -> np.ndarray:
    out = np.full((len(grid.frames),) + values.shape[1:], fill, dtype=np.result_type(values, type(fill)))
    out[grid.index] = values
    return out


def _source_comment(trial) -> str:
    return f"source: {trial.path} (trial {trial.id}); exported by armcap {__version__}"


# --------------------------------------------------------------------------
# CSV
# --------------------------------------------------------------------------
def export_csv(trial, outdir, overwrite: bool = False) -> list[Path]:
    """armcap CSVs of a trial in ``outdir``: camera<k>_points2d.csv (2-D per
    camera, when tracks exist), points3d.csv, angles.csv,
    angles_corrected.csv (when present) and ranges.csv (range and arc over
    the task window)."""
    from app.core.study.ranges import trial_ranges
    out = Path(outdir)
    targets = [out / f"camera{t.camera}_points2d.csv" for t in trial.tracks]
    targets += [out / "points3d.csv", out / "angles.csv", out / "ranges.csv"]
    if trial.angles_corrected is not None:
        targets.append(out / "angles_corrected.csv")
    check_targets(targets, overwrite)
    src = _source_comment(trial)
    offs = trial.offsets
    for t in trial.tracks:
        rows = []
        for i, f in enumerate(t.frames):
            for m in range(t.uv.shape[1]):
                if t.status[i, m] == "" and not np.isfinite(t.uv[i, m]).all():
                    continue
                rows.append([int(f), m + 1, t.uv[i, m, 0], t.uv[i, m, 1], t.status[i, m], t.confidence[i, m]])
        off = offs[t.camera - 1] if t.camera - 1 < len(offs) else 0
        ratios = list((trial.meta or {}).get("ratios") or [])
        ratio = float(ratios[t.camera - 1]) if t.camera - 1 < len(ratios) and ratios[t.camera - 1] else 1.0
        write_csv(out / f"camera{t.camera}_points2d.csv",
                  ["frame", "marker", "u_px", "v_px", "status", "confidence"], rows,
                  [f"armcap {__version__} 2-D marker positions, camera {t.camera}",
                   "units: pixels; u = column to the right, v = row down, origin at the top-left pixel's centre",
                   f"frame = this camera's own frame index = camera-1 frame{'' if ratio == 1 else f' x {ratio:g}'} "
                   f"+ {off}",
                   pairing_comment(off, ratio),
                   "status: seeded/tracked/missing/edited/filled; NaN = no position", src], digits=3)
    rec = SimpleNamespace(xyz=trial.points, residual_px=trial.residual_px, n_cameras=trial.n_cameras)
    write_points3d(out / "points3d.csv", trial.frames, rec, units=trial.units, filled=trial.filled,
                   extra_comments=[src])
    write_angles(out / "angles.csv", trial.angle_frames, trial.time_s, trial.angles, [src])
    s, e = trial.window()
    corr = None
    if trial.angles_corrected is not None:
        write_angles(out / "angles_corrected.csv", trial.angle_frames, trial.time_s, trial.angles_corrected, [src])
        corr = trial_ranges(trial.angles_corrected, s, e)
    write_summary(out / "ranges.csv", trial_ranges(trial.angles, s, e), trial.angles.description,
                  [src, f"task window: samples {s}..{e} (camera-1 frames "
                        f"{trial.meta.get('start_frame')}..{trial.meta.get('end_frame')})"], corrected=corr)
    return targets


# --------------------------------------------------------------------------
# C3D
# --------------------------------------------------------------------------
_SCALES = (0.001, 0.01, 0.1, 1.0, 10.0)


def export_c3d(trial, path, overwrite: bool = False) -> Path:
    """A C3D file of the seven markers (see the module notes)."""
    import ezc3d
    path = Path(path)
    check_targets([path], overwrite)
    g = uniform_grid(trial)
    G, M = len(g.frames), trial.points.shape[1]
    xyz = _on_grid(trial.points, g)
    res = _on_grid(trial.residual_px, g)
    filled = _on_grid(trial.filled.astype(float), g, 0.0) > 0
    ncam = _on_grid(trial.n_cameras.astype(float), g, 0.0).astype(int)
    valid = np.all(np.isfinite(xyz), axis=-1)
    finite_res = res[valid & ~filled & np.isfinite(res)]
    rmax = float(finite_res.max()) if len(finite_res) else 0.0
    scale = next((s for s in _SCALES if 255 * s >= rmax), _SCALES[-1])
    r = np.where(np.isfinite(res), np.clip(res, 0, 255 * scale), scale)
    # a quarter step up: ezc3d stores int(residual / scale), so float error would truncate a step down
    r = (np.maximum(np.round(r / scale), 1.0) + 0.25) * scale      # measured: never 0
    r = np.where(filled, 0.0, r)
    r = np.where(valid, r, -1.0)
    pts = np.zeros((4, M, G))
    pts[:3] = np.where(valid[..., None], xyz, 0.0).transpose(2, 1, 0)
    pts[3] = 1.0
    masks = np.zeros((7, M, G), bool)
    for k in range(7):
        masks[k] = (ncam > k).T & valid.T
    c = ezc3d.c3d()
    p = c["parameters"]["POINT"]
    p["RATE"]["value"] = [float(g.rate_hz)]
    p["LABELS"]["value"] = [str(k + 1) for k in range(M)]
    own = _set_names(trial)
    p["DESCRIPTIONS"]["value"] = [own[k] if own and k < len(own) else MARKER_NAMES.get(k + 1, f"marker {k + 1}")
                                  for k in range(M)]
    p["UNITS"]["value"] = [trial.units]
    p["SCALE"]["value"] = [-float(scale)]
    c["data"]["points"] = pts
    c["data"]["meta_points"] = {"residuals": r.T[None].astype(float), "camera_masks": masks}
    if g.frames[0] % g.step == 0:
        c["header"]["points"]["first_frame"] = int(g.frames[0] // g.step)
    fi, fm = np.nonzero(filled)
    c.add_parameter("ARMCAP", "FRAMES", [int(f) for f in g.frames])
    c.add_parameter("ARMCAP", "FILLED", [[int(i) for i in fi] or [-1], [int(m) + 1 for m in fm] or [-1]])
    c.add_parameter("ARMCAP", "N_FILLED", [int(len(fi))])
    c.add_parameter("ARMCAP", "RESIDUAL_UNITS", ["px"])
    c.add_parameter("ARMCAP", "CAMERA_RATE", [float(trial.fps)])
    c.add_parameter("ARMCAP", "TRIAL", [trial.id])
    c.add_parameter("ARMCAP", "SOFTWARE", [f"armcap {__version__}"])
    c.add_parameter("ARMCAP", "NOTE", ["FILLED = (sample index 0-based, marker number) of gap-filled samples "
                                       "(-1,-1 = none); residual -1 = gap, 0 = gap-filled, else reprojection px"])
    with atomic_target(path) as tmp:
        c.write(str(tmp))
    return path


def read_c3d_filled(path) -> tuple[np.ndarray, np.ndarray]:
    """(sample index, marker number) arrays of ARMCAP:FILLED in an exported C3D."""
    import ezc3d
    c = ezc3d.c3d(str(path))
    v = np.asarray(c["parameters"]["ARMCAP"]["FILLED"]["value"], float).reshape(2, -1).astype(int)
    keep = v[0] >= 0
    return v[0][keep], v[1][keep]


# --------------------------------------------------------------------------
# OpenSim TRC / MOT
# --------------------------------------------------------------------------
def _cell(x, digits=5) -> str:
    return fmt(float(x), digits) if x is not None else "NaN"


def _set_names(trial) -> list[str] | None:
    """The marker names of the trial's own marker set (trial.json), if it records one."""
    ms = (getattr(trial, "meta", None) or {}).get("marker_set")
    return list(ms["markers"]) if isinstance(ms, dict) and ms.get("markers") else None


def marker_labels(trial, M: int) -> list[str]:
    """TRC labels ``M<k>_<name>`` from the trial's marker set (the arm's names before marker sets)."""
    own = _set_names(trial)
    if own and len(own) == M:
        return [f"M{k + 1}_{''.join(ch for ch in n if ch.isalnum()) or k + 1}" for k, n in enumerate(own)]
    return TRC_NAMES[:M] if M <= len(TRC_NAMES) else [f"M{k + 1}" for k in range(M)]


def export_trc(trial, path, overwrite: bool = False, missing: str = "NaN") -> Path:
    """OpenSim marker file (.trc) of the seven markers on the uniform grid."""
    path = Path(path)
    check_targets([path], overwrite)
    g = uniform_grid(trial)
    xyz = _on_grid(trial.points, g)
    M = xyz.shape[1]
    names = marker_labels(trial, M)
    b = io.StringIO()
    b.write(f"PathFileType\t4\t(X/Y/Z)\t{path.name}\n")
    b.write("DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n")
    b.write(f"{g.rate_hz:.6g}\t{trial.fps:.6g}\t{len(g.frames)}\t{M}\t{trial.units}\t{g.rate_hz:.6g}\t1\t"
            f"{len(g.frames)}\n")
    b.write("Frame#\tTime\t" + "\t".join(f"{n}\t\t" for n in names).rstrip("\t") + "\n")
    b.write("\t\t" + "\t".join(f"X{k + 1}\tY{k + 1}\tZ{k + 1}" for k in range(M)) + "\n")
    b.write("\n")
    for i in range(len(g.frames)):
        cells = [str(i + 1), f"{g.time_s[i]:.6f}"]
        for m in range(M):
            cells += [missing if not np.isfinite(v) else f"{v:.5f}" for v in xyz[i, m]]
        b.write("\t".join(cells) + "\n")
    atomic_write_text(path, b.getvalue())
    return path


def export_mot(trial, path, corrected: bool = False, overwrite: bool = False) -> Path:
    """OpenSim storage (.mot) of the joint angles (degrees) and their flags
    on the uniform grid."""
    ang = trial.angles_corrected if corrected else trial.angles
    if ang is None:
        raise ArmcapError(f"trial {trial.id} has no corrected angles (no standard-position take)")
    path = Path(path)
    check_targets([path], overwrite)
    g = uniform_grid(trial)
    # angle rows onto the grid by frame
    pos = {int(f): i for i, f in enumerate(g.frames)}
    rows_idx = np.array([pos.get(int(f), -1) for f in trial.angle_frames])
    keep = rows_idx >= 0
    vals = np.full((len(g.frames), len(ang.columns)), np.nan)
    vals[rows_idx[keep]] = ang.values[keep]
    flags = np.zeros((len(g.frames), len(FLAG_COLUMNS)), int)
    flags[:, FLAG_COLUMNS.index("missing")] = 1           # unprocessed grid frames are missing
    flags[rows_idx[keep]] = ang.flags_table()[keep]
    cols = ["time", *ang.columns, *FLAG_COLUMNS]
    b = io.StringIO()
    b.write(f"{path.stem}\nversion=1\nnRows={len(g.frames)}\nnColumns={len(cols)}\ninDegrees=yes\n")
    b.write(f"armcap {__version__} joint angles of trial {trial.id}"
            + (" (initial deviation subtracted)" if corrected else "") + "\n")
    b.write(f"convention: {ang.description}\n")
    b.write("flag columns: 1 = gimbal lock near / degenerate segment frame / marker missing / gap-filled\n")
    b.write("endheader\n")
    b.write("\t".join(cols) + "\n")
    for i in range(len(g.frames)):
        b.write("\t".join([f"{g.time_s[i]:.6f}", *[("NaN" if not np.isfinite(v) else f"{v:.5f}")
                                                 for v in vals[i]], *[str(int(f)) for f in flags[i]]]) + "\n")
    atomic_write_text(path, b.getvalue())
    return path


@dataclass
class TRCData:
    header: dict
    markers: list[str]
    frame_numbers: np.ndarray
    time_s: np.ndarray
    xyz: np.ndarray             # (F, N, 3), NaN where missing


def read_trc(path) -> TRCData:
    """Parse a TRC file (tab-separated; empty cells or NaN are missing)."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as err:
        raise InputFileError(f"cannot read TRC file ({err.strerror})", path) from None
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise InputFileError("not a TRC file (no PathFileType line)", path)
    keys = lines[1].split("\t")
    vals = lines[2].split("\t")
    if len(keys) != len(vals):
        raise InputFileError("TRC header keys and values differ in number", path, row=3)
    header = dict(zip(keys, vals))
    names = [n for n in lines[3].split("\t")[2:] if n.strip()]
    n = int(header["NumMarkers"])
    if len(names) != n:
        raise InputFileError(f"{len(names)} marker names but NumMarkers = {n}", path, row=4)
    data = [ln.split("\t") for ln in lines[5:] if ln.strip()]
    F = int(header["NumFrames"])
    if len(data) != F:
        raise InputFileError(f"{len(data)} data rows but NumFrames = {F} (truncated?)", path)
    arr = np.full((F, n, 3), np.nan)
    fr = np.zeros(F, int)
    t = np.zeros(F)
    for i, cells in enumerate(data):
        cells = cells + [""] * (2 + 3 * n - len(cells))
        fr[i] = int(cells[0])
        t[i] = float(cells[1])
        v = [float(c) if c.strip() and c.strip().lower() != "nan" else np.nan for c in cells[2:2 + 3 * n]]
        arr[i] = np.array(v).reshape(n, 3)
    return TRCData(header, names, fr, t, arr)


@dataclass
class MOTData:
    header: dict                # key=value lines before endheader
    text: list[str]             # other header lines
    columns: list[str]
    data: np.ndarray            # (nRows, nColumns)


def read_mot(path) -> MOTData:
    """Parse an OpenSim storage (.mot / .sto) file."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as err:
        raise InputFileError(f"cannot read MOT file ({err.strerror})", path) from None
    try:
        end = next(i for i, ln in enumerate(lines) if ln.strip().lower() == "endheader")
    except StopIteration:
        raise InputFileError("no 'endheader' line", path) from None
    header, text = {}, []
    for ln in lines[1:end]:
        if "=" in ln and " " not in ln.split("=", 1)[0]:
            k, v = ln.split("=", 1)
            header[k.strip()] = v.strip()
        else:
            text.append(ln)
    cols = lines[end + 1].split("\t")
    rows = [ln.split("\t") for ln in lines[end + 2:] if ln.strip()]
    data = np.array([[float(c) for c in r] for r in rows], float).reshape(-1, len(cols))
    if "nRows" in header and int(header["nRows"]) != len(data):
        raise InputFileError(f"{len(data)} rows but nRows = {header['nRows']} (truncated?)", path)
    return MOTData(header, text, cols, data)


# --------------------------------------------------------------------------
# DLTdv8
# --------------------------------------------------------------------------
def dltdv_coefficients(L: np.ndarray, height: float | None) -> np.ndarray:
    """armcap L (0-based pixels, v down) -> DLTdv's (1-based X, Y up from the
    bottom: X = u + 1, Y = H − v).  Without a height only the 1-based shift."""
    L = np.asarray(L, float).copy()
    out = L.copy()
    out[0:3] = L[0:3] + L[8:11]
    out[3] = L[3] + 1.0
    if height is not None:
        out[4:7] = height * L[8:11] - L[4:7]
        out[7] = height - L[7]
    return out


def export_dltdv(trial, outdir, prefix: str | None = None, overwrite: bool = False) -> list[Path]:
    """DLTdv8 project CSVs (see the module notes)."""
    out = Path(outdir)
    prefix = f"{stem_of(trial)}_" if prefix is None else prefix
    names = ["xypts.csv", "xyzpts.csv", "xyzres.csv", "offsets.csv", "dltcoefs.csv", "armcap.json"]
    targets = [out / f"{prefix}{n}" for n in names]
    check_targets(targets, overwrite)
    M = trial.points.shape[1]
    offs = trial.offsets
    C = max(len(trial.tracks), len(trial.calibrations), 2)
    offs = (list(offs) + [0] * C)[:C]
    heights = [(s[1] if s else None) for s in (trial.image_sizes + [None] * C)[:C]]
    last = int(trial.frames.max())
    for t in trial.tracks:
        if len(t.frames):
            last = max(last, int(t.frames.max()) - offs[t.camera - 1])
    N = last + 1
    rows = np.arange(N)
    xy = np.full((N, M, C, 2), np.nan)
    for t in trial.tracks:
        c = t.camera - 1
        if c >= C:
            continue
        r = t.frames - offs[c]
        ok = (r >= 0) & (r < N)
        uv = t.uv[ok]
        X = uv[..., 0] + 1.0
        Y = (heights[c] - uv[..., 1]) if heights[c] is not None else uv[..., 1] + 1.0
        xy[r[ok], :, c, 0] = X
        xy[r[ok], :, c, 1] = Y
    xyz = np.full((N, M, 3), np.nan)
    res = np.full((N, M), np.nan)
    xyz[trial.frames] = trial.points
    res[trial.frames] = np.where(np.isfinite(trial.points[..., 0]), trial.residual_px, np.nan)

    def _csv(path, header, data):
        b = io.StringIO()
        w = csv.writer(b, lineterminator="\n")
        w.writerow(header)
        for row in data:
            w.writerow(["NaN" if not np.isfinite(v) else f"{v:.6f}" for v in row])
        atomic_write_text(path, b.getvalue())

    _csv(targets[0], [f"pt{m + 1}_cam{c + 1}_{a}" for m in range(M) for c in range(C) for a in "XY"],
         xy.reshape(N, -1))
    _csv(targets[1], [f"pt{m + 1}_{a}" for m in range(M) for a in "XYZ"], xyz.reshape(N, -1))
    _csv(targets[2], [f"pt{m + 1}_dltres" for m in range(M)], res)
    b = io.StringIO()
    b.write(",".join(f"cam{c + 1}_offset" for c in range(C)) + "\n")
    b.write("".join(",".join(str(int(o)) for o in offs) + "\n" for _ in rows))
    atomic_write_text(targets[3], b.getvalue())
    if trial.calibrations:
        coefs = np.column_stack([dltdv_coefficients(cal.L, heights[k]) for k, cal in enumerate(trial.calibrations)])
        atomic_write_text(targets[4], "".join(",".join(f"{v:.10g}" for v in row) + "\n" for row in coefs))
    else:
        targets.remove(targets[4])
    info = {"software": f"armcap {__version__}", "trial": trial.id, "source": str(trial.path),
            "rows": "one per camera-1 video frame, row r = frame r (0-based)",
            "pixels": "X = u + 1 (1-based); Y = H - v (origin lower left) where H is known, else v + 1",
            "image_heights": heights, "offsets": offs,
            "offsets_meaning": "camera k's frame = camera-1 frame + offset k (DLTdv: row n holds camera k's "
                               "frame n + offset)",
            "dlt_coefficients": "converted to the DLTdv pixel convention above",
            "xyz_units": trial.units, "residuals": "RMS reprojection distance, armcap pixels",
            "filled": [[int(trial.frames[i]), int(m) + 1] for i, m in zip(*np.nonzero(trial.filled))]}
    atomic_write_text(out / f"{prefix}armcap.json", json.dumps(info, indent=1) + "\n")
    return targets


# --------------------------------------------------------------------------
# one trial, chosen formats
# --------------------------------------------------------------------------
def export_trial(trial, outdir, formats, overwrite: bool = False, kept: list | None = None) -> list[Path]:
    """Write ``formats`` (subset of FORMATS) of ``trial`` into ``outdir`` as one
    transaction (:func:`app.core.files.transaction.write_outputs`): the folder holds
    the old export or the new one, never a mixture; with ``overwrite`` the previous
    export's files of these formats that this one does not write are removed, and its
    files of other formats are kept (``kept`` gets their relative paths)."""
    from app.core.files.transaction import write_outputs
    bad = [f for f in formats if f not in FORMATS]
    if bad:
        raise ArmcapError(f"unknown export format(s) {', '.join(bad)}; choose from {', '.join(FORMATS)}")
    check_exportable(trial, formats)
    written, _ = write_outputs(outdir, overwrite, lambda d: (_export_into(trial, d, formats), False),
                               keep=lambda name: format_of(name) not in formats, kept=kept)
    return written


#: The DLTdv8 files' name endings (their prefix is the trial's stem).
DLTDV_ENDINGS = ("_xypts.csv", "_xyzpts.csv", "_xyzres.csv", "_offsets.csv", "_dltcoefs.csv", "_armcap.json")


def format_of(name: str) -> str | None:
    """The export format (``csv``, ``c3d``, ``trc``, ``dltdv``) a file of an export folder belongs to,
    from its relative path; None for a file no export writes."""
    base = Path(name).name
    if base.endswith(DLTDV_ENDINGS):
        return "dltdv"
    if base.endswith(".c3d"):
        return "c3d"
    if base.endswith((".trc", ".mot")):
        return "trc"
    if base.endswith(".csv"):
        return "csv"
    return None


def check_exportable(trial, formats) -> None:
    """Refuse (one line) a trial folder that holds some cameras' 2-D tracks but
    not every camera's (csv, dltdv would write NaN columns in their place); a
    folder without any 2-D tracks exports its 3-D data only."""
    if not any(f in formats for f in ("csv", "dltdv")) or not trial.tracks:
        return
    n = max(len(getattr(trial, "calibrations", []) or []), len((trial.meta or {}).get("calibrations") or []),
            len((trial.meta or {}).get("videos") or []))
    have = {t.camera for t in (trial.tracks or [])}
    missing = [k for k in range(1, n + 1) if k not in have]
    if missing:
        raise InputFileError(f"camera{missing[0]}_tracks.csv is missing (the trial has {n} cameras); process the "
                             "trial again or copy the file back", Path(trial.path))


def _export_into(trial, out: Path, formats) -> list[Path]:
    """The export's files written into ``out`` (a fresh staging folder)."""
    overwrite = True
    stem = stem_of(trial)
    written: list[Path] = []
    if "csv" in formats:
        written += export_csv(trial, out, overwrite)
    if "c3d" in formats:
        written.append(export_c3d(trial, out / f"{stem}.c3d", overwrite))
    if "trc" in formats:
        written.append(export_trc(trial, out / f"{stem}.trc", overwrite))
        written.append(export_mot(trial, out / f"{stem}.mot", overwrite=overwrite))
        if trial.angles_corrected is not None:
            written.append(export_mot(trial, out / f"{stem}_corrected.mot", corrected=True, overwrite=overwrite))
    if "dltdv" in formats:
        written += export_dltdv(trial, out, overwrite=overwrite)
    return written


def export_trial_job(job: dict) -> list[str]:
    """Process-pool entry point: {'path', 'outdir', 'formats', 'overwrite'} -> written paths."""
    from app.core.formats.trial_folder import read_trial
    trial = read_trial(job["path"])
    return [str(p) for p in export_trial(trial, job["outdir"], job["formats"], job.get("overwrite", False))]


def export_into_job(job: dict) -> list[str]:
    """Process-pool entry point of a whole study's export: one trial ({'path', 'outdir', 'formats',
    'stage'}) written into its folder ``outdir`` inside the study export's staging folder ``stage``
    (the transaction of the whole export: :func:`app.core.files.transaction.write_outputs`).
    Nothing is written once the staging folder is gone (the export was stopped)."""
    from app.core.formats.trial_folder import read_trial
    trial = read_trial(job["path"])
    check_exportable(trial, job["formats"])
    if not Path(job["stage"]).is_dir():
        raise ArmcapError("the export was stopped; nothing written")
    out = Path(job["outdir"])
    out.mkdir(parents=True, exist_ok=True)
    return [str(p) for p in _export_into(trial, out, job["formats"])]
