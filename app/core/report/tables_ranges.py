"""The range-and-arc tables of the study's reports (SPEC §7): one trial's
range and arc, every trial's ranges (CSV only), and the thesis tables built
from :mod:`app.core.study.ranges`'s summaries — Table 2.1 (normal range of motion),
4.1 / 4.2 (per task, raw / with initial deviation), 4.3 (performance time),
4.9 (required range, beside :data:`THESIS_REQUIRED`) and Appendix C (per
subject).

Angles are shown as clinical values (angle − offset) and flagged beyond the
normal range of motion; the CSV layout keeps the raw values.
"""
from __future__ import annotations

import numpy as np

from app.core.kinematics.angles import CLINICAL
from app.core.report.report_table import (
    JOINT_SYMBOL,
    ReportTable,
    clinical_offset,
    fmt,
    fmt_msd,
    normal_text,
    outside_normal,
    task_label,
)
from app.core.study import ranges as study

#: Thesis Table 4.9 (SPEC §7) as clinical (min, max, arc); forearm rotation:
#: supination 60 to pronation 40.
THESIS_REQUIRED = {
    "shoulder_phi": (5.0, 45.0, 40.0), "shoulder_theta": (-30.0, -5.0, 25.0), "shoulder_psi": (5.0, 25.0, 20.0),
    "elbow_phi": (70.0, 130.0, 60.0), "elbow_psi": (-60.0, 40.0, 100.0),
    "wrist_phi": (-35.0, 0.0, 35.0), "wrist_theta": (-5.0, 15.0, 20.0),
}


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
        off = clinical_offset(rr.column)
        joint, sym = JOINT_SYMBOL.get(rr.column, ("", rr.column))
        pos, neg, _ = CLINICAL[rr.column]
        lo, hi = rr.minimum - off, rr.maximum - off
        olo, ohi = outside_normal(rr.column, lo, hi)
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
                         d["positive_means"], d["negative_means"], clinical_offset(rr.column), d["min_deg"], d["max_deg"],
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
                line.append(fmt_msd(m - shift, sd))
                if q == "min_deg" and outside_normal(col, lo_clin=m - off)[0]:
                    flags.add((r, 3 + 3 * t_i + q_i))
                if q == "max_deg" and outside_normal(col, hi_clin=m - off)[1]:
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
             clinical_offset(r["rotation"]), r["n_subjects"], r["min_deg_mean"], r["min_deg_sd"], r["max_deg_mean"],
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
                 clinical_offset(r["rotation"]), r["n_trials"], r["min_deg"], r["max_deg"], r["arc_deg"],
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
    the mean number of processed samples per trial: the samples its trial.json
    lists (``trials``, one per summary, in the same order), the count the
    trial report and the window give; without ``trials``, the samples with a
    value in the task window."""
    pt = study.performance_table(summaries)
    samples = {}
    for k, ts in enumerate(summaries):
        n = len(trials[k].frames) if trials else (ts.ranges[0].n_samples if ts.ranges else 0)
        samples.setdefault(ts.task, []).append(n)
    ntr = {t: sum(1 for s in summaries if s.task == t) for t in samples}
    rows, data = [], []
    for r in pt:
        ns = float(np.mean(samples.get(r["task"], [np.nan])))
        rows.append([task_label(r["task"]), r["n_subjects"], ntr.get(r["task"], 0),
                     fmt_msd(r["performance_s_mean"], r["performance_s_sd"], 2),
                     fmt(ns, 0 if float(ns).is_integer() else 1)])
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
                     f"{fmt(th[0], 0)} … {fmt(th[1], 0)} ({fmt(th[2], 0)})" if th else "—", normal_text(col)])
        olo, ohi = outside_normal(col, lo, hi)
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
        rows.append([joint, sym, p, f"{fmt(pos)} ± {fmt(psd)}", n, f"{fmt(neg)} ± {fmt(nsd)}",
                     f"{fmt(lo)} … {fmt(hi)}"])
        data.append([col, p, pos, psd, n, neg, nsd, lo, hi])
    return ReportTable(
        key="table_2_1_normal_rom", title="Table 2.1. Normal range of motion of the arm joints",
        columns=["joint", "rotation", "+ motion", "mean ± SD", "− motion", "mean ± SD", "flag limits"],
        rows=rows, data_header=["rotation", "positive_means", "positive_mean_deg", "positive_sd_deg",
                                "negative_means", "negative_mean_deg", "negative_sd_deg", "lowest_clinical_deg",
                                "highest_clinical_deg"], data_rows=data,
        notes=[f"Boone & Azen 1979 (adduction: AAOS, no SD); flag limits = mean + {study.ROM_SD:g} SD, "
               "clinical values"])

