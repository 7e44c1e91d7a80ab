"""The table object of the study's reports, :class:`ReportTable` (display
layout for HTML / PDF, long-form data layout for CSV, flagged cells), and the
cell formatting every table builder shares: joint and rotation labels, task
labels, clinical offsets (angle − offset), numbers with a real minus sign,
mean (SD) cells and the normal-range-of-motion flag test.

The builders are in :mod:`.tables` and :mod:`.tables_ranges`.
"""
from __future__ import annotations

import html
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app import __version__
from app.core.files.tables import write_csv
from app.core.kinematics.angles import CLINICAL
from app.core.study import ranges as study
from app.core.study.tasks import task_labels

JOINT_SYMBOL = {
    "shoulder_phi": ("shoulder", "φ"), "shoulder_theta": ("shoulder", "θ"), "shoulder_psi": ("shoulder", "ψ"),
    "elbow_phi": ("elbow", "φ"), "elbow_psi": ("elbow", "ψ − 90°"),
    "wrist_phi": ("wrist", "φ"), "wrist_theta": ("wrist", "θ"), "wrist_psi": ("wrist", "ψ"),
    "shoulder_plane_of_elevation": ("shoulder", "plane of elevation"), "shoulder_elevation": ("shoulder", "elevation"),
    "shoulder_axial_rotation": ("shoulder", "axial rotation"), "elbow_flexion": ("elbow", "flexion"),
    "elbow_carrying_angle": ("elbow", "carrying angle"), "elbow_pronation": ("elbow", "pronation − 90°"),
    "wrist_flexion": ("wrist", "flexion"), "wrist_deviation": ("wrist", "deviation"),
    "wrist_rotation": ("wrist", "rotation"),
}

_NUMERIC = re.compile(r"^[−+\-]?\d")
UNIT_SYMBOL = {"degrees": "°", "mm": "mm"}
#: Headers of count columns: no unit is added to them.
_COUNTS = ("samples", "trials", "subjects", "points", "n", "frames", "gaps", "filled", "n_subjects")
#: A table wider than this (:meth:`ReportTable.html_width_px`, 7 px a character at the page's 12 px) is stacked (one block per row) on a screen under 1000 px (class
#: ``stack``); one of :data:`STACK_COLUMNS_PHONE` columns or more under 600 px (class ``stack-phone``).
STACK_WIDTH_PX = 740
STACK_COLUMNS_PHONE = 5
UNMEASURED_NOTE = "— = not measurable with this marker set (see the note on the marker set)"
FLAG_NOTE = ("* = beyond the normal range of motion (thesis Table 2.1, mean + 2 SD) — a hint of a "
             "tracking error")


def task_label(task: str) -> str:
    return task_labels().get(task, task)


def plural(n: int, word: str, many: str | None = None) -> str:
    """'1 subject', '3 subjects' ('1 task take', '2 task takes')."""
    return f"{n} {word if n == 1 else (many or word + 's')}"


def rotation_label(col: str) -> str:
    """'shoulder φ: flexion (+) / extension (−)'."""
    joint, sym = JOINT_SYMBOL.get(col, ("", col))
    pos, neg, _ = CLINICAL.get(col, ("+", "−", 0.0))
    return f"{joint} {sym}: {pos} (+) / {neg} (−)".strip()


def clinical_offset(col: str) -> float:
    return CLINICAL.get(col, ("", "", 0.0))[2]


def fmt(x, digits: int = 1) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    if isinstance(x, (int, np.integer)):
        return str(int(x)).replace("-", "−")
    s = f"{float(x):.{digits}f}"
    if float(s) == 0.0:
        s = s.lstrip("-")                # no "−0.0"
    return s.replace("-", "−")


def fmt_msd(m, sd, digits: int = 1) -> str:
    if m is None or not np.isfinite(m):
        return "—"
    return f"{fmt(m, digits)} ({fmt(sd, digits)})" if sd is not None and np.isfinite(sd) else fmt(m, digits)


def normal_text(col: str) -> str:
    """Normal range of motion as 'ext 62.3 / flex 166.7' clinical limits '−62.3 … 166.7'."""
    if col not in study.NORMAL_ROM:
        return "—"
    pos, _, neg, _ = study.NORMAL_ROM[col]
    return f"{fmt(-neg)} … {fmt(pos)}"


def outside_normal(col: str, lo_clin=None, hi_clin=None) -> tuple[bool, bool]:
    lim = study.normal_limits(col)
    if lim is None:
        return False, False
    return (lo_clin is not None and np.isfinite(lo_clin) and lo_clin < lim[0],
            hi_clin is not None and np.isfinite(hi_clin) and hi_clin > lim[1])


# --------------------------------------------------------------------------
# the table object
# --------------------------------------------------------------------------
@dataclass
class ReportTable:
    key: str                              # file stem of its CSV
    title: str
    columns: list[str]
    rows: list[list]                      # display cells (str or numbers)
    units: str = "degrees"
    notes: list[str] = field(default_factory=list)
    flags: set = field(default_factory=set)          # {(row, col)} display cells flagged
    data_header: list[str] | None = None  # long-form CSV layout (None = the display layout)
    data_rows: list[list] | None = None
    convention: str | None = None         # convention text, when angles
    in_document: bool = True              # False: CSV only (too long for a page)
    digits: int = 4

    @property
    def align(self) -> list[str]:
        """'l' or 'r' per column: right for columns of numbers."""
        out = []
        for c in range(len(self.columns)):
            vals = [self.cell(r, c) for r in range(len(self.rows))]
            vals = [v for v in vals if v not in ("", "—")]
            num = sum(1 for v in vals if _NUMERIC.match(v))
            out.append("r" if vals and num >= 0.6 * len(vals) and c > 0 else "l")
        return out

    @property
    def header(self) -> list[str]:
        """The column headers as shown, with the unit on each column of
        numbers when the table has one unit ("min (°)", "ΔX (mm)")."""
        u = UNIT_SYMBOL.get(self.units)
        if u is None:
            return list(self.columns)
        out = []
        for name, a in zip(self.columns, self.align):
            last = name.split("\n")[-1].strip()
            if a == "r" and "(" not in name and "%" not in name and last not in _COUNTS:
                name = f"{name} ({u})"
            out.append(name)
        return out

    def cell(self, r: int, c: int) -> str:
        v = self.rows[r][c]
        s = v if isinstance(v, str) else fmt(v)
        return s + "*" if (r, c) in self.flags else s

    def comments(self) -> list[str]:
        out = [f"armcap {__version__}: {self.title}", f"units: {self.units}"]
        if self.convention:
            out.append(f"convention: {self.convention}")
        out += list(self.notes)
        if self.flags:
            out.append(FLAG_NOTE.replace("* = ", "outside_normal_rom = 1: "))
        return out

    def write_csv(self, path, overwrite: bool = False) -> Path:
        from app.core.formats.export import check_targets
        path = Path(path)
        check_targets([path], overwrite)
        if self.data_header is not None:
            header, rows = self.data_header, self.data_rows or []
        else:
            header, rows = self.columns, [[self.cell(r, c) for c in range(len(self.columns))]
                                          for r in range(len(self.rows))]
        write_csv(path, header, rows, self.comments(), digits=self.digits)
        return path

    def html_width_px(self) -> int:
        """The table's narrowest width in the HTML with its headers wrapped at their spaces and
        text wrapped to 24 characters: per column its longest header word or cell (at most 24
        characters), 7 px a character, plus the padding."""
        words = [max((len(w) for w in h.split()), default=0) for h in self.header]
        return sum(max([words[c]] + [min(len(self.cell(r, c)), 24) for r in range(len(self.rows))]) * 7 + 14
                   for c in range(len(self.columns)))

    def to_html(self, table_id: str | None = None, csv_href: str | None = None) -> str:
        """The table in its own box (``div.table-wrap``); a two-column setting /
        value table wraps its values (class ``kv``); a table of
        more than :data:`STACK_WIDTH_PX` wide (class ``stack``; on a phone
        :data:`STACK_COLUMNS_PHONE`, class ``stack-phone``) is shown on a
        narrow screen as one block per row, each cell headed by its column
        (``data-label``); ``csv_href`` adds a link to the table's CSV in the caption."""
        kv = self.columns == ["setting", "value"]
        stack = self.html_width_px() > STACK_WIDTH_PX
        link = f' <a class="csv" href="{html.escape(csv_href)}">CSV</a>' if csv_href else ""
        cls = ("data" + (" kv" if kv else "") + (" stack" if stack else "")
               + (" stack-phone" if len(self.columns) >= STACK_COLUMNS_PHONE else ""))
        h = [f'<div class="table-wrap"><table class="{cls}" id="{html.escape(table_id or self.key)}">',
             f"<caption>{html.escape(self.title)}{link}</caption><thead><tr>"]
        al = self.align
        h += [f'<th class="{a}">{html.escape(c).replace(chr(10), "<br>")}</th>' for c, a in zip(self.header, al)]
        h.append("</tr></thead><tbody>")
        labels = [html.escape(c.replace("\n", " "), quote=True) for c in self.header]
        for r in range(len(self.rows)):
            h.append("<tr>")
            for c in range(len(self.columns)):
                cls = f'{al[c]} flag' if (r, c) in self.flags else al[c]
                h.append(f'<td class="{cls}" data-label="{labels[c]}">{html.escape(self.cell(r, c))}</td>')
            h.append("</tr>")
        h.append("</tbody></table></div>")
        notes = list(self.notes) + ([FLAG_NOTE] if self.flags else [])
        if self.convention:
            notes.append(f"Convention — {self.convention}")
        if notes:
            h.append('<p class="notes">' + "<br>".join(html.escape(n) for n in notes) + "</p>")
        return "".join(h)


def blank_unmeasurable(t: ReportTable, reasons: dict) -> bool:
    """Show the rotations a marker set cannot measure (``reasons``: column ->
    why, :func:`app.core.kinematics.angles.unmeasurable_columns`) as "—" in a display
    table: a row whose joint and symbol name such a rotation (its values, not
    its reference columns "normal ROM" / "thesis …"), or a column headed by
    one.  Flags there are dropped and :data:`UNMEASURED_NOTE` is added once.
    The CSV data layout keeps the computed numbers.  Returns whether any
    cell was blanked."""
    syms = {JOINT_SYMBOL[c]: c for c in reasons if c in JOINT_SYMBOL}
    names = {" ".join(k) for k in syms}
    keep = [c for c, h in enumerate(t.columns) if h.startswith(("normal ROM", "thesis", "+ / −"))]
    hit = False
    for r, row in enumerate(t.rows):
        if len(row) >= 3 and (row[0], row[1]) in syms:
            for c in range(2, len(row)):
                if c not in keep:
                    row[c] = "—"
                    t.flags.discard((r, c))
            hit = True
    for c, h in enumerate(t.columns):
        if h in names:
            for r, row in enumerate(t.rows):
                row[c] = "—"
                t.flags.discard((r, c))
            hit = True
    if hit and UNMEASURED_NOTE not in t.notes:
        t.notes.append(UNMEASURED_NOTE)
    return hit
