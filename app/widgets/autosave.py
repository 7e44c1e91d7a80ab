"""The window's side of autosave and recovery (:mod:`app.workbench.autosave`).

:class:`QtAutosave` owns the 30 s timer, takes the project lock when a project
opens (held by another live window: the project opens read-only, with a banner
in the status bar, and Save refuses), offers a crashed session's autosave back
(``window.offer_recovery(recovery) -> bool | None``; a question box by default;
None - nobody to ask, e.g. ``--screenshot`` - keeps it for the next start) and
restores it: the project manifest as edited, and each trial's labels exactly -
pushed as one undo step per camera when that trial opens.  The restored manifest keeps the
record it had been read from as its base (``Project.loaded``), so Save merges its changes into
the record as it is then, as any Save does (what another command wrote after the autosave is
kept); an autosave without one (an older armcap's) is measured against the record as this
window read it.
"""
from __future__ import annotations

import logging

from PySide6.QtCore import QObject, QTimer
from PySide6.QtWidgets import QLabel, QMessageBox

from app.workbench import autosave as A

log = logging.getLogger(__name__)


class QtAutosave(QObject):
    def __init__(self, window, interval_s: float = A.INTERVAL_S):
        super().__init__(window)
        self.w = window
        self.store: A.RecoveryStore | None = None
        self.saver: A.Autosaver | None = None
        self.lock: A.ProjectLock | None = None
        self.read_only = False
        self.holder: dict | None = None
        self.pending: dict = {}                 # trial id -> {camera: arrays} still to restore
        self._restoring = False
        self.timer = QTimer(self)
        self.timer.setInterval(int(interval_s * 1000))
        self.timer.timeout.connect(self.tick)
        self.banner = QLabel("")
        self.banner.setStyleSheet("background:#ffd24d; color:black; padding:2px 6px;")
        self.banner.hide()
        window.statusBar().addPermanentWidget(self.banner)
        if not hasattr(window, "offer_recovery"):
            window.offer_recovery = self.ask
        window.state.projectChanged.connect(self._project_changed)
        window.trialOpened.connect(self._trial_opened)

    # ------------------------------------------------------------------ project
    def _project_changed(self, project) -> None:
        if self._restoring:
            return
        self._release()
        if project is None:
            return
        self.store = A.RecoveryStore(project.root)
        self.lock = A.ProjectLock(project.root) if project.root is not None else None
        self.holder = self.lock.holder() if self.lock is not None else None
        self.read_only = self.lock is not None and not self.lock.acquire()
        if self.read_only:
            h = self.holder or {}
            self.banner.setText(f"read-only: this project is being edited in another window (process "
                                f"{h.get('pid')} on {h.get('host')} since {h.get('since')})")
            self.banner.show()
            log.warning("project %s opened read-only: locked by %s", project.root, h)
            return
        self.banner.hide()
        rec = self.store.pending()
        if rec is not None:
            take = self.w.offer_recovery(rec)     # True: restore; False: discard; None (no one asked): keep
            if take:
                self.restore(rec)
            elif take is not None:
                self.store.clear()
            else:
                self.timer.stop()
                return                            # kept for the next start; not overwritten by this one
        self.saver = A.Autosaver(self.store, self.snapshot)
        self.timer.start()

    def ask(self, rec: A.Recovery) -> bool:
        r = QMessageBox.question(self.w, "Recover unsaved work",
                                 f"armcap did not close normally. Restore the {rec.describe()}?",
                                 QMessageBox.StandardButton.Yes | QMessageBox.StandardButton.No)
        return r == QMessageBox.StandardButton.Yes

    def restore(self, rec: A.Recovery) -> None:
        """The recovered project manifest (as edited) and, per trial, its labels."""
        from app.workbench.project import Project
        from app.workbench.project_errors import ProjectError
        p = self.w.state.project
        if rec.project is not None and p is not None:
            try:
                new = Project.from_dict(rec.project, root=p.root, where=str(rec.folder))
            except ProjectError as err:
                self.w.show_error("Recovery", f"the autosaved project could not be read: {err}")
            else:
                new.loaded = rec.base if rec.base is not None else p.loaded   # Save merges, never writes whole
                self._restoring = True
                try:
                    self.w.state.set_project(new, dirty=True)
                finally:
                    self._restoring = False
        self.pending = dict(rec.labels)
        log.info("recovered %s from %s", rec.describe(), rec.folder)
        if self.w.state.trial is not None:
            self._trial_opened(self.w.state.trial.id)

    def _trial_opened(self, trial_id: str) -> None:
        arrays = self.pending.pop(trial_id, None)
        if not arrays or self.w.state.trial is None:
            return
        from app.workbench.commands import LabelPatchCommand
        s = self.w.labelling.session_for(self.w.state.trial)
        for c, a in sorted(arrays.items()):
            if c not in s.cameras:
                continue
            state = A.label_state(a, s.store.labels(c).track.settings)
            self.w.state.undo.push(LabelPatchCommand(s.store, c, state, f"recovered labels, camera {c + 1}"))

    # ------------------------------------------------------------------ saving
    def snapshot(self):
        """(the project manifest when it has unsaved changes, else None; the edited labels; the record
        the manifest was read from)."""
        st = self.w.state
        project = st.project.to_dict() if st.project is not None and st.modified else None
        base = st.project.loaded if project is not None else None
        labels = {}
        for tid, s in getattr(self.w.labelling, "sessions", {}).items():
            cams = {c: A.label_arrays(s.store.labels(c)) for c in s.cameras
                    if not s.store.labels(c).equals(s.saved[c])}
            if cams:
                labels[tid] = cams
        for tid, cams in self.pending.items():          # recovered, not yet shown: kept until restored
            labels.setdefault(tid, cams)
        return project, labels, base

    def tick(self) -> bool:
        if self.saver is None or self.read_only:
            return False
        try:
            return self.saver.tick()
        except OSError as err:
            log.warning("autosave failed: %s", err)
            return False

    def saved(self) -> None:
        if self.saver is not None:
            self.saver.saved()

    def _release(self) -> None:
        self.timer.stop()
        if self.lock is not None:
            self.lock.release()
        self.lock, self.saver, self.read_only, self.pending = None, None, False, {}
        self.banner.hide()

    def close(self) -> None:
        """A clean end: the recovery folder goes (the operator saved or discarded), the lock is released."""
        if self.store is not None and not self.read_only:
            self.store.clear()
        self._release()
        self.store = None


def install_autosave(window) -> QtAutosave:
    return QtAutosave(window)
