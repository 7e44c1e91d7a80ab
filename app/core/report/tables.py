"""The study's tables as data, CSV and HTML (SPEC §7; thesis Tables 2.1,
4.1–4.3, 4.5–4.9 and Appendix C).

Every table is a :class:`ReportTable`: a display layout (rows of cells,
angles shown as their *clinical* value = angle − offset, so the elbow's ψ
appears as forearm rotation ψ − 90°, pronation +) for HTML and PDF, and a
long-form data layout for CSV that keeps the numbers exactly as
:mod:`app.core.study` computes them from the angle files (raw column values,
full precision, with the clinical offset given per row).  Values beyond the
normal range of motion (Table 2.1, mean + 2 SD) are flagged.

The numbers come from :mod:`app.core.study` and :mod:`app.core.erroranalysis`;
nothing here re-computes a range, a mean or an SD of its own.
"""
from __future__ import annotations

import html
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app import __version__
from app.core import erroranalysis as ea
from app.core import study
from app.core.angles import CLINICAL, CONVENTION_TEXT
from app.core.io.tables import write_csv
from app.core.synthetic.motions import TASK_LABELS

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

#: Thesis Table 4.9 (SPEC §7) as clinical (min, max, arc); forearm rotation:
#: supination 60 to pronation 40.
THESIS_REQUIRED = {
    "shoulder_phi": (5.0, 45.0, 40.0), "shoulder_theta": (-30.0, -5.0, 25.0), "shoulder_psi": (5.0, 25.0, 20.0),
    "elbow_phi": (70.0, 130.0, 60.0), "elbow_psi": (-60.0, 40.0, 100.0),
    "wrist_phi": (-35.0, 0.0, 35.0), "wrist_theta": (-5.0, 15.0, 20.0),
}

_NUMERIC = re.compile(r"^[−+\-]?\d")
FLAG_NOTE = ("* = beyond the normal range of motion (thesis Table 2.1, mean + 2 SD) — a hint of a "
             "tracking error")


def task_label(task: str) -> str:
    return TASK_LABELS.get(task, task)


def rotation_label(col: str) -> str:
    """'shoulder φ: flexion (+) / extension (−)'."""
    joint, sym = JOINT_SYMBOL.get(col, ("", col))
    pos, neg, _ = CLINICAL.get(col, ("+", "−", 0.0))
    return f"{joint} {sym}: {pos} (+) / {neg} (−)".strip()


def _off(col: str) -> float:
    return CLINICAL.get(col, ("", "", 0.0))[2]


def _f(x, digits: int = 1) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    if isinstance(x, (int, np.integer)):
        return str(int(x)).replace("-", "−")
    s = f"{float(x):.{digits}f}"
    if float(s) == 0.0:
        s = s.lstrip("-")                # no "−0.0"
    return s.replace("-", "−")


def _msd(m, sd, digits: int = 1) -> str:
    if m is None or not np.isfinite(m):
        return "—"
    return f"{_f(m, digits)} ({_f(sd, digits)})" if sd is not None and np.isfinite(sd) else _f(m, digits)


def normal_text(col: str) -> str:
    """Normal range of motion as 'ext 62.3 / flex 166.7' clinical limits '−62.3 … 166.7'."""
    if col not in study.NORMAL_ROM:
        return "—"
    pos, _, neg, _ = study.NORMAL_ROM[col]
    return f"{_f(-neg)} … {_f(pos)}"


def _outside(col: str, lo_clin=None, hi_clin=None) -> tuple[bool, bool]:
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

    def cell(self, r: int, c: int) -> str:
        v = self.rows[r][c]
        s = v if isinstance(v, str) else _f(v)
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
        from app.core.io.export import check_targets
        path = Path(path)
        check_targets([path], overwrite)
        if self.data_header is not None:
            header, rows = self.data_header, self.data_rows or []
        else:
            header, rows = self.columns, [[self.cell(r, c) for c in range(len(self.columns))]
                                          for r in range(len(self.rows))]
        write_csv(path, header, rows, self.comments(), digits=self.digits)
        return path

    def to_html(self) -> str:
        h = [f'<table class="data" id="{html.escape(self.key)}">',
             f"<caption>{html.escape(self.title)}</caption><thead><tr>"]
        al = self.align
        h += [f'<th class="{a}">{html.escape(c).replace(chr(10), "<br>")}</th>' for c, a in zip(self.columns, al)]
        h.append("</tr></thead><tbody>")
        for r in range(len(self.rows)):
            h.append("<tr>")
            for c in range(len(self.columns)):
                cls = f'{al[c]} flag' if (r, c) in self.flags else al[c]
                h.append(f'<td class="{cls}">{html.escape(self.cell(r, c))}</td>')
            h.append("</tr>")
        h.append("</tbody></table>")
        notes = list(self.notes) + ([FLAG_NOTE] if self.flags else [])
        if self.convention:
            notes.append(f"Convention — {self.convention}")
        if notes:
            h.append('<p class="notes">' + "<br>".join(html.escape(n) for n in notes) + "</p>")
        return "".join(h)


# --------------------------------------------------------------------------
# trials -> summaries (app.core.study)
# --------------------------------------------------------------------------
def summarise(trial) -> study.TrialSummary:
    """A :class:`~app.core.io.trial_io.TrialData` -> :class:`study.TrialSummary`
    over the task window (trial.json start_frame..end_frame), raw and
    corrected, with the 5–6 ruler error.  Performance time is
    (end_frame − start_frame) / fps in camera frames."""
    s, e = trial.window()
    d = np.diff(trial.angle_frames)
    sample_rate = trial.fps / (float(np.median(d)) if len(d) else 1.0)
    ts = study.summarise_trial(trial.subject, trial.task, trial.trial, trial.angles, sample_rate, s, e,
                               corrected=trial.angles_corrected, P=trial.points_at_angle_frames(),
                               ruler_mm=trial.ruler_mm)
    ts.performance_s = trial.performance_s()
    return ts


def _convention(trials) -> str:
    convs = {t.angles.convention for t in trials}
    return "; ".join(CONVENTION_TEXT.get(c, c) for c in sorted(convs))


# --------------------------------------------------------------------------
# range tables
# --------------------------------------------------------------------------
RANGE_DATA = ["rotation", "positive_means", "negative_means", "clinical_offset_deg", "min_deg", "max_deg",
              "arc_deg", "pronation_deg", "supination_deg", "outside_normal_rom", "n_samples"]


def trial_range_table(ts: study.TrialSummary, corrected: bool = False, convention: str | None = None) -> ReportTable:
    """Min, max and arc of each rotation over one trial's task window."""
    ranges = ts.ranges_corrected if corrected else ts.ranges
    label = "with initial deviation" if corrected else "raw"
    rows, flags, data = [], set(), []
    for r, rr in enumerate(ranges or []):
        off = _off(rr.column)
        joint, sym = JOINT_SYMBOL.get(rr.column, ("", rr.column))
        pos, neg, _ = CLINICAL[rr.column]
        lo, hi = rr.minimum - off, rr.maximum - off
        olo, ohi = _outside(rr.column, lo, hi)
        rows.append([joint, sym, f"{pos} / {neg}", lo, hi, rr.arc, normal_text(rr.column),
                     "yes" if rr.outside_normal else ""])
        if olo:
            flags.add((r, 3))
        if ohi:
            flags.add((r, 4))
        d = rr.as_row()
        data.append([d["rotation"], d["positive_means"], d["negative_means"], off, d["min_deg"], d["max_deg"],
                     d["arc_deg"], d["pronation_deg"], d["supination_deg"], d["outside_normal_rom"], d["n_samples"]])
    return ReportTable(
        key=f"trial_ranges_{'corrected' if corrected else 'raw'}",
        title=f"Range and arc, {ts.subject} {task_label(ts.task)} trial {ts.trial} ({label})",
        columns=["joint", "rotation", "+ / −", "min", "max", "arc", "normal ROM", "outside normal"],
        rows=rows, flags=flags, data_header=RANGE_DATA, data_rows=data, convention=convention,
        notes=["min / max shown as clinical values (angle − offset: forearm rotation = elbow ψ − 90°); "
               "the CSV keeps the raw angle values with the offset per row",
               "pronation = max(ψ − 90°, 0), supination = max(90° − ψ, 0) over the task (magnitudes)"])


def all_trials_table(summaries: list[study.TrialSummary], corrected: bool = False,
                     convention: str | None = None) -> ReportTable:
    """Every trial's range rows in one long CSV (not drawn in documents)."""
    data = []
    for ts in summaries:
        ranges = ts.ranges_corrected if corrected else ts.ranges
        if ranges is None:
            continue
        for rr in ranges:
            d = rr.as_row()
            data.append([f"{ts.subject}/{ts.task}/{ts.trial}", ts.subject, ts.task, ts.trial, d["rotation"],
                         d["positive_means"], d["negative_means"], _off(rr.column), d["min_deg"], d["max_deg"],
                         d["arc_deg"], d["pronation_deg"], d["supination_deg"], d["outside_normal_rom"],
                         d["n_samples"], ts.performance_s])
    header = ["trial_id", "subject", "task", "trial"] + RANGE_DATA + ["performance_s"]
    return ReportTable(key=f"trials_ranges_{'corrected' if corrected else 'raw'}",
                       title=f"Range and arc of every trial ({'with initial deviation' if corrected else 'raw'})",
                       columns=header, rows=[], data_header=header, data_rows=data, convention=convention,
                       in_document=False)


def _wide(rows_by_col: dict, tasks: list[str], stat) -> tuple[list, set]:
    """Rotation rows × (task min, max, arc) cells via ``stat(row) -> (m, sd)``."""
    rows, flags = [], set()
    for r, (col, per_task) in enumerate(rows_by_col.items()):
        joint, sym = JOINT_SYMBOL.get(col, ("", col))
        pos, neg, off = CLINICAL[col]
        line = [joint, sym, f"{pos} / {neg}"]
        for t_i, task in enumerate(tasks):
            row = per_task.get(task)
            for q_i, q in enumerate(("min_deg", "max_deg", "arc_deg")):
                if row is None:
                    line.append("—")
                    continue
                m, sd = stat(row, q)
                shift = 0.0 if q == "arc_deg" else off
                line.append(_msd(m - shift, sd))
                if q == "min_deg" and _outside(col, lo_clin=m - off)[0]:
                    flags.add((r, 3 + 3 * t_i + q_i))
                if q == "max_deg" and _outside(col, hi_clin=m - off)[1]:
                    flags.add((r, 3 + 3 * t_i + q_i))
        line.append(normal_text(col))
        rows.append(line)
    return rows, flags


def task_range_table(summaries, corrected: bool = False, convention: str | None = None) -> ReportTable:
    """Tables 4.1 (raw) / 4.2 (with initial deviation): per task, mean (SD)
    over subjects of each rotation's min, max and arc."""
    tt = study.task_table(summaries, corrected)
    tasks = list(dict.fromkeys(r["task"] for r in tt))
    by_col: dict = {}
    for r in tt:
        by_col.setdefault(r["rotation"], {})[r["task"]] = r
    rows, flags = _wide(by_col, tasks, lambda row, q: (row[f"{q}_mean"], row[f"{q}_sd"]))
    cols = ["joint", "rotation", "+ / −"] + [f"{t}\n{q}" for t in tasks for q in ("min", "max", "arc")]
    cols.append("normal ROM")
    header = ["task", "rotation", "positive_means", "negative_means", "clinical_offset_deg", "n_subjects",
              "min_deg_mean", "min_deg_sd", "max_deg_mean", "max_deg_sd", "arc_deg_mean", "arc_deg_sd",
              "outside_normal_rom"]
    data = [[r["task"], r["rotation"], CLINICAL[r["rotation"]][0], CLINICAL[r["rotation"]][1],
             _off(r["rotation"]), r["n_subjects"], r["min_deg_mean"], r["min_deg_sd"], r["max_deg_mean"],
             r["max_deg_sd"], r["arc_deg_mean"], r["arc_deg_sd"], r["outside_normal_rom"]] for r in tt]
    n = {t: tt_row["n_subjects"] for tt_row in tt for t in [tt_row["task"]]}
    num = "4.2" if corrected else "4.1"
    return ReportTable(
        key=f"table_{num.replace('.', '_')}_task_ranges_{'corrected' if corrected else 'raw'}",
        title=(f"Table {num}. Arm joint rotations per task, mean (SD) over subjects"
               + (", initial deviation taken into account" if corrected else ", raw")),
        columns=cols, rows=rows, flags=flags, data_header=header, data_rows=data, convention=convention,
        notes=["subjects: " + ", ".join(f"{t} = {task_label(t)}: {n[t]}" for t in tasks),
               "each subject's value is the mean over that subject's trials; clinical values shown "
               "(forearm rotation = elbow ψ − 90°, pronation +)"])


def subject_tables(summaries, corrected: bool = False, convention: str | None = None) -> list[ReportTable]:
    """Appendix C: one table per subject, rotation rows × task (min, max, arc),
    each the mean over that subject's trials of the task."""
    st = study.subject_task_table(summaries, corrected)
    out = []
    header = ["subject", "task", "rotation", "positive_means", "negative_means", "clinical_offset_deg",
              "n_trials", "min_deg", "max_deg", "arc_deg", "outside_normal_rom"]
    for subj in dict.fromkeys(r["subject"] for r in st):
        rs = [r for r in st if r["subject"] == subj]
        tasks = list(dict.fromkeys(r["task"] for r in rs))
        by_col: dict = {}
        for r in rs:
            by_col.setdefault(r["rotation"], {})[r["task"]] = r
        rows, flags = _wide(by_col, tasks, lambda row, q: (row[q], None))
        cols = ["joint", "rotation", "+ / −"] + [f"{t}\n{q}" for t in tasks
                                                 for q in ("min", "max", "arc")] + ["normal ROM"]
        data = [[r["subject"], r["task"], r["rotation"], CLINICAL[r["rotation"]][0], CLINICAL[r["rotation"]][1],
                 _off(r["rotation"]), r["n_trials"], r["min_deg"], r["max_deg"], r["arc_deg"],
                 r["outside_normal_rom"]] for r in rs]
        ntr = ", ".join(f"{t} = {task_label(t)}: {next(r['n_trials'] for r in rs if r['task'] == t)}"
                        for t in tasks)
        out.append(ReportTable(
            key=f"appendix_c_{subj}_{'corrected' if corrected else 'raw'}",
            title=f"Appendix C. Subject {subj}: range and arc per task "
                  f"({'with initial deviation' if corrected else 'raw'})",
            columns=cols, rows=rows, flags=flags, data_header=header, data_rows=data, convention=convention,
            notes=[f"trials: {ntr}; values are means over the subject's trials; clinical values "
                   "(forearm rotation = elbow ψ − 90°)"]))
    return out


def performance_table(summaries, trials=None) -> ReportTable:
    """Table 4.3: performance time per task, mean (SD) over subjects, and
    the mean number of processed samples in the task window."""
    pt = study.performance_table(summaries)
    samples = {}
    for ts in summaries:
        samples.setdefault(ts.task, []).append(ts.ranges[0].n_samples if ts.ranges else 0)
    ntr = {t: sum(1 for s in summaries if s.task == t) for t in samples}
    rows, data = [], []
    for r in pt:
        ns = float(np.mean(samples.get(r["task"], [np.nan])))
        rows.append([task_label(r["task"]), r["n_subjects"], ntr.get(r["task"], 0),
                     _msd(r["performance_s_mean"], r["performance_s_sd"], 2), _f(ns, 1)])
        data.append([r["task"], r["n_subjects"], ntr.get(r["task"], 0), r["performance_s_mean"],
                     r["performance_s_sd"], ns])
    note = []
    if trials:
        rates = sorted({round(t.fps / max(t.every, 1), 3) for t in trials})
        note.append("sampling: " + ", ".join(f"{r:g} samples/s" for r in rates))
    return ReportTable(
        key="table_4_3_performance", title="Table 4.3. Performance time (s), mean (SD) over subjects",
        columns=["task", "subjects", "trials", "performance time (s)", "processed samples"], rows=rows,
        units="seconds", data_header=["task", "n_subjects", "n_trials", "performance_s_mean", "performance_s_sd",
                                      "processed_samples_mean"], data_rows=data,
        notes=note + ["performance time = (end_frame − start_frame) / fps of each trial; subject means first"])


def required_range_table(summaries, corrected: bool = False, convention: str | None = None) -> ReportTable:
    """Table 4.9: the study-wide required range (lowest mean minimum to
    highest mean maximum over tasks) and arc, beside thesis Table 4.9 and the
    normal range of motion."""
    rr = study.required_range(summaries, corrected)
    rows, flags, data = [], set(), []
    for r_i, r in enumerate(rr):
        col = r["rotation"]
        off = r["clinical_offset_deg"]
        joint, sym = JOINT_SYMBOL.get(col, ("", col))
        lo, hi = r["required_min_deg"] - off, r["required_max_deg"] - off
        th = THESIS_REQUIRED.get(col)
        rows.append([joint, sym, f"{r['positive_means']} / {r['negative_means']}", lo, hi, r["required_arc_deg"],
                     f"{_f(th[0], 0)} … {_f(th[1], 0)} ({_f(th[2], 0)})" if th else "—", normal_text(col)])
        olo, ohi = _outside(col, lo, hi)
        if olo:
            flags.add((r_i, 3))
        if ohi:
            flags.add((r_i, 4))
        data.append([col, r["positive_means"], r["negative_means"], off, r["required_min_deg"],
                     r["required_max_deg"], r["required_arc_deg"], *(th if th else (np.nan,) * 3),
                     int(olo or ohi)])
    return ReportTable(
        key=f"table_4_9_required_range_{'corrected' if corrected else 'raw'}",
        title="Table 4.9. Required range and arc over all tasks"
              + (" (with initial deviation)" if corrected else " (raw)"),
        columns=["joint", "rotation", "+ / −", "min", "max", "arc", "thesis Table 4.9 (arc)", "normal ROM"],
        rows=rows, flags=flags, convention=convention,
        data_header=["rotation", "positive_means", "negative_means", "clinical_offset_deg", "required_min_deg",
                     "required_max_deg", "required_arc_deg", "thesis_min_clinical", "thesis_max_clinical",
                     "thesis_arc", "outside_normal_rom"], data_rows=data,
        notes=["min = lowest task mean minimum, max = highest task mean maximum, arc = largest task mean arc; "
               "clinical values (forearm rotation = elbow ψ − 90°: supination −, pronation +)"])


def normal_rom_table() -> ReportTable:
    """Table 2.1: normal range of motion (Boone & Azen 1979)."""
    rows, data = [], []
    for col, (pos, psd, neg, nsd) in study.NORMAL_ROM.items():
        joint, sym = JOINT_SYMBOL.get(col, ("", col))
        p, n, _ = CLINICAL[col]
        lo, hi = study.normal_limits(col)
        rows.append([joint, sym, p, f"{_f(pos)} ± {_f(psd)}", n, f"{_f(neg)} ± {_f(nsd)}",
                     f"{_f(lo)} … {_f(hi)}"])
        data.append([col, p, pos, psd, n, neg, nsd, lo, hi])
    return ReportTable(
        key="table_2_1_normal_rom", title="Table 2.1. Normal range of motion of the arm joints",
        columns=["joint", "rotation", "+ motion", "mean ± SD", "− motion", "mean ± SD", "flag limits"],
        rows=rows, data_header=["rotation", "positive_means", "positive_mean_deg", "positive_sd_deg",
                                "negative_means", "negative_mean_deg", "negative_sd_deg", "lowest_clinical_deg",
                                "highest_clinical_deg"], data_rows=data,
        notes=[f"Boone & Azen 1979 (adduction: AAOS, no SD); flag limits = mean + {study.ROM_SD:g} SD, "
               "clinical values"])


# --------------------------------------------------------------------------
# error analysis tables
# --------------------------------------------------------------------------
def static_error_table(calibrations, field_mm: float = ea.FIELD_MM) -> ReportTable:
    """Table 4.5 from the calibration's control points."""
    se = ea.static_error(calibrations, field_mm)
    rows = []
    for i, n in enumerate(se.names):
        rows.append([n, *[_f(v, 1) for v in se.measured[i]], *[_f(v, 1) for v in se.calculated[i]],
                     *[_f(v, 2) for v in se.delta[i]], _f(se.distance[i], 2),
                     _f(float(np.nanmax(np.abs(se.percent[i]))) if np.isfinite(se.percent[i]).any() else np.nan, 3)])
    r = se.rows()
    header = list(r[0].keys()) if r else ["point"]
    return ReportTable(
        key="table_4_5_static_error", title="Table 4.5. Static error of the system (calibration markers)",
        columns=["point", "X", "Y", "Z", "X calc", "Y calc", "Z calc", "ΔX", "ΔY", "ΔZ", "|Δ|", "max |Δ| %"],
        rows=rows, units=se.units, data_header=header, data_rows=[list(d.values()) for d in r],
        notes=[f"Δ = measured − calculated (reconstructed from {len(list(calibrations))} cameras' pixels); "
               f"% of the {field_mm:g} {se.units} field of view",
               f"largest {_f(se.max_percent, 3)} %, smallest {_f(se.min_percent, 3)} %; "
               f"RMS distance {_f(se.rms_distance, 2)} {se.units}",
               "the points are the calibration's own control points (an optimistic check; "
               "test points left out of the fit are a stricter one)"])


def _mean_sd_rows(values_by_col: list[list[float]], digits=2):
    out = []
    for label, fn in (("mean", np.mean), ("SD", lambda v: np.std(v, ddof=1) if len(v) > 1 else np.nan)):
        line = [label]
        for v in values_by_col:
            v = np.array([x for x in v if x is not None and np.isfinite(x)], float)
            line.append(_f(fn(v), digits) if len(v) else "—")
        out.append(line)
    return out


def ruler_static_table(standard_trials) -> ReportTable:
    """Table 4.6: the 5–6 distance error on each subject's still standard take."""
    rows, data, cols_vals = [], [], [[], [], []]
    for t in standard_trials:
        s = ea.ruler_window(t.points, t.ruler_mm)
        rows.append([t.subject, s["n"], _f(s["min_pct"], 2), _f(s["max_pct"], 2), _f(s["max_abs_pct"], 2)])
        data.append([t.subject, t.id, t.ruler_mm, s["n"], s["min_pct"], s["max_pct"], s["max_abs_pct"],
                     s["rms_pct"]])
        for k, q in enumerate(("min_pct", "max_pct", "max_abs_pct")):
            cols_vals[k].append(s[q])
    rows += [[r[0], ""] + r[1:] for r in _mean_sd_rows(cols_vals)]
    return ReportTable(
        key="table_4_6_ruler_static", title="Table 4.6. Static error of the system (body markers 5–6)",
        columns=["subject", "samples", "min %", "max %", "max |%|"], rows=rows, units="percent of the 5–6 length",
        data_header=["subject", "trial_id", "ruler_mm", "n_samples", "min_pct", "max_pct", "max_abs_pct", "rms_pct"],
        data_rows=data,
        notes=["error = (|P5 − P6| − known length) / known length × 100 over the frames of the still "
               "standard-position take (each frame a fresh capture of the still scene)"])


def spread_table(standard_trials) -> ReportTable:
    """Table 4.7: SD and range (max − min) of each rotation over the frames of
    each subject's still standard take."""
    rows, data, per_col = [], [], None
    cols = None
    for t in standard_trials:
        sp = ea.still_take_spread(t.angles)
        cols = cols or sp.columns
        per_col = per_col or [[] for _ in sp.columns]
        rows.append([t.subject] + [f"{_f(sd, 2)} / {_f(rg, 2)}" for sd, rg in zip(sp.sd, sp.range)])
        for k, c in enumerate(sp.columns):
            per_col[k].append(sp.sd[k])
            data.append([t.subject, t.id, c, int(sp.n[k]), sp.mean[k], sp.sd[k], sp.range[k]])
    cols = cols or []
    if per_col:
        rows += _mean_sd_rows(per_col)
    return ReportTable(
        key="table_4_7_angle_spread", title="Table 4.7. Spread of the angles on a still take (SD / max − min)",
        columns=["subject"] + [" ".join(JOINT_SYMBOL.get(c, ("", c))) for c in cols], rows=rows,
        data_header=["subject", "trial_id", "rotation", "n", "mean_deg", "sd_deg", "range_deg"], data_rows=data,
        notes=["cells: SD / (max − min), degrees, over the frames of the standard-position take; "
               "mean and SD rows are over subjects, of the SD"])


def ruler_dynamic_table(summaries) -> ReportTable:
    """Table 4.8: the 5–6 distance error during each task, min and max %,
    subject means over trials, with mean and SD over subjects."""
    tasks = list(dict.fromkeys(s.task for s in summaries))
    subjects = list(dict.fromkeys(s.subject for s in summaries))
    rows, data = [], []
    per = [[] for _ in range(2 * len(tasks) + 2)]
    for subj in subjects:
        line = [subj]
        all_min, all_max = [], []
        for t_i, task in enumerate(tasks):
            g = [s.ruler for s in summaries if s.subject == subj and s.task == task and s.ruler]
            mn = float(np.mean([r["min_pct"] for r in g])) if g else np.nan
            mx = float(np.mean([r["max_pct"] for r in g])) if g else np.nan
            line += [_f(mn, 2), _f(mx, 2)]
            per[2 * t_i].append(mn)
            per[2 * t_i + 1].append(mx)
            all_min.append(mn)
            all_max.append(mx)
        amn = float(np.nanmean(all_min)) if np.isfinite(all_min).any() else np.nan
        amx = float(np.nanmean(all_max)) if np.isfinite(all_max).any() else np.nan
        line += [_f(amn, 2), _f(amx, 2)]
        per[-2].append(amn)
        per[-1].append(amx)
        rows.append(line)
    for s in summaries:
        if s.ruler:
            data.append([f"{s.subject}/{s.task}/{s.trial}", s.subject, s.task, s.trial, s.ruler["n"],
                         s.ruler["min_pct"], s.ruler["max_pct"], s.ruler["rms_pct"]])
    rows += _mean_sd_rows(per)
    cols = ["subject"] + [f"{t}\n{q}" for t in tasks for q in ("min %", "max %")] + ["all tasks\nmin %",
                                                                                                 "all tasks\nmax %"]
    return ReportTable(
        key="table_4_8_ruler_dynamic", title="Table 4.8. Dynamic error of the system (body markers 5–6)",
        columns=cols, rows=rows, units="percent of the 5–6 length",
        data_header=["trial_id", "subject", "task", "trial", "n_samples", "min_pct", "max_pct", "rms_pct"],
        data_rows=data, notes=["over each trial's task window; subject values are means over trials; "
                               + ", ".join(f"{t} = {task_label(t)}" for t in tasks)])


# --------------------------------------------------------------------------
# settings, calibration, sync, data quality
# --------------------------------------------------------------------------
def calibration_table(calibrations, labels=None) -> ReportTable:
    """RMS, leave-one-out best removal and camera position per calibration."""
    rows, data = [], []
    for k, c in enumerate(calibrations):
        label = (labels[k] if labels else None) or c.camera_name or f"camera {k + 1}"
        best, rms_wo = "—", np.nan
        if c.loo is not None and not c.loo.reason and c.loo.best_removal:
            best = c.loo.best_removal
            rms_wo = float(c.loo.rms_without_px[c.loo.names.index(best)])
        try:
            pos = c.pose.position
        except Exception:  # a degenerate L has no pose; the table still shows the rest
            pos = np.full(3, np.nan)
        rows.append([label, c.model_label, len(c.point_names), _f(c.rms_px, 3), f"{c.condition:.3g}",
                     f"{best} → {_f(rms_wo, 3)} px" if best != "—" else "—",
                     ", ".join(_f(v, 0) for v in pos)])
        data.append([label, c.model, len(c.point_names), c.rms_px, c.condition, best, rms_wo, *pos])
    return ReportTable(
        key="calibration_summary", title="Calibration summary", units="pixels; positions in mm",
        columns=["camera", "model", "points", "RMS px", "condition", "leave-one-out: best removal", "position"],
        rows=rows, data_header=["camera", "model", "n_points", "rms_px", "condition", "loo_best_removal",
                                "rms_without_best_px", "camera_X", "camera_Y", "camera_Z"], data_rows=data,
        notes=["best removal: the control point whose omission lowers the RMS most, and the RMS without it"])


def sync_summary_table(trials) -> ReportTable:
    """Trials grouped by identical offsets and method (the per-trial list is
    :func:`sync_table`)."""
    groups: dict = {}
    for t in trials:
        sync = t.sync or {}
        key = (tuple(t.offsets), sync.get("method", "—"))
        groups.setdefault(key, []).append(t.id)
    rows, data = [], []
    for (offs, method), ids in groups.items():
        shown = ", ".join(ids[:4]) + (f" … ({len(ids)})" if len(ids) > 4 else "")
        rows.append([", ".join(str(o) for o in offs), method, len(ids), shown])
        data.append([";".join(str(o) for o in offs), method, len(ids), ";".join(ids)])
    return ReportTable(key="sync_offsets_summary", title="Camera synchronisation offsets (trials grouped)",
                       units="frames", columns=["offsets (frames)", "method", "trials", "which"], rows=rows,
                       data_header=["offsets", "method", "n_trials", "trial_ids"], data_rows=data,
                       notes=["camera k's frame = camera 1's frame + offset k; every trial's offsets: "
                              "sync_offsets.csv"])


def sync_table(trials) -> ReportTable:
    rows, data = [], []
    for t in trials:
        sync = t.sync or {}
        offs = t.offsets
        method = sync.get("method", "—")
        unp = sync.get("unpaired") or {}
        n_unp = sum(len(v) for v in unp.values()) if isinstance(unp, dict) else 0
        rows.append([t.id, ", ".join(str(o) for o in offs), method, n_unp])
        data.append([t.id, ";".join(str(o) for o in offs), method, n_unp])
    return ReportTable(key="sync_offsets", title="Camera synchronisation offsets", units="frames",
                       columns=["trial", "offsets (frames)", "method", "unpaired frames"], rows=rows,
                       data_header=["trial_id", "offsets", "method", "n_unpaired"], data_rows=data,
                       notes=["camera k's frame = camera 1's frame + offset k"])


def quality_table(trial) -> ReportTable:
    """Per marker: samples, gaps (no 3-D point), gap-filled samples, median residual."""
    from app.core.markers import MARKER_NAMES
    rows, data = [], []
    F = len(trial.frames)
    for m in range(trial.points.shape[1]):
        gaps = int((~np.isfinite(trial.points[:, m, 0])).sum())
        fill = int(trial.filled[:, m].sum())
        res = trial.residual_px[:, m]
        med = float(np.nanmedian(res)) if np.isfinite(res).any() else np.nan
        mx = float(np.nanmax(res)) if np.isfinite(res).any() else np.nan
        rows.append([m + 1, MARKER_NAMES.get(m + 1, ""), F, gaps, fill, _f(med, 3), _f(mx, 3)])
        data.append([m + 1, MARKER_NAMES.get(m + 1, ""), F, gaps, fill, med, mx])
    a = trial.angles
    notes = [f"angle samples: {a.n_frames}; with a marker missing: {int(a.missing.sum())}; using a gap-filled "
             f"marker: {int(a.filled.sum())}; gimbal lock near: {int(a.gimbal.any(axis=1).sum())}; degenerate "
             f"segment frame: {int(a.degenerate.any(axis=1).sum())}"]
    return ReportTable(key="data_quality", title="Data quality per marker", units="samples; residuals in pixels",
                       columns=["marker", "name", "samples", "gaps", "filled", "median residual px",
                                "max residual px"], rows=rows,
                       data_header=["marker", "name", "n_samples", "n_gaps", "n_filled", "median_residual_px",
                                    "max_residual_px"], data_rows=data, notes=notes)


def ruler_trial_table(ts: study.TrialSummary, ruler_mm) -> ReportTable | None:
    if not ts.ruler:
        return None
    r = ts.ruler
    return ReportTable(key="ruler_error", title="5–6 distance error during the task", units="percent",
                       columns=["known length (mm)", "samples", "min %", "max %", "RMS %"],
                       rows=[[_f(ruler_mm, 1), r["n"], _f(r["min_pct"], 2), _f(r["max_pct"], 2),
                              _f(r["rms_pct"], 2)]],
                       data_header=["ruler_mm", "n_samples", "min_pct", "max_pct", "rms_pct"],
                       data_rows=[[ruler_mm, r["n"], r["min_pct"], r["max_pct"], r["rms_pct"]]])
