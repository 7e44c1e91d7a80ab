"""The report of a whole study: the range and arc tables per task (the
thesis's Tables 4.1 / 4.2, 4.8, 4.9), the normal range of motion beside
them, the per-subject tables, example trials' figures, the error analysis,
calibration, synchronisation and the settings used; and writing it (from
the report cache when nothing it is made of changed).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from app import __version__
from app.core.errors import ArmcapError
from app.core.report import figures as F
from app.core.report import tables as T
from app.core.report.document import Report, write_report_files
from app.core.report.figure_cache import FigureCache, figure_key, trial_digest
from app.core.report.report_table import ReportTable, plural, task_label
from app.core.report.settings_rows import settings_rows
from app.core.report.tables_ranges import (
    all_trials_table,
    normal_rom_table,
    performance_table,
    required_range_table,
    subject_tables,
    task_range_table,
)
from app.core.report.trial_sections import blank_row, unmeasured_note
from app.core.study import ranges as S


def load_study_trials(study, progress=None) -> dict:
    """id -> TrialData for every trial of a :class:`~app.core.formats.trial_folder.StudyData`."""
    from app.core.formats.trial_folder import read_trial
    out = {}
    for k, ref in enumerate(study.trials):
        out[ref.id] = read_trial(ref.path)
        if progress:
            progress(k + 1, len(study.trials), ref.id)
    return out


def _settings_summary(study, trials: dict) -> ReportTable:
    def uniq(fn):
        vals = []
        for t in trials.values():
            try:
                v = fn(t)
            except Exception:  # a missing setting shows as '—'
                v = None
            s = v if isinstance(v, str) else json.dumps(v, default=str)
            if s not in vals:
                vals.append(s)
        return "; ".join(v for v in vals if v not in ("null", "None")) or "—"
    n_task = len(study.task_trials())
    rows = [
        ["study", f"{study.name} ({study.path})"],
        ["subjects", ", ".join(study.subjects)],
        ["tasks", ", ".join(task_label(t) for t in study.tasks
                            if any(tr.task == t for tr in trials.values())) or "—"],
        ["trials", f"{plural(n_task, 'task take')}, "
                   f"{plural(len(study.trials) - n_task - len(study.check_trials()), 'standard-position take')}"
                   + (f", {plural(len(study.check_trials()), 'check')} of the tracker"
                      if study.check_trials() else "")],
        ["frame rate (frames/s)", uniq(lambda t: t.fps)],
        ["processed every k-th frame", uniq(lambda t: t.every)],
        ["angle convention", uniq(lambda t: t.angles.convention)],
        ["wrist ratio r", uniq(lambda t: round(t.m_ratio, 4))],
        ["5–6 ruler (mm)", uniq(lambda t: t.ruler_mm)],
        *settings_rows("detection", [t.meta.get("detect_settings") for t in trials.values()]),
        *settings_rows("tracking", [t.meta.get("track_settings") for t in trials.values()]),
        ["processed by", uniq(lambda t: t.meta.get("software"))],
        ["report by", f"armcap {__version__} (the time it was made: in the footer)"],
    ]
    return ReportTable(key="study_settings", title="Study and settings used", columns=["setting", "value"],
                         rows=rows, units="as stated")


def _unique_calibrations(trials) -> list[tuple[list, list[str]]]:
    """Distinct calibration sets (by their L) -> (calibrations, trial ids using them)."""
    sets: list[tuple[list, list[str]]] = []
    for t in trials:
        if not t.calibrations:
            continue
        key = np.concatenate([c.L for c in t.calibrations])
        for cals, ids in sets:
            k2 = np.concatenate([c.L for c in cals])
            if k2.shape == key.shape and np.allclose(k2, key, rtol=0, atol=0):
                ids.append(t.id)
                break
        else:
            sets.append((t.calibrations, [t.id]))
    return sets


def build_study_report(study, trials: dict | None = None, angles: str = "both", examples: bool = True,
                       trial_links: list[tuple[str, str]] | None = None) -> Report:
    """The study report (:class:`~app.core.formats.trial_folder.StudyData`).

    ``angles``: 'raw' (Table 4.1 layout only), 'corrected' (4.2 only) or
    'both'; corrected tables need every task take to have a standard take.
    ``examples``: add the figures of the first trial of each task.
    ``trial_links``: (text, href relative to the report) of the trial reports
    written beside it (:func:`trial_report_links`)."""
    if angles not in ("raw", "corrected", "both"):
        raise ArmcapError(f"angles must be raw, corrected or both, not '{angles}'")
    trials = trials if trials is not None else load_study_trials(study)
    task_refs = study.task_trials()
    std_refs = [r for r in study.trials if r.task == "standard"]
    task_trials = [trials[r.id] for r in task_refs if r.id in trials]
    std_trials = [trials[r.id] for r in std_refs if r.id in trials]
    if not task_trials:
        raise ArmcapError(f"the study {study.path} has no task trials to report")
    summaries = [T.summarise(t) for t in task_trials]
    conv = T._convention(task_trials)
    have_corr = all(s.ranges_corrected is not None for s in summaries)
    modes = {"raw": [False], "corrected": [True], "both": [False, True]}[angles]
    if True in modes and not have_corr:
        if angles == "corrected":
            missing = [f"{s.subject}/{s.task}/{s.trial}" for s in summaries if s.ranges_corrected is None]
            raise ArmcapError("no initial deviation for trial(s) " + ", ".join(missing[:5])
                              + (" …" if len(missing) > 5 else "") + " (no standard-position take)")
        modes = [False]
    n_tasks = len({t.task for t in task_trials})       # the tasks that have takes
    rep = Report(title=f"Study report — {study.name}",
                 subtitle=f"{plural(len(study.subjects), 'subject')}, {plural(n_tasks, 'task')}, "
                          f"{plural(len(task_trials), 'task take')}; {conv.split(':')[0]} convention; "
                          f"armcap {__version__}", cache_pages=True)
    rep.heading("Range and arc per task")
    if study.check_trials():            # e.g. the demo's occlusion take: a test of the tracker, not a task
        rep.text("Checks of the tracker, left out of the task tables: "
                 + ", ".join(r.id for r in study.check_trials()) + ".")
    reasons = {}
    for t in task_trials:
        reasons.update({c: r for c, r in F.unmeasurable(t).items() if c in t.angles.columns})
    if reasons:
        rep.text(unmeasured_note(reasons))
    for corr in modes:
        rep.table(task_range_table(summaries, corr, conv))
    rep.table(performance_table(summaries, task_trials))
    for corr in modes:                      # one Table 4.9 in the document (the last mode), the other as CSV
        t49 = required_range_table(summaries, corr, conv)
        if corr != modes[-1]:
            t49.in_document = False
        elif len(modes) > 1:
            t49.notes.append("the raw form (no initial deviation) of this table: "
                             "tables/table_4_9_required_range_raw.csv")
        rep.table(t49)
    rep.heading("Reference: normal range of motion")
    rep.table(normal_rom_table())
    tt = S.task_table(summaries, modes[-1])
    chart_title = ("Mean range per task (min … max over subjects, "
                   + ("with initial deviation" if modes[-1] else "raw") + ") and the normal range of motion")
    chart_key = figure_key(json.dumps(tt, sort_keys=True, default=repr), "range_chart", chart_title,
                           sorted(reasons))
    rep.figure("range_chart", lambda: F.range_figure(tt, skip=tuple(reasons), title=chart_title),
               "Mean ranges per task beside the normal range of motion (grey).", cache_key=chart_key)
    rep.heading("Appendix C: per subject and task")
    for corr in modes:
        for t in subject_tables(summaries, corr, conv):
            rep.table(t)
        rep.table(all_trials_table(summaries, corr, conv))
    if examples:
        rep.heading("Example trials")
        for task in study.tasks:
            first = next((t for t in task_trials if t.task == task), None)
            if first is None:
                continue
            key = first.id.replace("/", "_")
            digest = trial_digest(first.path)
            rep.figure(f"stick_{key}", lambda tr=first: F.stick_figure(tr),
                       f"Stick diagrams of {first.id} ({task_label(task)}).",
                       cache_key=figure_key(digest, "stick", 1))
            use_corr = modes[-1] and first.angles_corrected is not None
            rep.figure(f"angles_{key}", lambda tr=first, c=use_corr: F.angle_figure(tr, corrected=c),
                       f"Angle–time graphs of {first.id}" + (" (initial deviation subtracted)." if use_corr else "."),
                       cache_key=figure_key(digest, "angles", bool(use_corr)))
    rep.heading("Error analysis")
    cal_sets = _unique_calibrations(list(trials.values()))
    for k, (cals, ids) in enumerate(cal_sets):
        if len(cals) >= 2 and all(len(c.point_names) for c in cals):
            t = T.static_error_table(cals)
            if len(cal_sets) > 1:
                t.key += f"_{k + 1}"
                t.title += f" — calibration set {k + 1} ({plural(len(ids), 'trial')})"
            rep.table(t)
    ruler_std = [t for t in std_trials if t.ruler_mm]
    if ruler_std:
        rep.table(T.ruler_static_table(ruler_std))
    if std_trials:
        rep.table(T.spread_table(std_trials))
    else:
        rep.text("No standard-position takes: Tables 4.6 and 4.7 need a still take per subject.")
    if any(s.ruler for s in summaries):
        rep.table(T.ruler_dynamic_table(summaries))
    rep.heading("Calibration")
    if cal_sets:
        for k, (cals, ids) in enumerate(cal_sets):
            t = T.calibration_table(cals)
            if len(cal_sets) > 1:
                t.key += f"_{k + 1}"
                t.title += f" — set {k + 1}, used by {plural(len(ids), 'trial')} ({ids[0]} …)"
            rep.table(t)
    else:
        rep.text("No calibration files in the trial folders.")
    rep.heading("Synchronisation")
    all_trials = [trials[r.id] for r in study.trials if r.id in trials]
    rep.table(T.sync_summary_table(all_trials))
    full = T.sync_table(all_trials)
    full.in_document = len(all_trials) <= 12
    rep.table(full)
    if trial_links:
        rep.heading("Trial reports")
        rep.links(trial_links)
    rep.heading("Appendix: study and settings")
    rep.table(_settings_summary(study, trials))
    blank_row(rep, reasons)
    return rep


def example_trial_ids(study) -> list[str]:
    """The trials whose figures the study report shows (:func:`build_study_report`'s
    examples): the first take of each task."""
    refs = study.task_trials()
    return [r.id for r in (next((r for r in refs if r.task == task), None) for task in study.tasks) if r is not None]


def trial_report_links(study, formats) -> list[tuple[str, str]]:
    """(text, href) of each trial's report as ``armcap report`` writes them
    (``trials/<subject>/<task>/<trial>/report.<html|pdf>``)."""
    fmt = "html" if "html" in formats else ("pdf" if "pdf" in formats else None)
    if fmt is None:
        return []
    return [(f"{r.id} ({task_label(r.task)})", f"trials/{r.subject}/{r.task}/{r.trial}/report.{fmt}")
            for r in study.trials]


def study_report_key(study, formats, angles: str, trial_links, out) -> str:
    """The cache key of a study report: study.json, every trial's result
    files, the options and the output place."""
    parts = [trial_digest(r.path) for r in study.trials]
    sj = Path(study.path) / "study.json"
    parts.append(sj.read_text(encoding="utf-8") if sj.is_file() else "")
    return figure_key("\0".join(parts), "study_report", tuple(formats), angles, trial_links,
                      str(Path(out).resolve()))


def make_study_report(study, out, formats, angles: str = "both", trial_links=None,
                      trials: dict | None = None, before_drawing=None) -> dict[str, bytes]:
    """The files of the study report for ``out`` (relative name -> bytes), not
    yet written there: from the cache when nothing it is made of changed, else
    read, built and written in a scratch folder (its figures and pages drawn or
    taken from the figure cache) and kept in the cache.  The trial reports may
    be written into ``out`` meanwhile (:func:`write_report_files` then carries
    them into the new folder).  ``before_drawing()``, when given, is called
    once the report is built and before any figure is drawn: it returns when
    the reports of the example trials (:func:`example_trial_ids`) are written,
    so that their figures come from the figure cache rather than being drawn
    a second time."""
    import tempfile
    cache = FigureCache()
    key = study_report_key(study, formats, angles, trial_links, out)
    files = cache.get_files(key)
    if files is not None:
        return files
    trials = trials if trials is not None else load_study_trials(study)
    rep = build_study_report(study, trials, angles=angles, trial_links=trial_links)
    if before_drawing is not None:
        before_drawing()
    with tempfile.TemporaryDirectory(prefix="armcap-study-report-") as tmp:
        made = Path(tmp) / "report"
        written = rep.write(made, formats, overwrite=True, stem="study_report", cache=cache)
        cache.put_files(key, made, written)
        return {Path(p).relative_to(made).as_posix(): Path(p).read_bytes() for p in written}


def write_study_report(study, out, formats, angles: str = "both", trial_links=None, overwrite: bool = False,
                       trials: dict | None = None) -> list[Path]:
    """study_report.* into ``out`` (:func:`make_study_report`, then written as one transaction)."""
    return write_report_files(Path(out), make_study_report(study, out, formats, angles, trial_links, trials),
                              overwrite)
