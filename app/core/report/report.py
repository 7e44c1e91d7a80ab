"""Trial and study reports: one document model, written as self-contained
HTML (figures inline as SVG, or base64 PNG) and as PDF (matplotlib
PdfPages: text and tables drawn on A4 landscape pages, then the figures),
plus the figures as PNG / SVG / PDF files and every table as CSV.  The PDF
page composition is in :mod:`.pdf_layout` (page size and margins); the tables are built in :mod:`.tables`.

A report holds the tables, the figures, the calibration summary (RMS,
leave-one-out best removal) when calibration JSONs are in the folder, the
sync offsets, the settings used and the software version.
"""
from __future__ import annotations

import datetime as _dt
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from app import __version__
from app.core.errors import ArmcapError
from app.core.report import figures as F
from app.core.report import html_writer
from app.core.report import tables as T
from app.core.report.figure_cache import FigureCache, figure_key, trial_digest
from app.core.report.pdf_layout import page_pdfs, write_pdf_pages
from app.core.report.report_table import ReportTable, task_label
from app.core.report.settings_rows import settings_rows
from app.core.report.tables_ranges import (
    all_trials_table,
    normal_rom_table,
    performance_table,
    required_range_table,
    subject_tables,
    task_range_table,
    trial_range_table,
)
from app.core.report.trial_sections import (
    add_sync,
    blank_row,
    identification_text,
    trial_data_files,
    trial_settings_table,
    unmeasured_note,
)
from app.core.study import ranges as S


# --------------------------------------------------------------------------
# the document model
# --------------------------------------------------------------------------
@dataclass
class Block:
    kind: str                                  # heading | text | pre | table | figure | plot | links
    text: str = ""
    level: int = 2
    table: ReportTable | None = None
    figure: Callable | None = None             # () -> matplotlib Figure (figure; plot: for the HTML)
    key: str = ""
    caption: str = ""
    draw: Callable | None = None               # plot: draw(ax) in place on a PDF page
    size: tuple = (5.0, 2.0)                   # plot: (w, h) inches
    cache_key: str = ""                        # figure / plot: key of its drawings in the figure cache
    items: list = field(default_factory=list)  # links: [(text, relative href)]


@dataclass
class Report:
    title: str
    subtitle: str = ""
    blocks: list[Block] = field(default_factory=list)
    csv_tables: list[ReportTable] = field(default_factory=list)     # CSV-only tables

    def heading(self, text: str, level: int = 2) -> None:
        self.blocks.append(Block("heading", text, level))

    def text(self, text: str) -> None:
        self.blocks.append(Block("text", text))

    def pre(self, text: str) -> None:
        self.blocks.append(Block("pre", text))

    def table(self, t: ReportTable | None) -> None:
        if t is None:
            return
        if t.in_document:
            self.blocks.append(Block("table", table=t))
        else:
            self.csv_tables.append(t)

    def figure(self, key: str, factory: Callable, caption: str = "", cache_key: str = "") -> None:
        """A figure on a page of its own; ``cache_key`` (:func:`.figure_cache.figure_key`)
        names what it is drawn from, so that a drawing of it is reused."""
        self.blocks.append(Block("figure", key=key, figure=factory, caption=caption, cache_key=cache_key))

    def plot(self, key: str, draw: Callable, size: tuple, factory: Callable, caption: str = "",
             cache_key: str = "") -> None:
        """A small plot in the flow of the text: ``draw(ax)`` on the PDF page,
        ``factory()`` -> Figure for the HTML."""
        self.blocks.append(Block("plot", key=key, draw=draw, size=size, figure=factory, caption=caption,
                                 cache_key=cache_key))

    def links(self, items: list[tuple[str, str]]) -> None:
        """A list of links to files beside the report (HTML; the PDF lists them)."""
        if items:
            self.blocks.append(Block("links", items=list(items)))

    @property
    def tables(self) -> list[ReportTable]:
        return [b.table for b in self.blocks if b.kind == "table"] + list(self.csv_tables)

    @property
    def figure_keys(self) -> list[str]:
        return [b.key for b in self.blocks if b.kind == "figure"]

    # -- outputs -------------------------------------------------------------
    def draw_figures(self, formats=("pdf", "html"), cache: FigureCache | None = None) -> dict:
        """key -> {format: bytes} of every figure and plot, for the given
        report formats (:func:`drawings_needed`); each figure is drawn once,
        and not at all when the cache holds its drawings (a PDF page the
        cache lacks is left to :meth:`write_pdf`: see :func:`draw_block`).
        Pass the result to :func:`release_figures` when done."""
        cache = cache if cache is not None else FigureCache()
        fig_fmts = [f for f in ("svg", "png") if f in formats]
        return {b.key: draw_block(b, drawings_needed(b, formats, fig_fmts), cache)
                for b in self.blocks if b.kind in ("figure", "plot")}

    def write(self, outdir, formats=("pdf", "html"), overwrite: bool = False, stem: str = "report",
              tables: bool = True, cache: FigureCache | None = None) -> list[Path]:
        """All requested outputs into ``outdir``: ``<stem>.pdf``, ``<stem>.html``,
        ``figures/<key>.<png|svg>`` and ``tables/<key>.csv``."""
        written, _ = write_report_steps(self, outdir, formats, overwrite, stem, tables=tables, cache=cache)
        return written

    def write_html(self, path, overwrite: bool = False, embed: str = "svg", drawn: dict | None = None,
                   csv_dir: str | None = None) -> Path:
        """Self-contained HTML (:mod:`.html_writer`): tables as HTML tables (each
        linked to ``csv_dir/<key>.csv`` when given), figures inline (SVG or base64 PNG)."""
        from app.core.formats.export import check_targets
        path = Path(path)
        check_targets([path], overwrite)
        if drawn is None:
            drawn = self.draw_figures(("html", "png") if embed == "png" else ("html",))
        return html_writer.write_html(self, path, drawn, embed=embed, csv_dir=csv_dir, now=_now())

    def write_pdf(self, path, overwrite: bool = False, drawn: dict | None = None,
                  cache: FigureCache | None = None) -> int:
        """PDF via PdfPages (page layout: :mod:`.pdf_layout`); returns the number of pages.
        A figure whose one-page PDF ``drawn`` does not hold is drawn onto its
        page of this file, and that page then kept in ``cache`` (when given)
        for the next report that shows the figure."""
        from app.core.formats.export import check_targets
        path = Path(path)
        check_targets([path], overwrite)
        own = drawn is None
        if own:
            cache = cache if cache is not None else FigureCache()
            drawn = self.draw_figures(("pdf",), cache)
        try:
            pages = {k: d["pdf"] if "pdf" in d else d["figure"] for k, d in drawn.items()
                     if "pdf" in d or "figure" in d}
            placed: dict = {}
            n = write_pdf_pages(self, path, pages, placed)
            if cache is not None and placed:
                keys = {b.key: b.cache_key for b in self.blocks if b.kind == "figure"}
                for k, data in page_pdfs(path, {k: i for k, i in placed.items() if keys.get(k)}).items():
                    cache.put(keys[k], "pdf", data)
        finally:
            if own:
                release_figures(drawn)
        return n


def drawings_needed(b: Block, formats, fig_fmts) -> set[str]:
    """The drawings of a figure or plot block the report formats use: SVG for
    the HTML, a one-page PDF for a figure of the PDF (a plot is drawn on the
    page itself), and the SVG / PNG figure files."""
    need = {"svg"} if "html" in formats else set()
    if b.kind == "figure":
        need |= {"pdf"} if "pdf" in formats else set()
        need |= set(fig_fmts)
    return need


def draw_block(b: Block, need: set[str], cache: FigureCache) -> dict:
    """{format: bytes} of one figure block: from the cache where it has them,
    else the figure made once and drawn in each missing format (and kept).
    A PDF page the cache lacks is not drawn as a PDF of its own (which would
    embed its fonts once more): the figure itself is returned under
    ``'figure'`` for the report's PDF to draw in place (:meth:`Report.write_pdf`),
    which keeps that page in the cache; :func:`release_figures` frees it."""
    out = {f: cache.get(b.cache_key, f) for f in sorted(need)}
    missing = [f for f, v in out.items() if v is None]
    if missing:
        fig = b.figure()
        in_place = "pdf" in missing
        try:
            for f in missing:
                if f == "pdf":
                    continue
                out[f] = F.figure_bytes(fig, f)
                cache.put(b.cache_key, f, out[f])
        finally:
            if not in_place:
                fig.clear()
        if in_place:
            del out["pdf"]
            out["figure"] = fig
    return out


def release_figures(drawn: dict) -> None:
    """Free the figures :func:`draw_block` left for drawing in place."""
    for d in drawn.values():
        fig = d.pop("figure", None)
        if fig is not None:
            fig.clear()


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


# --------------------------------------------------------------------------
# content: a trial
# --------------------------------------------------------------------------
def plural(n: int, word: str, many: str | None = None) -> str:
    """'1 subject', '3 subjects' ('1 task take', '2 task takes')."""
    return f"{n} {word if n == 1 else (many or word + 's')}"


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


# --------------------------------------------------------------------------
# content: a study
# --------------------------------------------------------------------------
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
        ["report by", f"armcap {__version__} on {_now()}"],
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
                          f"armcap {__version__}")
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


def trial_report_links(study, formats) -> list[tuple[str, str]]:
    """(text, href) of each trial's report as ``armcap report`` writes them
    (``trials/<subject>/<task>/<trial>/report.<html|pdf>``)."""
    fmt = "html" if "html" in formats else ("pdf" if "pdf" in formats else None)
    if fmt is None:
        return []
    return [(f"{r.id} ({task_label(r.task)})", f"trials/{r.subject}/{r.task}/{r.trial}/report.{fmt}")
            for r in study.trials]


# --------------------------------------------------------------------------
# batch entry points (process-pool friendly: plain dict in, list of str out)
# --------------------------------------------------------------------------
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


def study_report_key(study, formats, angles: str, trial_links, out) -> str:
    """The cache key of a study report: study.json, every trial's result
    files, the options and the output place."""
    parts = [trial_digest(r.path) for r in study.trials]
    sj = Path(study.path) / "study.json"
    parts.append(sj.read_text(encoding="utf-8") if sj.is_file() else "")
    return figure_key("\0".join(parts), "study_report", tuple(formats), angles, trial_links,
                      str(Path(out).resolve()))


def write_study_report(study, out, formats, angles: str = "both", trial_links=None, overwrite: bool = False,
                       trials: dict | None = None) -> list[Path]:
    """study_report.* into ``out``: from the cache when nothing it is made of
    changed, else read, built and written (its figures drawn or taken from
    the figure cache)."""
    cache = FigureCache()
    out = Path(out)
    key = study_report_key(study, formats, angles, trial_links, out)
    written = write_stored_report(cache, key, out, overwrite)
    if written is None:
        trials = trials if trials is not None else load_study_trials(study)
        rep = build_study_report(study, trials, angles=angles, trial_links=trial_links)
        written = rep.write(out, formats, overwrite=overwrite, stem="study_report", cache=cache)
        cache.put_files(key, out.absolute(), written)
    return written


def write_stored_report(cache: FigureCache, key: str, out: Path, overwrite: bool) -> list[Path] | None:
    """Write a report kept in the cache into ``out`` (one transaction, nothing
    replaced without ``overwrite``); None when the cache does not hold it."""
    from app.core.files.atomic import atomic_write_bytes
    from app.core.files.transaction import write_outputs
    files = cache.get_files(key)
    if files is None:
        return None

    def write(d: Path):
        paths = []
        for name, data in files.items():
            (d / name).parent.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(d / name, data)
            paths.append(d / name)
        return paths, False
    written, _ = write_outputs(out, overwrite, write)
    return written


def write_report_steps(rep: "Report", outdir, formats=("pdf", "html"), overwrite: bool = False,
                       stem: str = "report", tables: bool = True, should_stop=None, note=None,
                       add_steps=None, tick=None, cache: FigureCache | None = None) -> tuple[list[Path], bool]:
    """Write a report's files in steps (each figure drawn or taken from the
    figure cache, each file written), with a stop check between steps;
    returns (written paths, cancelled).

    ``add_steps(n)`` announces the number of steps, ``tick()`` reports one
    done, ``note(text)`` says what is being done — for a progress dialog.
    Nothing is overwritten without ``overwrite`` (checked before any work).
    The folder is written as one transaction (app.core.files.transaction): it
    holds the old report or the new one; a cancelled run leaves the old one."""
    from app.core.files.transaction import write_outputs
    cache = cache if cache is not None else FigureCache()
    return write_outputs(outdir, overwrite, lambda d: _write_report_steps(
        rep, d, outdir, formats, overwrite, stem, tables, should_stop, note, add_steps, tick, cache))


def _write_report_steps(rep, out, final, formats, overwrite, stem, tables, should_stop, note, add_steps, tick,
                        cache):
    from app.core.formats.export import check_targets
    stop = should_stop or (lambda: False)
    note = note or (lambda _t: None)
    tick = tick or (lambda: None)
    out, final = Path(out), Path(final)
    bad = [f for f in formats if f not in ("pdf", "html", "svg", "png")]
    if bad:
        raise ArmcapError(f"unknown report format(s) {', '.join(bad)}; choose pdf, html, svg, png")
    fig_fmts = [f for f in ("svg", "png") if f in formats]
    planned = [final / f"{stem}.{f}" for f in ("pdf", "html") if f in formats]
    planned += [final / "figures" / f"{k}.{f}" for k in rep.figure_keys for f in fig_fmts]
    if tables:
        planned += [final / "tables" / f"{t.key}.csv" for t in rep.tables]
    check_targets(planned, overwrite)
    blocks = [b for b in rep.blocks if b.kind in ("figure", "plot")]
    file_keys = set(rep.figure_keys)
    if add_steps:
        add_steps(len(blocks) + len(file_keys) * bool(fig_fmts) + ("pdf" in formats) + ("html" in formats) + bool(tables))
    drawn: dict = {}
    try:
        return _draw_and_write(rep, out, formats, stem, tables, stop, note, tick, cache, blocks, fig_fmts, drawn)
    finally:
        release_figures(drawn)


def _draw_and_write(rep, out, formats, stem, tables, stop, note, tick, cache, blocks, fig_fmts, drawn):
    from app.core.files.atomic import atomic_write_bytes
    written = []
    for b in blocks:
        if stop():
            return written, True
        note(f"drawing {b.key}")
        drawn[b.key] = draw_block(b, drawings_needed(b, formats, fig_fmts), cache)
        tick()
    for f in ("pdf", "html"):
        if f in formats:
            if stop():
                return written, True
            note(f"writing {stem}.{f}")
            if f == "html":
                rep.write_html(out / f"{stem}.{f}", overwrite=True, drawn=drawn, csv_dir="tables" if tables else None)
            else:
                rep.write_pdf(out / f"{stem}.{f}", overwrite=True, drawn=drawn, cache=cache)
            written.append(out / f"{stem}.{f}")
            tick()
    if fig_fmts:
        for k in rep.figure_keys:
            if stop():
                return written, True
            for f in fig_fmts:
                p = out / "figures" / f"{k}.{f}"
                p.parent.mkdir(parents=True, exist_ok=True)
                atomic_write_bytes(p, drawn[k][f])
                written.append(p)
            tick()
    if tables:
        if stop():
            return written, True
        note("writing the tables")
        written += [t.write_csv(out / "tables" / f"{t.key}.csv", overwrite=True) for t in rep.tables]
        tick()
    return written, False
