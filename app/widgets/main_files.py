"""The workbench window's study files: open, save, save as, the recent folders, unsaved work.

A mixin of :class:`app.widgets.main_window.MainWindow` (kept apart: one idea); it uses the
window's ``state``, ``settings``, ``labelling``, ``autosave``, ``browser``, ``recent_menu``,
``show_error``, ``open_trial`` and ``_close_trial``.

Asking the operator is kept apart from doing the change: ``ask_save`` (unsaved changes on
close/new/open) and ``relink_hook`` (a moved video) are plain callables a test may replace.

The window never waits for the study's lock: Save tries it for :data:`SAVE_TRY_S` only; held by
another process (``armcap study process`` writing the record), the status bar says "the study is
being written by process N — saving when it is free" and the save is tried again every
:data:`SAVE_RETRY_MS` until it is done (``saveDone`` is emitted then).  The record written after
opening a trial or after processing tries the lock as briefly and, when it is busy, leaves the
study unsaved with the rest.
"""
from __future__ import annotations

import logging
from pathlib import Path

from PySide6.QtCore import QTimer
from PySide6.QtWidgets import QFileDialog, QMessageBox

from app.core.errors import ArmcapError
from app.core.files.transaction import LockedError, file_lock
from app.core.formats import study_file as sf
from app.workbench.project import Project
from app.workbench.project_errors import ProjectError
from app.workbench.project_import import open_project

log = logging.getLogger(__name__)
MAX_RECENT = 8
SAVE_TRY_S = 0.25               # the study's lock is tried this long on the GUI thread,
SAVE_RETRY_MS = 500             # and again this often until it is free


def study_lock_briefly(root):
    """The study's lock (a ``with`` block) tried for :data:`SAVE_TRY_S` only: held by another
    process, :class:`~app.core.files.transaction.LockedError` whose text names it ("process 1234")."""
    return file_lock(Path(root).absolute() / sf.LOCK_FILE, SAVE_TRY_S, busy="{who}")


class FilesMixin:
    """The File menu's work on the study (see the module docstring)."""

    def unsaved_text(self) -> str:
        """What Save would write: the study, and the trials whose labels are edited and not saved."""
        lab = getattr(self, "labelling", None)
        trials = [tid for tid, s in (getattr(lab, "sessions", None) or {}).items() if getattr(s, "modified", False)]
        text = f"the study '{self.state.project.name}'"
        if trials:
            text += (f" and the unsaved labels of {', '.join(trials[:4])}" + (" …" if len(trials) > 4 else ""))
        return text

    def _ask_save_dialog(self) -> str:
        r = QMessageBox.question(self, "Unsaved changes",
                                 f"Save the changes to {self.unsaved_text()}?",
                                 QMessageBox.StandardButton.Save | QMessageBox.StandardButton.Discard
                                 | QMessageBox.StandardButton.Cancel)
        return {QMessageBox.StandardButton.Save: "save",
                QMessageBox.StandardButton.Discard: "discard"}.get(r, "cancel")

    def _relink_dialog(self, trial_id: str, camera: int, expected: Path):
        path, _ = QFileDialog.getOpenFileName(
            self, f"Find camera {camera + 1}'s video of {trial_id} (was {expected.name})",
            str(expected.parent if expected.parent.exists() else Path.home()), "Videos (*.avi *.mp4 *.mov *.mkv);;All (*)")
        return Path(path) if path else None

    def maybe_save(self) -> bool:
        """True when it is fine to drop the current project (saved, discarded, or unchanged)."""
        if self.state.project is None or not self.state.modified:
            return True
        answer = self.ask_save()
        if answer == "save":
            return self.save()
        return answer == "discard"

    def new_project(self) -> None:
        if not self.maybe_save():
            return
        self._stop_save_retry()
        self._close_trial()
        self.state.set_project(Project(name="untitled"))

    def open_dialog(self) -> None:
        folder = QFileDialog.getExistingDirectory(self, "Open a project, study or processed trial folder",
                                                  str(self._last_folder()))
        if folder:
            self.open_path(folder)

    def open_path(self, path, trial_id: str | None = None, frame: int | None = None) -> bool:
        """Open a project/study/trial folder; False (and a message) if it cannot be used."""
        if not self.maybe_save():
            return False
        self._stop_save_retry()
        try:
            project = open_project(path)
        except ProjectError as err:
            self.show_error("Cannot open", str(err))
            return False
        problems, changed = project.check_videos(self.relink_hook)
        self._close_trial()
        self.state.set_project(project, dirty=changed)
        self._add_recent(project.root if project.root is not None else Path(path))
        if problems:
            self.show_error("Videos", f"{len(problems)} video problem(s):\n" + "\n".join(map(str, problems[:8])))
        if project.trials:
            tasks = [t for t in project.trials if t.task != "standard"]      # a task take shows more than a pose
            tid = trial_id or (tasks or project.trials)[0].id
            try:
                project.trial(tid)
            except ProjectError as err:
                self.show_error("No such trial", str(err))
                tid = project.trials[0].id
            self.open_trial(tid, frame)
        return True

    def _record_learnt(self, project) -> None:
        """A fact the study's record learnt on opening a trial (a video's frame count): written into the
        record at once when nothing else is unsaved (no question needed for it), else left unsaved
        with the rest."""
        if self.state.modified or getattr(self.autosave, "read_only", False):
            self.state.mark_dirty()
            return
        try:
            with study_lock_briefly(project.root):
                project.save()
        except (ArmcapError, OSError) as err:      # the lock busy too: saved with the rest, later
            log.warning("the study's record was not saved after learning a frame count: %s", err)
            self.state.mark_dirty()
            return
        if project.last_merge is not None and project.last_merge.line():
            self.browser.refresh()              # what another command changed meanwhile, now in this window

    def save(self) -> bool:
        p = self.state.project
        if p is None:
            return False
        if p.root is None:
            return self.save_as_dialog()
        return self._save_to(None)

    def save_as_dialog(self) -> bool:
        folder = QFileDialog.getExistingDirectory(self, "Save the study in folder", str(self._last_folder()))
        return bool(folder) and self._save_to(folder)

    def save_as(self, folder) -> bool:
        return self._save_to(folder)

    def _save_to(self, folder) -> bool:
        """Save: the edited labels, then this window's own changes to the study written into its record
        as it is now (:meth:`Project.save`: what ``armcap study`` changed meanwhile is kept and shown),
        all under the study's lock, tried briefly (see the module docstring).  False also while the
        save waits for the lock."""
        p = self.state.project
        if self.autosave.read_only and folder is None:
            self.show_error("Not saved", "the study is open read-only (another window edits it); Save As elsewhere")
            return False
        self._stop_save_retry()
        root = Path(folder).absolute() if folder is not None else p.root
        try:
            with study_lock_briefly(root):
                self.labelling.save_labels(folder if folder is not None else p.root)   # edited tracks / seeds
                path = p.save(folder)
        except LockedError as err:
            self._save_when_free(folder, str(err))
            return False
        except (ArmcapError, OSError) as err:
            self.show_error("Not saved", str(err))
            return False
        self.state.mark_saved()
        self.autosave.saved()                   # nothing left to recover
        self._add_recent(p.root)
        merged = p.last_merge.line() if p.last_merge is not None else ""
        if merged:
            self.browser.refresh()              # the trials another command added, their states
        self.statusBar().showMessage(f"saved {path}" + (f"; {merged}" if merged else ""), 15000 if merged else 5000)
        log.info("study saved to %s%s", path, f" ({merged})" if merged else "")
        self._update_title()
        self.saveDone.emit(str(path))
        return True

    @property
    def save_waiting(self) -> bool:
        """A save waits for the study's lock (tried again every SAVE_RETRY_MS)."""
        t = getattr(self, "_save_retry", None)
        return t is not None and t.isActive()

    def _save_when_free(self, folder, holder: str) -> None:
        self.statusBar().showMessage(f"the study is being written by {holder} — saving when it is free")
        log.info("save of %s waits: the study's lock is held by %s", folder or self.state.project.root, holder)
        t = getattr(self, "_save_retry", None)
        if t is None:
            t = self._save_retry = QTimer(self)
            t.setSingleShot(True)
            t.setInterval(SAVE_RETRY_MS)
            t.timeout.connect(self._retry_save)
        self._save_folder = folder
        t.start()

    def _retry_save(self) -> None:
        if self.state.project is not None:
            self._save_to(self._save_folder)

    def _stop_save_retry(self) -> None:
        t = getattr(self, "_save_retry", None)
        if t is not None:
            t.stop()

    # -- recent projects -------------------------------------------------------------------
    def recent(self) -> list[str]:
        v = self.settings.value("recent", [])
        if isinstance(v, str):
            v = [v]
        return [str(x) for x in (v or [])]

    def _add_recent(self, folder) -> None:
        if folder is None:
            return
        f = str(Path(folder).absolute())
        items = [f] + [x for x in self.recent() if x != f]
        self.settings.setValue("recent", items[:MAX_RECENT])
        self.settings.setValue("last_folder", f)
        self._rebuild_recent()

    def _rebuild_recent(self) -> None:
        self.recent_menu.clear()
        items = self.recent()
        for f in items:
            a = self.recent_menu.addAction(f)
            a.triggered.connect(lambda _c=False, p=f: self.open_path(p))
        self.recent_menu.setEnabled(bool(items))

    def _last_folder(self) -> Path:
        return Path(str(self.settings.value("last_folder", str(Path.home()))))
