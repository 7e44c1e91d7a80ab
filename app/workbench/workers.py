"""Qt adapters that run core jobs off the GUI thread.

The core knows nothing about threads: :func:`app.core.pipeline.process.process_trial`
takes ``progress(done, total)``, ``should_stop()`` and ``on_sample(...)``.
These classes call such functions on a ``QThread`` and hand everything back
through signals, which Qt queues to the GUI thread — a worker never touches
a widget.  Every exception is logged (with its traceback) and reported on a
signal; none is lost.

* :class:`TrialLoader` — open a trial's videos and read its results.
* :class:`ProcessWorker` — process one or several trials, in a child process
  by default (:mod:`app.workbench.processing`; one started ahead and warm
  when given, else a new one); live samples are batched (at most one signal
  every ``batch_s``) so a fast engine cannot flood the event loop; Cancel is
  honoured at the next sample; ``finishedAll`` comes as soon as the engine
  says it is done (the child's exit is waited for after it).
"""
from __future__ import annotations

import logging
import threading
import time
import traceback

from PySide6.QtCore import QThread, Signal

log = logging.getLogger(__name__)


def _describe(err: BaseException) -> str:
    from app.workbench.processing import describe
    return describe(err)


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

    By default the engine runs in a child process (see
    :mod:`app.workbench.processing` for why) and this thread relays its
    messages; ``engine``: an :class:`~app.workbench.processing.EngineChild` started ahead
    (used when still ready, else a new child is started); ``isolate=False`` runs it on this
    thread instead.  ``process``
    replaces ``process_trial`` (tests; with ``isolate`` it must be picklable,
    i.e. a module-level function).

    Signals: ``trialStarted(trial_id, index, count)``; ``progress(trial_id,
    done, total)``; ``samples(trial_id, batch)`` with batch = list of
    ``(j, frame, xyz (M, 3), angles (K,))``; ``trialDone(trial_id, result,
    out_dir)`` (result a TrialResult; out_dir None when stopped);
    ``failed(trial_id, message, traceback)``; ``unsure(trial_id, message, offsets)`` (a trial
    without labels the identification was not sure of); ``finishedAll(cancelled)``.
    """

    trialStarted = Signal(str, int, int)
    progress = Signal(str, int, int)
    samples = Signal(str, object)
    trialDone = Signal(str, object, object)
    failed = Signal(str, str, str)
    unsure = Signal(str, str, object)          # trial id, why, the offsets identified at (or None)
    finishedAll = Signal(bool)

    def __init__(self, jobs, write: bool = True, batch_s: float = 0.05, process=None, isolate: bool = True,
                 engine=None, parent=None):
        super().__init__(parent)
        self.engine = engine
        self.jobs = list(jobs)
        self.write = write
        self.batch_s = batch_s
        self.isolate = isolate
        self._process = process
        self._stop = threading.Event()
        self._child_stop = None
        self.stopped_at: float | None = None   # perf_counter when the engine's stop was reported

    def cancel(self) -> None:
        self._stop.set()
        if self._child_stop is not None:
            self._child_stop.set()

    @property
    def cancelled(self) -> bool:
        return self._stop.is_set()

    def _relay(self, msg) -> None:
        kind = msg[0]
        if kind == "started":
            self.trialStarted.emit(*msg[1:])
        elif kind == "progress":
            self.progress.emit(*msg[1:])
        elif kind == "samples":
            self.samples.emit(msg[1], msg[2])
        elif kind == "done":
            if msg[3] is None:
                self.stopped_at = time.perf_counter()
            self.trialDone.emit(msg[1], msg[2], None if msg[3] is None else str(msg[3]))
        elif kind == "unsure":
            self.unsure.emit(msg[1], msg[2], msg[3])
        elif kind == "failed":
            if self.isolate:     # the child logged it in its own process; say it here too
                log.error("processing %s failed: %s\n%s", msg[1], msg[2], msg[3])
            self.failed.emit(msg[1], msg[2], msg[3])

    def run(self) -> None:
        from app.workbench.processing import run_jobs
        if not self.isolate:
            stopped = run_jobs(self.jobs, lambda m: m[0] != "finished" and self._relay(m), self._stop.is_set,
                               self.batch_s, self.write, self._process)
            self.finishedAll.emit(stopped)
            return
        self._run_child()

    def _run_child(self) -> None:
        import queue as _queue

        from app.workbench.logs import log_dir
        from app.workbench.processing import EngineChild

        child = self.engine
        try:
            if child is None or not child.ready:
                if child is not None:
                    child.close(0.5)
                child = self.engine = EngineChild(str(log_dir()))
            self._child_stop = child.stop
            if self._stop.is_set():
                child.stop.set()
            child.run(self.jobs, self.batch_s, self.write, self._process)
        except Exception as err:  # noqa: BLE001 - reported, never lost
            log.exception("cannot start the processing process")
            self.failed.emit("", f"cannot start the processing process: {_describe(err)}", traceback.format_exc())
            self.finishedAll.emit(self._stop.is_set())
            return
        proc, q = child.process, child.messages
        log.info("processing process %d given %d trial(s)", proc.pid, len(self.jobs))
        finished = None
        while finished is None:
            try:
                msg = q.get(timeout=0.2)
            except _queue.Empty:
                if not proc.is_alive():
                    break
                continue
            except Exception as err:  # noqa: BLE001 - a message that cannot be read
                log.exception("reading from the processing process failed")
                self.failed.emit("", f"lost the processing process's message: {_describe(err)}",
                                 traceback.format_exc())
                continue
            if msg[0] == "finished":
                finished = bool(msg[1])
            else:
                self._relay(msg)
        if finished is None:
            proc.join(5.0)
            code = proc.exitcode
            log.error("the processing process ended unexpectedly (exit code %s)", code)
            self.failed.emit("", f"the processing process ended unexpectedly (exit code {code}); see the log",
                             "")
            finished = self._stop.is_set()
        self.finishedAll.emit(finished or self._stop.is_set())    # the results are in: the window goes on
        proc.join(5.0)                                          # the child's own exit (its interpreter's end)
        if proc.is_alive():
            proc.terminate()
        q.close()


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
