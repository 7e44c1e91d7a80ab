"""A new study in the window: File ▸ New study, subjects, tasks, trials, dropped videos.

:func:`install_study_tools` adds to a :class:`~app.widgets.main_window.MainWindow`
a ``Study`` menu (New study…, Add subject…, Add task…, Add trial…,
Sessions and calibrations…, Camera offset…) - "New study…" also in the File
menu - and accepts videos dropped on the window: two files or a folder become
a trial, the cameras paired by their names (``*cam1*`` / ``*cam2*``), else the
Add-trial dialog asks, with the order shown and a Swap button.

Asking is kept apart from doing (as in the main window): every change is a
:class:`StudyTools` method that runs headless (``new_study``, ``add_subject``,
``add_task``, ``add_trial``, ``remove_trial``, ``set_check``, ``drop``),
calling :mod:`app.workbench.study_ops` - the same operations as the
``armcap study`` commands.  The dialogs (:mod:`app.widgets.study_dialogs`) only collect their arguments.
Videos are referenced where they are, never copied.
"""
from __future__ import annotations

import logging
from pathlib import Path

from PySide6.QtCore import QEvent, QObject, Signal
from PySide6.QtGui import QAction
from PySide6.QtWidgets import QDialog, QInputDialog

from app.core.errors import ArmcapError
from app.widgets.study_dialogs import AddTrialDialog, NewStudyDialog
from app.workbench.study_view import is_video, pair_videos

log = logging.getLogger(__name__)


# --------------------------------------------------------------------------- the doing
class StudyTools(QObject):
    """The window's study editing (see the module docstring).  ``changed`` after every change."""

    changed = Signal()

    def __init__(self, window):
        super().__init__(window)
        self.window = window
        self.state = window.state
        self.last_dialog: QDialog | None = None
        self.actions: dict[str, QAction] = {}
        window.setAcceptDrops(True)
        window.installEventFilter(self)
        window.trialOpened.connect(self._opened)

    def _opened(self, trial_id: str) -> None:
        """A trial without labels (never tracked) opens in the guided labelling on each camera's own
        first frames (:func:`app.workbench.label_session.new_trial_grid`)."""
        trial, lab = self.state.trial, getattr(self.window, "labelling", None)
        if trial is None or lab is None or trial.id != trial_id or lab.on:
            return
        e = trial.entry
        if e.seeds or e.results or trial.results is not None:
            return
        lab.set_mode(True)
        self.window.statusBar().showMessage(
            f"{trial_id} has no labels yet: label the markers in the first two frames of each camera (the "
            "banner names the next one; a click near a blob snaps to it), then File ▸ Save and Process", 20000)

    @property
    def project(self):
        return self.state.project

    def _ops(self):
        from app.workbench import study_ops
        return study_ops

    def _fail(self, title: str, err) -> None:
        self.window.show_error(title, str(err))

    def _changed(self, select: str | None = None) -> None:
        self.state.mark_dirty()
        browser = getattr(self.window, "browser", None)
        if browser is not None:
            browser.refresh()
            if select:
                browser.select(select)
        self.changed.emit()

    # -- doing -------------------------------------------------------------------------------------
    def new_study(self, folder, tasks=None) -> bool:
        """Make a study in ``folder`` (saved at once) and show it; False (message shown) if refused."""
        if not self.window.maybe_save():
            return False
        try:
            project = self._ops().new_study(Path(folder), tasks=list(tasks) if tasks else None)
        except (ArmcapError, OSError) as err:
            self._fail("No new study", err)
            return False
        self.window._close_trial()
        self.state.set_project(project)
        self.window._add_recent(project.root)
        self.window.statusBar().showMessage(f"new study in {project.root}: add a subject, then its trials "
                                            "(Study menu, the browser's buttons, or drop two videos)", 15000)
        return True

    def _need_project(self) -> bool:
        if self.project is None:
            self._fail("No study", "make a study first (File ▸ New study) or open one")
            return False
        return True

    def add_subject(self, name: str) -> bool:
        if not self._need_project():
            return False
        try:
            name = self._ops().add_subject(self.project, name.strip())
        except (ArmcapError, ValueError) as err:
            self._fail("Subject not added", err)
            return False
        self._changed()
        self.window.statusBar().showMessage(
            f"subject {name} added: add its standard-position take and its trials (right-click {name}, + Trial, "
            "or drop two videos)", 15000)
        return True

    def add_task(self, name: str) -> bool:
        if not self._need_project():
            return False
        name = name.strip()
        if not name:
            return False
        if name in self.project.tasks:
            self._fail("Task not added", f"the study already has a task '{name}'")
            return False
        self.project.tasks.append(name)
        self._changed()
        return True

    def add_trial(self, subject: str, task: str, videos, standard: bool = False, session: str | None = None,
                  trial: str | None = None, check: bool = False):
        """Add a trial (``videos`` per camera); returns its entry, or None (the reason shown)."""
        if not self._need_project():
            return None
        try:
            entry = self._ops().add_trial(self.project, subject, task, [Path(v) for v in videos],
                                          standard=standard, session=session, trial=trial, check=check)
        except (ArmcapError, ValueError, OSError) as err:
            self._fail("Trial not added", err)
            return None
        self._changed(entry.id)
        return entry

    def remove_trial(self, trial_id: str) -> bool:
        p = self.project
        try:
            entry = p.trial(trial_id)
        except ArmcapError as err:
            self._fail("Not removed", err)
            return False
        if self.state.trial is not None and self.state.trial.id == trial_id:
            self.window._close_trial()
        p.trials.remove(entry)
        self.window.statusBar().showMessage(f"{trial_id} removed from the study (its videos and files are kept)",
                                            10000)
        self._changed()
        return True

    def remove_subject(self, subject: str) -> bool:
        return self._remove_name("subject", subject, self.project.subjects)

    def remove_task(self, task: str) -> bool:
        return self._remove_name("task", task, self.project.tasks)

    def _remove_name(self, kind: str, name: str, names: list) -> bool:
        """Remove a subject or task (``kind``) from the study's list, once no trial has it."""
        if any(getattr(t, kind) == name for t in self.project.trials):
            self._fail("Not removed", f"{kind} {name} still has trials: remove them first")
            return False
        if name in names:
            names.remove(name)
        self._changed()
        return True

    def set_check(self, trial_id: str, on: bool) -> None:
        self.project.trial(trial_id).check = bool(on)
        self._changed(trial_id)

    def drop(self, paths, subject: str | None = None, task: str | None = None) -> AddTrialDialog | None:
        """Dropped files or a folder: the Add-trial dialog, prefilled with the videos in camera order
        (a note when the names did not say which is which); None (a message) when they make no trial."""
        if not self._need_project():
            return None
        pairing = pair_videos(paths)
        if len(pairing.videos) < 2:
            self._fail("Not a trial", pairing.why)
            return None
        return self.ask_trial(subject, task, pairing.videos, "" if pairing.sure else pairing.why)

    # -- asking ------------------------------------------------------------------------------------
    def _selected(self) -> tuple[str | None, str | None]:
        browser = getattr(self.window, "browser", None)
        return browser.selected_subject_task() if browser is not None else (None, None)

    def ask_new_study(self) -> NewStudyDialog:
        dlg = NewStudyDialog(str(self.window._last_folder()), self.window)
        dlg.accepted.connect(lambda: self.new_study(*dlg.values()))
        self._show(dlg)
        return dlg

    def ask_subject(self) -> None:
        if not self._need_project():
            return
        n = len(self.project.subjects) + 1
        name, ok = QInputDialog.getText(self.window, "Add a subject", "subject (e.g. S01):", text=f"S{n:02d}")
        if ok and name.strip():
            self.add_subject(name)

    def ask_task(self) -> None:
        if not self._need_project():
            return
        name, ok = QInputDialog.getText(self.window, "Add a task", "task name:")
        if ok:
            self.add_task(name)

    def ask_trial(self, subject=None, task=None, videos=(), note: str = "") -> AddTrialDialog | None:
        if not self._need_project():
            return None
        s, t = self._selected()
        subject = subject or s or (self.project.subjects[-1] if self.project.subjects else None)
        task = task or t
        dlg = AddTrialDialog(self.project, subject, task, videos, note, parent=self.window)
        if subject and task:
            dlg.trial.setPlaceholderText(f"next free number ({self._ops().next_trial_number(self.project, subject, task)})")

        def done():
            v = dlg.values()
            entry = self.add_trial(v["subject"], v["task"], v["videos"], v["standard"], v["session"], v["trial"],
                                   v["check"])
            if entry is not None:
                self.window.statusBar().showMessage(
                    f"{entry.id} added: calibrate its session (Study ▸ Sessions), then double-click it to open "
                    "it and label its markers, then process it",
                    15000)
        dlg.accepted.connect(done)
        self._show(dlg)
        return dlg

    def _show(self, dlg: QDialog) -> None:
        self.last_dialog = dlg
        dlg.open()                                  # window-modal, does not block (tests accept it)

    # -- drops -------------------------------------------------------------------------------------
    def eventFilter(self, obj, ev):  # noqa: N802 - Qt name
        t = ev.type()
        if t in (QEvent.Type.DragEnter, QEvent.Type.DragMove):
            md = ev.mimeData()
            if md.hasUrls() and any(is_video(u.toLocalFile()) or Path(u.toLocalFile()).is_dir()
                                    for u in md.urls()):
                ev.acceptProposedAction()
                return True
        elif t == QEvent.Type.Drop:
            md = ev.mimeData()
            if md.hasUrls():
                paths = [Path(u.toLocalFile()) for u in md.urls() if u.isLocalFile()]
                if paths:
                    ev.acceptProposedAction()
                    self.drop(paths)
                    return True
        return super().eventFilter(obj, ev)


def _menu(window, title: str):
    want = title.replace("&", "").lower()
    for a in window.menuBar().actions():
        if a.menu() is not None and a.text().replace("&", "").lower() == want:
            return a.menu()
    return None


STUDY_ACTIONS = {
    "new_study": ("New &study…", "create a study folder: subjects, tasks, trials from your own videos"),
    "add_subject": ("Add &subject…", "a subject of the study"),
    "add_task": ("Add &task…", "a task of the study (besides the thesis's standard, drinking, fork, spoon)"),
    "add_trial": ("Add t&rial…", "a trial from each camera's video (or drop two videos on the window)"),
    "sessions": ("Sessions and &calibrations…", "the recording sessions and each camera's calibration"),
    "sync": ("Camera &offset…", "the camera offset of the open trial, found from the videos, with its evidence"),
    "process_ready": ("&Process all ready trials", "every trial with its calibrations, labels and videos, "
                      "standard-position takes first (progress and Cancel in the status bar)"),
}


def install_study_tools(window) -> StudyTools:
    """Add the Study menu, File ▸ New study and video drops to ``window``; returns the tools."""
    tools = StudyTools(window)
    menu = window.menuBar().addMenu("Stu&dy")
    file_menu = _menu(window, "File")
    for aid, (text, tip) in STUDY_ACTIONS.items():
        a = QAction(text, window)
        a.setObjectName(f"action_{aid}")
        a.setToolTip(tip)
        a.setStatusTip(tip)
        tools.actions[aid] = a
        menu.addAction(a)
    A = tools.actions
    A["new_study"].triggered.connect(lambda _=False: tools.ask_new_study())
    A["add_subject"].triggered.connect(lambda _=False: tools.ask_subject())
    A["add_task"].triggered.connect(lambda _=False: tools.ask_task())
    A["add_trial"].triggered.connect(lambda _=False: tools.ask_trial())
    A["sessions"].triggered.connect(lambda _=False: open_sessions(window))
    A["sync"].triggered.connect(lambda _=False: open_sync(window))
    A["process_ready"].triggered.connect(lambda _=False: process_ready(window))
    if file_menu is not None:
        acts = file_menu.actions()                  # the File menu's one "new": first, Ctrl+N
        A["new_study"].setShortcut("Ctrl+N")
        file_menu.insertAction(acts[0] if acts else None, A["new_study"])
    menu.insertSeparator(A["add_subject"])
    menu.insertSeparator(A["sessions"])
    menu.insertSeparator(A["process_ready"])
    browser = getattr(window, "browser", None)
    if browser is not None and hasattr(browser, "set_tools"):
        browser.set_tools(tools)
    window.study_tools = tools
    return tools


def open_sessions(window):
    from app.widgets.sessions import SessionsDialog
    if window.state.project is None:
        window.show_error("No study", "make a study first (File ▸ New study) or open one")
        return None
    dlg = SessionsDialog(window)
    window.sessions_dialog = dlg
    dlg.show()
    return dlg


def open_sync(window, trial_id: str | None = None):
    from app.widgets.sessions import SyncDialog
    p = window.state.project
    tid = trial_id or (window.state.trial.id if window.state.trial is not None else None)
    if p is None or tid is None:
        window.show_error("Camera offset", "open a trial first")
        return None
    dlg = SyncDialog(window, p.trial(tid))
    window.sync_dialog = dlg
    dlg.show()
    return dlg


def process_ready(window) -> list[str]:
    """Process every trial of the study that can be processed (calibrated, labelled, videos that open),
    standard-position takes first; the others are named in the status bar with what they lack.
    Returns the ids started."""
    from app.workbench.study_ops import status_items
    p = window.state.project
    if p is None or not p.trials:
        window.show_error("Nothing to process", "the study has no trials")
        return []
    ready, skipped = [], []
    for t in p.trials:
        items = status_items(p, t)
        blocking = [text for text, stops in items if stops]
        (skipped if blocking else ready).append((t, blocking))
    ready.sort(key=lambda x: not x[0].is_standard)
    if skipped:
        window.statusBar().showMessage("not processed: " + "; ".join(
            f"{t.id} ({st[0]})" for t, st in skipped[:4]) + (" …" if len(skipped) > 4 else ""), 30000)
    if not ready:
        window.show_error("Nothing to process", "no trial is ready: " + "; ".join(
            f"{t.id}: {st[0]}" for t, st in skipped[:4]))
        return []
    window._start_processing([t for t, _ in ready])
    return [t.id for t, _ in ready]


__all__ = ["install_study_tools", "StudyTools", "open_sessions", "open_sync", "process_ready"]
