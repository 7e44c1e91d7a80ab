"""The report of one processed trial: its results first (ranges and arcs,
the 5–6 distance, stick diagrams and angle–time graphs), then how they were
obtained (identification and data quality, calibration, synchronisation),
the settings and data files last; and the batch job that writes it (from
the report cache when the trial's result files did not change).
"""
from __future__ import annotations

from pathlib import Path

from app import __version__
from app.core.report import figures as F
from app.core.report import tables as T
from app.core.report.document import Report, write_stored_report
from app.core.report.figure_cache import FigureCache, figure_key, trial_digest
from app.core.report.report_table import plural, task_label
from app.core.report.tables_ranges import trial_range_table
from app.core.report.trial_sections import (
    add_sync,
    blank_row,
    identification_text,
    trial_data_files,
    trial_settings_table,
    unmeasured_note,
)


def trial_title(trial) -> str:
    """'Trial report — S01, drinking, trial 1' from what the trial knows of
    itself; a trial processed without a study (no subject, no task) is named
    by its folder."""
    parts = [p for p in (trial.subject, task_label(trial.task) if trial.task else "") if p]
    if not parts:
        return f"Trial report — {Path(trial.path).resolve().name}"
    return f"Trial report — {', '.join(parts)}, trial {trial.trial}" if trial.trial else \
        f"Trial report — {', '.join(parts)}"


def build_trial_report(trial, stick_step: int = 1) -> Report:
    """The report of one processed trial (:class:`~app.core.formats.trial_folder.TrialData`):
    the results first (ranges, the 5–6 distance, figures), then how they were
    obtained (identification and data quality, calibration, synchronisation), the settings
    and data files last, as an appendix."""
    ts = T.summarise(trial)
    conv = trial.angles.description
    rep = Report(title=trial_title(trial),
                 subtitle=f"{plural(len(trial.frames), 'sample')} at {trial.fps / trial.every:.3g}/s; performance "
                          f"time {ts.performance_s:.2f} s; {trial.angles.convention} convention; armcap {__version__}")
    digest = trial_digest(trial.path)
    arm = trial.points.shape[1] == 7 and len(trial.angles.columns)
    rep.heading("Range and arc")
    reasons = {c: r for c, r in F.unmeasurable(trial).items() if c in trial.angles.columns}
    if reasons:
        rep.text(unmeasured_note(reasons))
    if len(trial.angles.columns):
        rep.table(trial_range_table(ts, False, conv))
    if ts.ranges_corrected is not None:
        rep.table(trial_range_table(ts, True, trial.angles_corrected.description))
    rep.table(T.ruler_trial_table(ts, trial.ruler_mm))
    blank_row(rep, reasons)
    if arm:
        rep.heading("Figures")
        rep.figure("stick_diagrams", lambda: F.stick_figure(trial, step=stick_step),
                   "Stick diagrams: arm 3 → 4 → M → 7 frame over frame; start and end bold.",
                   cache_key=figure_key(digest, "stick", stick_step))
        rep.figure("angles_raw", lambda: F.angle_figure(trial), "Angle–time graphs, raw angles.",
                   cache_key=figure_key(digest, "angles", False))
        if trial.angles_corrected is not None:
            rep.figure("angles_corrected", lambda: F.angle_figure(trial, corrected=True),
                       "Angle–time graphs, initial deviation subtracted.",
                       cache_key=figure_key(digest, "angles", True))
    else:
        name = ((trial.meta.get("marker_set") or {}).get("name") if isinstance(trial.meta.get("marker_set"), dict)
                else None) or f"{trial.points.shape[1]} markers"
        rep.text(f"The marker set ({name}) is not the arm's seven: it defines no joint angles and no stick "
                 "figure; its 3-D trajectories are in points3d.csv.")
    rep.heading("Identification and data quality")
    rep.text(identification_text(trial.meta.get("identification")))
    rep.table(T.identification_table(trial.meta.get("identification")))
    rep.table(T.quality_table(trial))
    rep.heading("Calibration")
    if trial.calibrations:
        rep.table(T.calibration_table(trial.calibrations))
        if len(trial.calibrations) >= 2 and all(len(c.point_names) for c in trial.calibrations):
            rep.table(T.static_error_table(trial.calibrations))
    else:
        rep.text("No calibration files (calibration<k>.json) in the trial folder.")
    rep.heading("Synchronisation")
    add_sync(rep, trial, digest)
    rep.heading("Appendix: settings used")
    rep.table(trial_settings_table(trial))
    files = trial_data_files(trial)
    if files:
        rep.heading("Data files of this trial", 3)
        rep.links(files)
    return rep


def trial_report_job(job: dict) -> list[str]:
    """{'path', 'outdir', 'formats', 'overwrite'} -> written paths.  A trial
    whose result files did not change since its report was last made into the
    same place gets that report again from the cache (nothing read or drawn)."""
    from app.core.formats.trial_folder import read_trial
    cache = FigureCache()
    out = Path(job["outdir"])
    formats = tuple(job.get("formats", ("pdf", "html")))
    key = figure_key(trial_digest(job["path"]), "trial_report", formats, str(Path(job["path"]).resolve()),
                     str(out.resolve()))
    written = write_stored_report(cache, key, out, job.get("overwrite", False))
    if written is None:
        rep = build_trial_report(read_trial(job["path"]))
        written = rep.write(out, formats, overwrite=job.get("overwrite", False), cache=cache)
        cache.put_files(key, out.absolute(), written)
    return [str(p) for p in written]
