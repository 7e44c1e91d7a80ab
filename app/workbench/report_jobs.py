"""The workbench's export jobs, free of Qt: figures, trial and study
reports, trial and study data.

Each job has the signature ``job(..., *, progress, should_stop, note=None)
-> JobOutcome``: ``progress(done, total)`` reports, ``should_stop()`` is
polled between steps, ``note(text)`` says what is being done.  The Qt side
(:mod:`app.widgets.report_tools`) runs them on a worker thread.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

log = logging.getLogger(__name__)

FIGURES = {"sticks": "stick diagrams", "angles": "angle–time graphs",
           "angles_corrected": "angle–time graphs (initial deviation subtracted)"}
FIGURE_FILTERS = {"png": "PNG image (*.png)", "svg": "SVG drawing (*.svg)", "pdf": "PDF document (*.pdf)"}
REPORT_FORMATS = ("pdf", "html", "svg", "png")
DATA_FORMATS = {"csv": "CSV (armcap)", "c3d": "C3D", "trc": "OpenSim TRC + MOT", "dltdv": "DLTdv8"}
EXPORTS = {"trial_report": "Export trial report", "study_report": "Export study report",
           "trial_data": "Export trial data", "study_data": "Export study data"}


# --------------------------------------------------------------------------
# the jobs (no Qt): progress(done, total), should_stop(), note(text) -> JobOutcome
# --------------------------------------------------------------------------
@dataclass
class JobOutcome:
    title: str
    written: list = field(default_factory=list)      # Paths
    cancelled: bool = False
    errors: list = field(default_factory=list)       # per-item failures of a batch ("id: message")
    notes: list = field(default_factory=list)
    outdir: Path | None = None

    def summary(self) -> str:
        s = f"{self.title}: {len(self.written)} file(s) written" + (f" to {self.outdir}" if self.outdir else "")
        if self.cancelled:
            s += " — cancelled"
        if self.errors:
            s += f" — {len(self.errors)} failed"
        return s


class _Steps:
    """Progress over steps whose count grows as the job learns it."""

    def __init__(self, progress, total: int):
        self.progress, self.done, self.total = progress, 0, max(total, 1)

    def add(self, n: int) -> None:
        self.total += n

    def tick(self, n: int = 1) -> None:
        self.done += n
        self.progress(min(self.done, self.total), self.total)


def _quiet(_text: str) -> None:
    pass


def make_figure(trial, kind: str):
    from app.core.errors import ArmcapError
    from app.core.report import figures as F
    if kind == "sticks":
        return F.stick_figure(trial)
    if kind == "angles":
        return F.angle_figure(trial)
    if kind == "angles_corrected":
        if trial.angles_corrected is None:
            raise ArmcapError(f"trial {trial.id} has no initial deviation (no standard-position take)")
        return F.angle_figure(trial, corrected=True)
    raise ArmcapError(f"unknown figure '{kind}'; choose {', '.join(FIGURES)}")


def figure_job(folder, kind: str, path, overwrite: bool = False, *, progress, should_stop, note=None) -> JobOutcome:
    """The trial folder's figure ``kind`` written to ``path`` (.png / .svg / .pdf)."""
    from app.core.errors import ArmcapError
    from app.core.formats.trial_folder import read_trial
    from app.core.report import figures as F
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower()
    if fmt not in FIGURE_FILTERS:
        raise ArmcapError(f"{path}: choose a .png, .svg or .pdf file name")
    out = JobOutcome(f"{FIGURES.get(kind, kind)}", outdir=path.parent)
    (note or _quiet)(f"reading {folder}")
    trial = read_trial(folder)
    progress(1, 3)
    if should_stop():
        out.cancelled = True
        return out
    fig = make_figure(trial, kind)
    progress(2, 3)
    try:
        if should_stop():
            out.cancelled = True
            return out
        out.written = F.save_figure(fig, path.with_suffix(""), [fmt], overwrite=overwrite)
    finally:
        fig.clear()
    progress(3, 3)
    return out


def write_report(rep, outdir, formats, overwrite: bool, stem: str, steps: _Steps, should_stop, note) -> tuple:
    """The core's stepwise report writer with this dialog's progress; returns
    (written paths, cancelled)."""
    from app.core.report.document import write_report_steps
    return write_report_steps(rep, outdir, formats, overwrite, stem, tables=True, should_stop=should_stop,
                              note=note, add_steps=steps.add, tick=steps.tick)


def trial_report_job(folder, outdir, formats=("pdf", "html"), overwrite: bool = False, *, progress, should_stop,
                     note=None) -> JobOutcome:
    from app.core.formats.trial_folder import read_trial
    from app.core.report.trial_report import build_trial_report
    note = note or _quiet
    out = JobOutcome("trial report", outdir=Path(outdir))
    steps = _Steps(progress, 1)
    note(f"reading {folder}")
    trial = read_trial(folder)
    out.title = f"trial report of {trial.id}"
    steps.tick()
    if should_stop():
        out.cancelled = True
        return out
    out.written, out.cancelled = write_report(build_trial_report(trial), outdir, formats, overwrite, "report",
                                              steps, should_stop, note)
    return out


def _load_trials(study, steps: _Steps, should_stop, note, out: JobOutcome):
    """id -> TrialData of the processed trials (others noted); None when stopped."""
    from app.core.errors import ArmcapError
    from app.core.formats.trial_folder import TRIAL_FILE, read_trial
    trials = {}
    for ref in study.trials:
        if should_stop():
            return None
        note(f"reading {ref.id}")
        if not (Path(ref.path) / TRIAL_FILE).is_file():
            out.notes.append(f"{ref.id}: not processed yet, left out")
        else:
            try:
                trials[ref.id] = read_trial(ref.path)
            except ArmcapError as err:
                out.errors.append(f"{ref.id}: {err}")
        steps.tick()
    return trials


def _kept(study, trials):
    from app.core.formats.trial_folder import StudyData
    return StudyData(study.path, study.meta, [r for r in study.trials if r.id in trials])


def _batch(fn, jobs, steps: _Steps, should_stop, note, out: JobOutcome, workers):
    from app.core.study.batch import run_batch
    steps.add(len(jobs))

    def tick(done, total, r):
        note(f"{r.item['id']}: {'cancelled' if r.cancelled else 'failed' if r.error else 'done'} "
             f"({done} of {total})")
        steps.tick()
    results = run_batch(fn, jobs, workers=workers, progress=tick, should_stop=should_stop)
    for r in results:
        if r.error:
            out.errors.append(f"{r.item['id']}: {r.error}")
        elif r.cancelled:
            out.cancelled = True
        else:
            out.written += [Path(p) for p in r.value]


def study_report_job(study, outdir, formats=("pdf", "html"), overwrite: bool = False, trial_reports: bool = False,
                     workers: int | None = None, *, progress, should_stop, note=None) -> JobOutcome:
    """study_report.* in ``outdir`` (and, with ``trial_reports``, every trial's
    report in ``outdir/trials/<subject>/<task>/<trial>/``, as ``armcap report``)."""
    from app.core.report.study_report import build_study_report
    from app.core.report.trial_report import trial_report_job as one_report
    note = note or _quiet
    out = JobOutcome(f"study report of {study.name}", outdir=Path(outdir))
    steps = _Steps(progress, len(study.trials) + 1)
    trials = _load_trials(study, steps, should_stop, note, out)
    if trials is None or should_stop():
        out.cancelled = True
        return out
    kept = _kept(study, trials)
    note("building the report")
    rep = build_study_report(kept, trials)
    steps.tick()
    out.written, out.cancelled = write_report(rep, outdir, formats, overwrite, "study_report", steps, should_stop,
                                              note)
    if trial_reports and not out.cancelled:
        jobs = [{"id": r.id, "path": str(r.path), "outdir": str(Path(outdir) / "trials" / r.subject / r.task / r.trial),
                 "formats": list(formats), "overwrite": overwrite} for r in kept.trials]
        _batch(one_report, jobs, steps, should_stop, note, out, workers)
    return out


def trial_data_job(folder, outdir, formats, overwrite: bool = False, *, progress, should_stop,
                   note=None) -> JobOutcome:
    from app.core.formats.export import export_trial
    from app.core.formats.trial_folder import read_trial
    (note or _quiet)(f"reading {folder}")
    trial = read_trial(folder)
    out = JobOutcome(f"data of {trial.id}", outdir=Path(outdir))
    progress(1, 2)
    if should_stop():
        out.cancelled = True
        return out
    out.written = export_trial(trial, outdir, list(formats), overwrite=overwrite)
    progress(2, 2)
    return out


def study_data_job(study, outdir, formats, overwrite: bool = False, workers: int | None = None, *, progress,
                   should_stop, note=None) -> JobOutcome:
    """Every processed trial into ``outdir/<subject>/<task>/<trial>/``; with csv
    the study tables into ``outdir/tables/`` (as ``armcap export``)."""
    from app.core.formats.export import check_targets, export_trial_job
    from app.core.formats.trial_folder import TRIAL_FILE
    from app.core.report.study_report import build_study_report
    note = note or _quiet
    out = JobOutcome(f"data of {study.name}", outdir=Path(outdir))
    root = Path(outdir)
    refs = [r for r in study.trials if (Path(r.path) / TRIAL_FILE).is_file()]
    out.notes += [f"{r.id}: not processed yet, left out" for r in study.trials if r not in refs]
    steps = _Steps(progress, 0)
    jobs = [{"id": r.id, "path": str(r.path), "outdir": str(root / r.subject / r.task / r.trial),
             "formats": list(formats), "overwrite": overwrite} for r in refs]
    _batch(export_trial_job, jobs, steps, should_stop, note, out, workers)
    if "csv" in formats and not should_stop():
        steps.add(len(refs) + 1)
        trials = _load_trials(study, steps, should_stop, note, out)
        if trials is None:
            out.cancelled = True
            return out
        kept = _kept(study, trials)
        if kept.task_trials():
            rep = build_study_report(kept, trials, examples=False)
            paths = [root / "tables" / f"{t.key}.csv" for t in rep.tables]
            check_targets(paths, overwrite)
            out.written += [t.write_csv(p, overwrite=True) for t, p in zip(rep.tables, paths)]
        steps.tick()
    elif should_stop():
        out.cancelled = True
    return out


# --------------------------------------------------------------------------
# what a folder export would replace (asked before the job starts)
# --------------------------------------------------------------------------
def files_in(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.is_file()) if folder.is_dir() else []


def report_conflicts(outdir, formats, stem: str, trial_reports: bool = False) -> list[Path]:
    out = Path(outdir)
    hits = [out / f"{stem}.{f}" for f in ("pdf", "html") if f in formats]
    hits = [p for p in hits if p.exists()]
    if any(f in formats for f in ("svg", "png")):
        hits += files_in(out / "figures")
    hits += files_in(out / "tables")
    if trial_reports:
        hits += files_in(out / "trials")
    return hits


def data_conflicts(outdir, trial, formats) -> list[Path]:
    """Files :func:`app.core.formats.export.export_trial` of ``trial`` (anything with
    subject / task / trial) would write into ``outdir`` that exist."""
    from app.core.formats.export import stem_of
    out, stem = Path(outdir), stem_of(trial)
    names = []
    if "csv" in formats:
        names += ["points3d.csv", "angles.csv", "angles_corrected.csv", "ranges.csv", "camera1_points2d.csv",
                  "camera2_points2d.csv"]
    if "c3d" in formats:
        names.append(f"{stem}.c3d")
    if "trc" in formats:
        names += [f"{stem}.trc", f"{stem}.mot", f"{stem}_corrected.mot"]
    if "dltdv" in formats:
        names += [f"{stem}_{n}" for n in ("xypts.csv", "xyzpts.csv", "xyzres.csv", "offsets.csv", "dltcoefs.csv",
                                          "armcap.json")]
    return [out / n for n in names if (out / n).exists()]


# --------------------------------------------------------------------------
# the export dialog (a folder, formats, one option)
# --------------------------------------------------------------------------
