"""Hook the results and export tools into a main window with one call: :func:`install_results_tools`.

Adds a "Study results" page beside the trial page of the window's
``pages`` (:class:`~app.widgets.results.QtResultsView`: its own tab, so the
tables never squeeze the videos and graphs) and a Results menu:

* Study results — show the page; the tables are (re)read on a worker when
  the page is shown after a change.
* Export stick diagrams… / angle–time graphs… (raw, or with the initial
  deviation subtracted) — the current trial's matplotlib figure
  (:mod:`app.core.report.figures`) as PNG, SVG or PDF.
* Export trial report… / study report… — PDF, HTML, figures and table CSVs
  (:mod:`app.core.report.trial_report`, :mod:`app.core.report.study_report`); the study report optionally with every
  trial's report (:func:`app.core.study.batch.run_batch`).
* Export trial data… / study data… — CSV, C3D, OpenSim TRC/MOT, DLTdv8
  (:mod:`app.core.formats.export`).

Every job runs on a worker thread (the workbench's
:class:`~app.workbench.workers.FunctionWorker`) with a progress dialog and
Cancel; the window stays usable.  Errors are logged and shown (the window's
``show_error``).  Asking and doing are apart, so tests call the doing
directly: ``ask_figure_path``, ``ask_export`` and ``ask_overwrite`` are plain
callables on :class:`ResultsTools` a test may replace; ``export_*`` do the
work without asking.  An existing file is only replaced after
``ask_overwrite`` said yes.  One export job runs at a time (matplotlib's
settings are process-wide); reading the results table is a job of its own.
"""
from __future__ import annotations

import functools
import logging
from pathlib import Path

from PySide6.QtCore import QObject, Qt, Signal
from PySide6.QtGui import QAction
from PySide6.QtWidgets import (
    QCheckBox,
    QDialog,
    QDialogButtonBox,
    QFileDialog,
    QFormLayout,
    QHBoxLayout,
    QLineEdit,
    QMainWindow,
    QMenu,
    QMessageBox,
    QProgressDialog,
    QPushButton,
)

from app.widgets.edit_tools import find_menu  # one menu lookup for the installed tools
from app.widgets.results import QtResultsView, study_results

log = logging.getLogger(__name__)

from app.workbench.report_jobs import (
    DATA_FORMATS,
    EXPORTS,
    FIGURE_FILTERS,
    FIGURES,
    REPORT_FORMATS,
    JobOutcome,
    data_conflicts,
    figure_job,
    files_in,
    report_conflicts,
    study_data_job,
    study_report_job,
    trial_data_job,
    trial_report_job,
    write_report,
)


class ExportDialog(QDialog):
    """Folder, format check boxes and an optional extra check box."""

    def __init__(self, title: str, folder: Path, formats: dict, checked, option: str | None = None,
                 parent=None):
        super().__init__(parent)
        self.setWindowTitle(title)
        self.folder = QLineEdit(str(folder))
        browse = QPushButton("Browse…")
        browse.clicked.connect(self._browse)
        row = QHBoxLayout()
        row.addWidget(self.folder, 1)
        row.addWidget(browse)
        form = QFormLayout(self)
        form.addRow("output folder:", row)
        self.boxes = {}
        fl = QHBoxLayout()
        for f, label in formats.items():
            b = QCheckBox(label)
            b.setChecked(f in checked)
            self.boxes[f] = b
            fl.addWidget(b)
        form.addRow("formats:", fl)
        self.option = QCheckBox(option) if option else None
        if self.option is not None:
            form.addRow("", self.option)
        bb = QDialogButtonBox(QDialogButtonBox.StandardButton.Ok | QDialogButtonBox.StandardButton.Cancel)
        bb.accepted.connect(self.accept)
        bb.rejected.connect(self.reject)
        form.addRow(bb)

    def _browse(self) -> None:
        d = QFileDialog.getExistingDirectory(self, "Output folder", self.folder.text())
        if d:
            self.folder.setText(d)

    def request(self) -> tuple[Path, list[str], bool]:
        return (Path(self.folder.text()).expanduser(), [f for f, b in self.boxes.items() if b.isChecked()],
                bool(self.option is not None and self.option.isChecked()))


# --------------------------------------------------------------------------
# the window side
# --------------------------------------------------------------------------
class ResultsTools(QObject):
    """The results page, the export actions and their jobs for one window.

    Signals: ``jobStarted(title)``, ``jobProgress(done, total)``,
    ``jobFinished(JobOutcome)``, ``jobFailed(title, message)``,
    ``resultsReady(StudyResults)``.
    """

    jobStarted = Signal(str)
    jobProgress = Signal(int, int)
    jobNote = Signal(str)
    jobFinished = Signal(object)
    jobFailed = Signal(str, str)
    resultsReady = Signal(object)

    def __init__(self, window: QMainWindow):
        super().__init__(window)
        self.window = window
        self.view = QtResultsView()
        self.view.setObjectName("resultsPage")
        self.job = None                     # the running export (FunctionWorker)
        self.job_title = ""
        self.progress_dialog: QProgressDialog | None = None
        self._compute = None                # the running results read
        self._stale = True
        self.batch_workers: int | None = None     # run_batch workers (None = every core)
        self.ask_figure_path = self._ask_figure_path
        self.ask_export = self._ask_export
        self.ask_overwrite = self._ask_overwrite
        self.last_outcome: JobOutcome | None = None
        self._outcome: JobOutcome | None = None
        self._cancelling = False
        self.cancel_action = QAction("Cancel export", window)
        self.cancel_action.setObjectName("action_cancel_export")
        self.cancel_action.setEnabled(False)
        self.cancel_action.triggered.connect(lambda _c=False: self.cancel_job())
        self.trial_actions: list[QAction] = []
        self.view.refreshRequested.connect(self.refresh_results)
        self.jobNote.connect(self._on_note)

    # -- the window's data --------------------------------------------------------
    @property
    def state(self):
        return getattr(self.window, "state", None)

    def current_trial_folder(self) -> Path | None:
        """The processed folder of the trial the window shows (None if none / not processed)."""
        from app.core.formats.trial_folder import TRIAL_FILE
        st = self.state
        trial = st.trial if st is not None else None
        if trial is None or not trial.entry.results:
            return None
        p = trial.project.path(trial.entry.results)
        return p if p is not None and (p / TRIAL_FILE).is_file() else None

    def current_study(self):
        """A :class:`~app.core.formats.trial_folder.StudyData` over the window's project (its trials with a
        results folder, checks of the tracker marked; unprocessed ones are noted by the jobs) - what
        ``armcap study process`` and ``armcap report`` read."""
        from app.workbench.study_ops import study_data
        st = self.state
        p = st.project if st is not None else None
        return None if p is None else study_data(p)

    def _default_dir(self, *parts) -> Path:
        st = self.state
        root = st.project.root if st is not None and st.project is not None and st.project.root else Path.home()
        return Path(root, "reports", *parts)

    def _error(self, title: str, message: str, details: str = "") -> None:
        show = getattr(self.window, "show_error", None)
        if show is not None:
            show(title, message, details)                  # logs, records and shows it
        else:
            log.error("%s: %s", title, message)
            QMessageBox.warning(self.window, title, message)

    def _status(self, text: str, ms: int = 10000) -> None:
        self.window.statusBar().showMessage(text, ms)

    # -- asking (replaceable) ------------------------------------------------------
    def _ask_figure_path(self, kind: str, suggestion: Path) -> Path | None:
        filters = ";;".join(FIGURE_FILTERS.values())
        path, chosen = QFileDialog.getSaveFileName(self.window, f"Export the {FIGURES[kind]}", str(suggestion),
                                                   filters, FIGURE_FILTERS["png"],
                                                   QFileDialog.Option.DontConfirmOverwrite)
        if not path:
            return None
        p = Path(path)
        if p.suffix.lower().lstrip(".") not in FIGURE_FILTERS:
            ext = next((k for k, v in FIGURE_FILTERS.items() if v == chosen), "png")
            p = p.with_name(f"{p.name}.{ext}")
        return p

    def _ask_export(self, kind: str, suggestion: Path):
        """(folder, formats, option) or None."""
        if kind.endswith("report"):
            formats, checked = {f: f.upper() for f in REPORT_FORMATS}, ("pdf", "html")
            option = "each trial's report too (trials/<subject>/<task>/<trial>/)" if kind == "study_report" else None
        else:
            formats, checked, option = DATA_FORMATS, ("csv", "c3d", "trc"), None
        dlg = ExportDialog(EXPORTS[kind] + "…", suggestion, formats, checked, option, self.window)
        if dlg.exec() != QDialog.DialogCode.Accepted:
            return None
        req = dlg.request()
        return req if req[1] else None

    def _ask_overwrite(self, paths: list[Path]) -> bool:
        shown = "\n".join(str(p) for p in paths[:8]) + (f"\n… and {len(paths) - 8} more" if len(paths) > 8 else "")
        r = QMessageBox.question(self.window, "Replace files?",
                                 f"{len(paths)} file(s) exist and would be replaced:\n{shown}",
                                 QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.No,
                                 QMessageBox.StandardButton.No)
        return r == QMessageBox.StandardButton.Yes

    # -- actions: ask, then do ----------------------------------------------------
    def _need_trial(self) -> Path | None:
        folder = self.current_trial_folder()
        if folder is None:
            self._error("Nothing to export", "open a processed trial first (Process ▸ Process this trial)")
        return folder

    def _need_study(self):
        study = self.current_study()
        if study is None or not study.trials:
            self._error("Nothing to export", "the project has no processed trials")
            return None
        return study

    def figure_action(self, kind: str):
        folder = self._need_trial()
        if folder is None:
            return None
        from app.core.formats.export import stem_of
        tid = self.state.trial.entry
        path = self.ask_figure_path(kind, self._default_dir() / f"{stem_of(tid)}_{kind}.png")
        if path is None:
            return None
        overwrite = False
        if Path(path).exists():
            if not self.ask_overwrite([Path(path)]):
                return None
            overwrite = True
        return self.export_figure(kind, path, overwrite, folder=folder)

    def export_action(self, kind: str):
        if kind.startswith("trial"):
            folder = self._need_trial()
            if folder is None:
                return None
            e = self.state.trial.entry
            req = self.ask_export(kind, self._default_dir(e.subject, e.task, e.trial) if kind == "trial_report"
                                  else self._default_dir("data", e.subject, e.task, e.trial))
        else:
            if self._need_study() is None:
                return None
            req = self.ask_export(kind, self._default_dir("study" if kind == "study_report" else "data"))
        if req is None:
            return None
        outdir, formats, option = req
        conflicts = self.conflicts(kind, outdir, formats, option)
        if conflicts and not self.ask_overwrite(conflicts):
            return None
        overwrite = bool(conflicts)
        if kind == "trial_report":
            return self.export_trial_report(outdir, formats, overwrite)
        if kind == "study_report":
            return self.export_study_report(outdir, formats, overwrite, trial_reports=option)
        if kind == "trial_data":
            return self.export_trial_data(outdir, formats, overwrite)
        return self.export_study_data(outdir, formats, overwrite)

    def conflicts(self, kind: str, outdir, formats, option: bool = False) -> list[Path]:
        """Existing files the export would replace."""
        if kind == "trial_report":
            return report_conflicts(outdir, formats, "report")
        if kind == "study_report":
            return report_conflicts(outdir, formats, "study_report", option)
        if kind == "trial_data":
            return data_conflicts(outdir, self.state.trial.entry, formats)
        study = self.current_study()
        hits = []
        for r in study.trials:
            hits += data_conflicts(Path(outdir) / r.subject / r.task / r.trial, r, formats)
        return hits + (files_in(Path(outdir) / "tables") if "csv" in formats else [])

    # -- doing (no questions) ------------------------------------------------------
    def export_figure(self, kind: str, path, overwrite: bool = False, folder=None):
        folder = folder or self._need_trial()
        if folder is None:
            return None
        return self.start_job(f"Exporting the {FIGURES.get(kind, kind)}",
                              functools.partial(figure_job, folder, kind, Path(path), overwrite))

    def export_trial_report(self, outdir, formats=("pdf", "html"), overwrite: bool = False, folder=None):
        folder = folder or self._need_trial()
        if folder is None:
            return None
        return self.start_job("Exporting the trial report",
                              functools.partial(trial_report_job, folder, Path(outdir), list(formats), overwrite))

    def export_study_report(self, outdir, formats=("pdf", "html"), overwrite: bool = False,
                            trial_reports: bool = False, study=None):
        study = study or self._need_study()
        if study is None:
            return None
        return self.start_job("Exporting the study report",
                              functools.partial(study_report_job, study, Path(outdir), list(formats), overwrite,
                                                trial_reports, self.batch_workers))

    def export_trial_data(self, outdir, formats=("csv", "c3d", "trc"), overwrite: bool = False, folder=None):
        folder = folder or self._need_trial()
        if folder is None:
            return None
        return self.start_job("Exporting the trial data",
                              functools.partial(trial_data_job, folder, Path(outdir), list(formats), overwrite))

    def export_study_data(self, outdir, formats=("csv", "c3d", "trc"), overwrite: bool = False, study=None):
        study = study or self._need_study()
        if study is None:
            return None
        return self.start_job("Exporting the study data",
                              functools.partial(study_data_job, study, Path(outdir), list(formats), overwrite,
                                                self.batch_workers))

    # -- the job machinery -----------------------------------------------------------
    @property
    def busy(self) -> bool:
        return self.job is not None

    def start_job(self, title: str, fn):
        """Run ``fn(progress=, should_stop=, note=)`` on a worker with a progress dialog;
        ``jobFinished(outcome or None)`` when its thread is done."""
        from app.workbench.workers import FunctionWorker
        if self.job is not None:
            self._status(f"{self.job_title} is still running; wait or cancel it first", 8000)
            return None
        w = FunctionWorker(functools.partial(fn, note=self.jobNote.emit), name=title, parent=self)
        w.progress.connect(self._on_progress)
        w.result.connect(self._on_result)
        w.failed.connect(self._on_failed)
        w.finished.connect(self._on_thread_done)
        self.job, self.job_title, self._outcome, self._cancelling = w, title, None, False
        dlg = QProgressDialog(f"{title}…", "Cancel", 0, 0, self.window)
        dlg.setWindowTitle(title)
        dlg.setWindowModality(Qt.WindowModality.NonModal)
        dlg.setAutoClose(False)
        dlg.setAutoReset(False)
        dlg.setMinimumDuration(0)
        dlg.setMinimumWidth(420)
        dlg.canceled.connect(self.cancel_job)
        self.progress_dialog = dlg
        self.cancel_action.setEnabled(True)
        log.info("%s started", title)
        w.start()
        dlg.show()
        self.jobStarted.emit(title)
        return w

    def cancel_job(self) -> None:
        if self.job is None or self._cancelling:
            return
        self._cancelling = True
        self.job.cancel()
        text = f"{self.job_title}: stopping after the current step…"
        self._status(text)
        if self.progress_dialog is not None:
            self.progress_dialog.setLabelText(text)

    def _on_note(self, text: str) -> None:
        if self.progress_dialog is not None and not self._cancelling:
            self.progress_dialog.setLabelText(f"{self.job_title}: {text}")

    def _on_progress(self, done: int, total: int) -> None:
        if self.sender() is not self.job:
            return
        if self.progress_dialog is not None:
            self.progress_dialog.setMaximum(max(total, 1))
            self.progress_dialog.setValue(done)
        self.jobProgress.emit(done, total)

    def _close_dialog(self) -> None:
        dlg, self.progress_dialog = self.progress_dialog, None
        if dlg is not None:
            dlg.canceled.disconnect(self.cancel_job)
            dlg.close()
            dlg.deleteLater()

    def _on_result(self, outcome: JobOutcome) -> None:
        self._outcome = outcome
        msg = outcome.summary()
        log.info("%s", msg)
        for n in outcome.notes:
            log.info("%s: %s", outcome.title, n)
        if outcome.errors:
            self._error(f"{outcome.title}: {len(outcome.errors)} failed",
                        "\n".join(outcome.errors[:10]) + ("\n…" if len(outcome.errors) > 10 else ""),
                        "\n".join(outcome.errors))
        self._status(msg, 15000)

    def _on_failed(self, message: str, tb: str) -> None:
        title = self.job_title.replace("Exporting", "Export of")
        self._error(f"{title} failed", message, tb)
        self.jobFailed.emit(title, message)

    def _on_thread_done(self) -> None:
        w = self.sender()
        if w is not self.job:
            return
        self.job = None
        self.cancel_action.setEnabled(False)
        self._close_dialog()
        w.deleteLater()
        self.last_outcome, self._outcome = self._outcome, None
        self.jobFinished.emit(self.last_outcome)

    # -- the results view -------------------------------------------------------------
    @property
    def shown(self) -> bool:
        """The results page is the window's current page."""
        pages = getattr(self.window, "pages", None)
        return pages is not None and pages.currentWidget() is self.view

    def show_results(self) -> None:
        """Bring the results page to the front and read the tables."""
        pages = getattr(self.window, "pages", None)
        if pages is not None:
            pages.setCurrentWidget(self.view)
        self.refresh_results()

    def _page_changed(self) -> None:
        if self.shown and self._stale:
            self.refresh_results()

    def mark_stale(self) -> None:
        self._stale = True
        if self.shown:
            self.refresh_results()

    def refresh_results(self):
        """Read the study's tables again (worker); ``resultsReady`` when shown."""
        from app.workbench.workers import FunctionWorker
        study = self.current_study()
        if study is None:
            self.view.set_results(None)
            self.view.set_status("open a study or project first")
            return None
        if self._compute is not None:
            self._compute.cancel()                  # its answer is dropped
        w = FunctionWorker(functools.partial(study_results, study), name="reading the study results", parent=self)
        w.progress.connect(self._results_progress)
        w.result.connect(self._results_ready)
        w.failed.connect(self._results_failed)
        w.finished.connect(self._compute_done)
        self._compute = w
        self._stale = False
        self.view.set_status("reading the processed trials…")
        w.start()
        return w

    def _results_progress(self, done: int, total: int) -> None:
        if self.sender() is self._compute:
            self.view.set_status(f"reading trials {done} / {total}…")

    def _results_ready(self, res) -> None:
        if self.sender() is not self._compute or res is None:
            return
        self.view.set_results(res)
        trial = self.state.trial if self.state is not None else None
        self.view.set_current_trial(trial.id if trial is not None else None)
        n = len(res.trials)
        self.view.set_status(f"{n} trial{'' if n == 1 else 's'} read" + (f"; {len(res.problems)} left out"
                                                                 if res.problems else ""))
        self.resultsReady.emit(res)

    def _results_failed(self, message: str, tb: str) -> None:
        if self.sender() is not self._compute:
            return
        self.view.set_status(f"cannot build the tables: {message}")
        self._error("Study results", message, tb)

    def _compute_done(self) -> None:
        w = self.sender()
        if w is self._compute:
            self._compute = None
        if w is not None:
            w.deleteLater()

    def _trial_changed(self, trial) -> None:
        on = trial is not None
        for a in self.trial_actions:
            a.setEnabled(on)
        if on:
            self.view.set_current_trial(trial.id)

    def shutdown(self, wait_ms: int = 30000) -> None:
        """Stop the jobs and wait for their threads (the window is closing)."""
        running = [w for w in (self.job, self._compute) if w is not None]
        for w in running:
            w.cancel()
        for w in running:
            if not w.wait(wait_ms):
                log.error("%s did not stop within %d ms", w.name, wait_ms)
        self._close_dialog()


def install_results_tools(window: QMainWindow) -> ResultsTools:
    """Add the study-results page (to ``window.pages``) and the Results menu (exports) to ``window``;
    returns the tools (also ``window.results_tools``)."""
    tools = ResultsTools(window)
    pages = getattr(window, "pages", None)
    if pages is not None:
        pages.addTab(tools.view, "Study results")
        pages.currentChanged.connect(lambda _i: tools._page_changed())
        view = find_menu(window, "View")
        if view is not None:
            for k, text in ((0, "&Trial page"), (1, "Study &results page")):
                a = QAction(text, window)
                a.setObjectName(f"action_page_{k}")
                a.setShortcut(f"Ctrl+{k + 1}")
                a.triggered.connect(lambda _c=False, w=pages.widget(k): pages.setCurrentWidget(w))
                view.addAction(a)
    menu = QMenu("&Results", window)
    before = next((a for a in window.menuBar().actions() if a.text().replace("&", "").lower() == "settings"), None)
    if before is not None:
        window.menuBar().insertMenu(before, menu)
    else:
        window.menuBar().addMenu(menu)

    def act(text: str, name: str, slot, tip: str = "") -> QAction:
        a = QAction(text, window)
        a.setObjectName(f"action_{name}")
        a.setToolTip(tip or text)
        a.triggered.connect(lambda _c=False: slot())
        menu.addAction(a)
        return a
    act("Study &results", "study_results", tools.show_results,
        "the study's tables (Tables 4.1–4.3, 4.5–4.9, Appendix C) beside the normal range of motion")
    menu.addSeparator()
    figs = [act(f"Export {text}…", f"export_{kind}", lambda k=kind: tools.figure_action(k),
                f"the current trial's {text} as PNG, SVG or PDF") for kind, text in FIGURES.items()]
    menu.addSeparator()
    rep = act("Export &trial report…", "export_trial_report", lambda: tools.export_action("trial_report"),
              "PDF / HTML report of the current trial, its figures and tables")
    act("Export &study report…", "export_study_report", lambda: tools.export_action("study_report"),
        "PDF / HTML report of the study (Tables 2.1, 4.1–4.9, Appendix C), figures and table CSVs")
    menu.addSeparator()
    data = act("Export trial &data (C3D, TRC/MOT, CSV, DLTdv)…", "export_trial_data",
               lambda: tools.export_action("trial_data"))
    act("Export study d&ata…", "export_study_data", lambda: tools.export_action("study_data"),
        "every processed trial's data, and the study tables as CSV")
    menu.addSeparator()
    menu.addAction(tools.cancel_action)
    tools.menu = menu
    tools.trial_actions = figs + [rep, data]
    st = tools.state
    if st is not None:
        st.trialChanged.connect(tools._trial_changed)
        st.projectChanged.connect(lambda _p: tools.mark_stale())
        tools._trial_changed(st.trial)
    done = getattr(window, "processingFinished", None)
    if done is not None:
        done.connect(lambda _c: tools.mark_stale())
    shutdown = getattr(window, "shutdown", None)
    if shutdown is not None:          # the window's shutdown stops these threads too
        @functools.wraps(shutdown)
        def _shutdown(*a, **kw):
            tools.shutdown()
            return shutdown(*a, **kw)
        window.shutdown = _shutdown
    window.results_tools = tools
    return tools


__all__ = ["ExportDialog", "JobOutcome", "ResultsTools", "figure_job", "install_results_tools", "study_data_job",
           "study_report_job", "trial_data_job", "trial_report_job", "write_report"]
