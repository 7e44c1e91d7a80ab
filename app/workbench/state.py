"""The small typed model every view shares: the project, the trial shown, the
current common frame, the selected marker — each change a Qt signal.

Views subscribe to the signals and send their gestures back as calls here
(``set_frame``) or as undoable commands on :attr:`WorkbenchState.undo`; they
never talk to each other.  "Unsaved changes" = the undo stack is not clean,
or the project learnt something on open (a relinked video, a frame count).
"""
from __future__ import annotations

import time

from PySide6.QtCore import QObject, QTimer, Signal
from PySide6.QtGui import QUndoCommand, QUndoStack

from app.core.sync.timeline import Timeline
from app.workbench.project import Project
from app.workbench.trial_data import LoadedTrial, Results

SETTLE_MS = 10
SETTLE_BUSY_MS = 60
SETTLE_FALLBACK_MS = 150


class WorkbenchState(QObject):
    projectChanged = Signal(object)        # Project | None
    trialChanged = Signal(object)          # LoadedTrial | None
    frameChanged = Signal(int)             # common frame (camera-1 numbering)
    frameSettled = Signal(int)             # the same, once the event loop caught up (plots: no work per key repeat)
    markerChanged = Signal(int)            # selected marker 1..7, 0 = none
    resultsChanged = Signal()              # the current trial's results changed (reload or live samples)
    marksChanged = Signal()                # start/end marks of the current trial
    modifiedChanged = Signal(bool)

    def __init__(self, parent=None):
        super().__init__(parent)
        self._project: Project | None = None
        self._trial: LoadedTrial | None = None
        self._frame = 0
        self._marker = 0
        self._extra_dirty = False
        self.undo = QUndoStack(self)
        self.undo.cleanChanged.connect(self._clean_changed)
        # frameSettled comes SETTLE_MS after the videos showed the new frame (frames_shown), or at the latest
        # SETTLE_FALLBACK_MS after the change: the videos of a step are painted before the plots redraw
        self._settle = QTimer(self)
        self._settle.setSingleShot(True)
        self._settle.timeout.connect(self._emit_settled)
        self._settle_pending = False
        self.frameChanged.connect(self._schedule_settle)

    # -- project ----------------------------------------------------------------
    @property
    def project(self) -> Project | None:
        return self._project

    def set_project(self, project: Project | None, dirty: bool = False) -> None:
        self.set_trial(None)
        self._project = project
        self.undo.clear()
        self._extra_dirty = dirty
        self.projectChanged.emit(project)
        self.modifiedChanged.emit(self.modified)

    def _schedule_settle(self, _f=None) -> None:
        if not self._settle_pending:
            self._settle_pending = True
            self._settle.start(SETTLE_FALLBACK_MS)

    def frames_shown(self) -> None:
        """The views show the cursor's frame: let the plots follow shortly — at most every
        SETTLE_BUSY_MS while the cursor keeps moving (a held key, playback), so the videos come first."""
        if not self._settle_pending:
            return
        busy = time.perf_counter() - self._settled_at < SETTLE_BUSY_MS / 1000.0
        delay = SETTLE_BUSY_MS if busy else SETTLE_MS
        if self._settle.remainingTime() > delay:
            self._settle.start(delay)

    def _emit_settled(self) -> None:
        self._settle_pending = False
        self._settled_at = time.perf_counter()
        self.frameSettled.emit(self._frame)

    _settled_at = 0.0

    def _clean_changed(self, clean: bool) -> None:
        self.modifiedChanged.emit(self._extra_dirty or not clean)   # (the stack may be mid-destruction)

    @property
    def modified(self) -> bool:
        return self._extra_dirty or not self.undo.isClean()

    def mark_dirty(self) -> None:
        """A change that is not undoable (relinked video, recorded frame count)."""
        if not self._extra_dirty:
            self._extra_dirty = True
            self.modifiedChanged.emit(True)

    def mark_saved(self) -> None:
        self._extra_dirty = False
        self.undo.setClean()
        self.modifiedChanged.emit(self.modified)

    # -- trial ------------------------------------------------------------------
    @property
    def trial(self) -> LoadedTrial | None:
        return self._trial

    @property
    def timeline(self) -> Timeline | None:
        return None if self._trial is None else self._trial.timeline

    @property
    def results(self) -> Results | None:
        return None if self._trial is None else self._trial.results

    def set_trial(self, trial: LoadedTrial | None, frame: int | None = None) -> None:
        old = self._trial
        self._trial = trial
        if trial is not None:
            tl = trial.timeline
            start = trial.entry.marks.get("start")
            f = frame if frame is not None else (start if start is not None else max(tl.first, 0))
            self._frame = tl.clamp(f)
        self.trialChanged.emit(trial)
        if trial is not None:
            self.frameChanged.emit(self._frame)
        if old is not None and old is not trial:
            old.close()

    def set_results(self, results: Results | None) -> None:
        if self._trial is not None:
            self._trial.results = results
            self.resultsChanged.emit()

    def notify_results(self) -> None:
        self.resultsChanged.emit()

    # -- cursor -------------------------------------------------------------------
    @property
    def frame(self) -> int:
        return self._frame

    def set_frame(self, f: int) -> None:
        tl = self.timeline
        if tl is None:
            return
        f = tl.clamp(int(f))
        if f != self._frame:
            self._frame = f
            self.frameChanged.emit(f)

    def step(self, n: int) -> None:
        self.set_frame(self._frame + int(n))

    @property
    def marker(self) -> int:
        return self._marker

    def set_marker(self, m: int) -> None:
        m = int(m)
        if m != self._marker:
            self._marker = m
            self.markerChanged.emit(m)

    # -- marks --------------------------------------------------------------------
    def marks(self) -> dict:
        return {"start": None, "end": None} if self._trial is None else dict(self._trial.entry.marks)

    def set_mark(self, which: str, frame: int | None) -> None:
        """Set the start or end mark of the current trial (an undoable command)."""
        if self._trial is None:
            return
        old = self._trial.entry.marks.get(which)
        if old != frame:
            self.undo.push(SetMarkCommand(self, self._trial.entry, which, old, frame))

    def _apply_mark(self, entry, which: str, frame: int | None) -> None:
        entry.marks[which] = frame
        if self._trial is not None and self._trial.entry is entry:
            self.marksChanged.emit()


class SetMarkCommand(QUndoCommand):
    """Set a trial's start or end mark (camera-1 frame, None = cleared)."""

    def __init__(self, state: WorkbenchState, entry, which: str, old, new):
        super().__init__(f"set {which} mark of {entry.id} to {new if new is not None else 'none'}")
        self.state, self.entry, self.which, self.old, self.new = state, entry, which, old, new

    def redo(self) -> None:
        self.state._apply_mark(self.entry, self.which, self.new)

    def undo(self) -> None:
        self.state._apply_mark(self.entry, self.which, self.old)
