"""Qt adapters that run core jobs off the GUI thread.

The core knows nothing about threads: :func:`app.core.pipeline.process_trial`
takes ``progress(done, total)``, ``should_stop()`` and ``on_sample(...)``.
These classes call such functions on a ``QThread`` and hand everything back
through signals, which Qt queues to the GUI thread — a worker never touches
a widget.  Every exception is logged (with its traceback) and reported on a
signal; none is lost.

* :class:`TrialLoader` — open a trial's videos and read its results.
* :class:`ProcessWorker` — process one or several trials; live samples are
  batched (at most one signal every ``batch_s``) so a fast engine cannot
  flood the event loop; Cancel is honoured at the next sample.
"""
from __future__ import annotations

import logging
import threading
import time
import traceback

from PySide6.QtCore import QThread, Signal

from app.core.errors import ArmcapError

log = logging.getLogger(__name__)


def _describe(err: BaseException) -> str:
    """The operator's message: ours as is, anything else with its type."""
    return str(err) if isinstance(err, ArmcapError) else f"{type(err).__name__}: {err}"


class TrialLoader(QThread):
    """``loaded(LoadedTrial)`` or ``failed(message, traceback)``."""

    loaded = Signal(object)
    failed = Signal(str, str)

    def __init__(self, project, entry, parent=None):
        super().__init__(parent)
        self.project, self.entry = project, entry
        self._stop = threading.Event()

    def cancel(self) -> None:
        self._stop.set()

    def run(self) -> None:
        from app.workbench.trial_data import load_trial
        try:
            trial = load_trial(self.project, self.entry, should_stop=self._stop.is_set)
        except Exception as err:  # noqa: BLE001 - reported, never lost
            log.exception("opening trial %s failed", self.entry.id)
            self.failed.emit(_describe(err), traceback.format_exc())
            return
        if self._stop.is_set():
            trial.close()
            return
        self.loaded.emit(trial)


class ProcessWorker(QThread):
    """Process trials one after the other (``jobs``: list of (project, entry)).

    Signals: ``trialStarted(trial_id, index, count)``; ``progress(trial_id,
    done, total)``; ``samples(trial_id, batch)`` with batch = list of
    ``(j, frame, xyz (M, 3), angles (K,))``; ``trialDone(trial_id, result,
    out_dir)`` (result a TrialResult; out_dir None when stopped);
    ``failed(trial_id, message, traceback)``; ``finishedAll(cancelled)``.
    """

    trialStarted = Signal(str, int, int)
    progress = Signal(str, int, int)
    samples = Signal(str, object)
    trialDone = Signal(str, object, object)
    failed = Signal(str, str, str)
    finishedAll = Signal(bool)

    def __init__(self, jobs, write: bool = True, batch_s: float = 0.05, process=None, parent=None):
        super().__init__(parent)
        self.jobs = list(jobs)
        self.write = write
        self.batch_s = batch_s
        self._stop = threading.Event()
        self._process = process            # test hook: replaces process_trial
        self.stopped_at: float | None = None   # perf_counter when the engine returned after a cancel

    def cancel(self) -> None:
        self._stop.set()

    @property
    def cancelled(self) -> bool:
        return self._stop.is_set()

    def run(self) -> None:
        from app.core.pipeline import process_trial, write_trial
        from app.workbench.trial_data import trial_spec

        proc = self._process or process_trial
        for n, (project, entry) in enumerate(self.jobs):
            if self._stop.is_set():
                break
            tid = entry.id
            self.trialStarted.emit(tid, n, len(self.jobs))
            batch: list = []
            last = [time.perf_counter()]

            def on_sample(j, frame, xyz, angles, _tid=tid, _batch=batch):
                _batch.append((int(j), int(frame), xyz, angles))
                now = time.perf_counter()
                if now - last[0] >= self.batch_s:
                    self.samples.emit(_tid, list(_batch))
                    _batch.clear()
                    last[0] = now

            def progress(done, total, _tid=tid):
                self.progress.emit(_tid, int(done), int(total))

            try:
                spec = trial_spec(project, entry)
                log.info("processing %s (%d cameras, every %d)", tid, len(spec.cameras), spec.every)
                res = proc(spec, progress=progress, should_stop=self._stop.is_set, on_sample=on_sample)
                if batch:
                    self.samples.emit(tid, list(batch))
                    batch.clear()
                if res.stopped:
                    self.stopped_at = time.perf_counter()
                    log.info("processing %s stopped by the operator after %d samples", tid, len(res.frames))
                    self.trialDone.emit(tid, res, None)
                    break
                out = None
                if self.write:
                    out = project.path(entry.results) if entry.results else \
                        (project.root / "results" / tid if project.root is not None else None)
                    if out is not None:
                        extra = {"videos": [v.path for v in entry.videos],
                                 "start_frame": entry.marks.get("start"), "end_frame": entry.marks.get("end")}
                        write_trial(res, out, extra=extra)      # the GUI side updates the entry
                log.info("processed %s: %d samples -> %s", tid, len(res.frames), out)
                self.trialDone.emit(tid, res, out)
            except Exception as err:  # noqa: BLE001 - reported, never lost
                log.exception("processing %s failed", tid)
                self.failed.emit(tid, _describe(err), traceback.format_exc())
        self.finishedAll.emit(self._stop.is_set())


class FunctionWorker(QThread):
    """Run ``fn(progress=..., should_stop=...)`` on a thread: ``progress(done, total)``,
    ``result(value)`` or ``failed(message, traceback)``."""

    progress = Signal(int, int)
    result = Signal(object)
    failed = Signal(str, str)

    def __init__(self, fn, name: str = "job", parent=None):
        super().__init__(parent)
        self.fn, self.name = fn, name
        self._stop = threading.Event()

    def cancel(self) -> None:
        self._stop.set()

    def run(self) -> None:
        try:
            value = self.fn(progress=lambda d, t: self.progress.emit(int(d), int(t)), should_stop=self._stop.is_set)
        except Exception as err:  # noqa: BLE001 - reported, never lost
            log.exception("%s failed", self.name)
            self.failed.emit(_describe(err), traceback.format_exc())
            return
        self.result.emit(value)
