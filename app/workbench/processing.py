"""Processing trials for the workbench, Qt-free: the loop and its child process.

:func:`run_jobs` processes (project, entry) pairs one after the other with the
functions ``armcap study process`` uses (:func:`app.workbench.study_process.entry_spec`,
:func:`app.core.pipeline.runner.process_spec`, :func:`app.workbench.study_process.write_entry`), so
both give the same files, and reports through ``emit(message)``:

* ``("started", trial_id, index, count)``
* ``("progress", trial_id, done, total)``
* ``("samples", trial_id, [(j, frame, xyz (M, 3), angles (K,)), ...])`` — batched,
  at most one message every ``batch_s`` seconds
* ``("done", trial_id, TrialResult, out_dir or None)`` — None: stopped, nothing written
* ``("failed", trial_id, message, traceback)``
* ``("unsure", trial_id, message, offsets)`` — a trial without labels whose markers the automatic
  identification could not tell apart (the message names them; ``offsets``: the camera offsets it
  identified at, or None): nothing processed, the window opens the guided labelling
* ``("finished", cancelled)``

``should_stop()`` is polled once per sample, so a Cancel takes effect within
a frame.  :class:`EngineChild` runs the same loop in a separate process (the
workbench's default): the engine is CPU-bound Python, and in a thread it
would take the GIL from the GUI thread's painting (measured: event-loop
stalls of ~200 ms on two cores); in its own process the window stays
responsive.  The child can be started before it is needed: it does its
imports (:func:`warm_up`: every module of the stages that make a result,
1.7-4 s on a busy two-core machine) and then waits for its one batch of
jobs, so a Process pressed a few seconds after a trial is shown starts at
once.
"""
from __future__ import annotations

import logging
import time
import traceback

from app.core.errors import ArmcapError

log = logging.getLogger(__name__)
#: The child's niceness: a little below the window, which keeps the cursor and painting smooth, but not
#: so far that any other busy process on a two-core machine starves the engine (at 10 a nice-0 neighbour
#: takes ~9 times its share: a first processing measured 27 s in the window against 3.9 s on the command line).
CHILD_NICE = 2


def describe(err: BaseException) -> str:
    """The operator's message: ours as is, anything else with its type."""
    return str(err) if isinstance(err, ArmcapError) else f"{type(err).__name__}: {err}"


def run_jobs(jobs, emit, should_stop, batch_s: float = 0.05, write: bool = True, process=None) -> bool:
    """Process every job; returns True when stopped by ``should_stop``."""
    from app.core.ident.auto import IdentificationRefused
    from app.core.pipeline.runner import process_spec
    from app.workbench.study_process import check_entry, entry_spec, write_entry

    proc = process or process_spec
    # standard-position takes first: their initial deviation corrects the subject's other trials
    jobs = sorted(jobs, key=lambda job: not job[1].is_standard)
    for n, (project, entry) in enumerate(jobs):
        if should_stop():
            break
        tid = entry.id
        emit(("started", tid, n, len(jobs)))
        batch: list = []
        last = [time.perf_counter()]

        def on_sample(j, frame, xyz, angles, _tid=tid, _batch=batch):
            _batch.append((int(j), int(frame), xyz, angles))
            now = time.perf_counter()
            if now - last[0] >= batch_s:
                emit(("samples", _tid, list(_batch)))
                _batch.clear()
                last[0] = now

        def progress(done, total, _tid=tid):
            emit(("progress", _tid, int(done), int(total)))

        try:
            if write:
                check_entry(project, entry)          # what `armcap process` checks before the work
            try:                                     # without labels: identified as by `armcap study process`
                spec = entry_spec(project, entry, write_seeds=write)
            except IdentificationRefused as err:
                log.info("processing %s: %s", tid, err)
                emit(("unsure", tid, str(err), identified_offsets(err.result)))
                continue
            log.info("processing %s (%d cameras, every %d)", tid, len(spec.cameras), spec.every)
            res = proc(spec, progress=progress, should_stop=should_stop, on_sample=on_sample)
            if batch:
                emit(("samples", tid, list(batch)))
                batch.clear()
            if res.stopped:
                log.info("processing %s stopped by the operator after %d samples", tid, len(res.frames))
                emit(("done", tid, res, None))
                break
            # the same writer as `armcap study process` (study_process.process_entry): one engine, one result
            out = write_entry(project, entry, res) if write else None
            log.info("processed %s: %d samples -> %s", tid, len(res.frames), out)
            emit(("done", tid, res, out))
        except Exception as err:  # noqa: BLE001 - reported, never lost
            log.exception("processing %s failed", tid)
            emit(("failed", tid, describe(err), traceback.format_exc()))
    stopped = bool(should_stop())
    emit(("finished", stopped))
    return stopped


def identified_offsets(ident) -> list[int] | None:
    """The camera offsets (own frame - camera-1 frame) an identification's first instant was made at
    (cameras at camera 1's frame rate)."""
    if ident is None or not ident.frames:
        return None
    f = ident.frames[0]
    return [int(o) - int(f.frame1) for o in f.own_frames]


def warm_up() -> int:
    """Import every module of the engine's stages that make a result (the imports the engine makes
    lazily included) and the workbench's trial spec and writer; returns how many were imported."""
    import importlib
    import pkgutil

    from app.core.synthetic.demo_paths import ENGINE_STAGES
    names = ["app.workbench.trial_data", "app.workbench.study_ops", "app.workbench.study_process"]
    for stage in ENGINE_STAGES:
        pkg = importlib.import_module(f"app.core.{stage}")
        names += [m.name for m in pkgutil.walk_packages(pkg.__path__, f"{pkg.__name__}.")]
    n = 0
    for name in names:
        try:
            importlib.import_module(name)
            n += 1
        except Exception:  # noqa: BLE001 - a module that cannot be imported is the engine's to report when used
            log.debug("warm-up: %s not imported", name, exc_info=True)
    return n


def _child_setup(log_dir) -> None:
    """A processing child's start: the parent's log folder, CHILD_NICE, logging."""
    import os
    if log_dir:
        os.environ["ARMCAP_LOG_DIR"] = str(log_dir)
    try:
        os.nice(CHILD_NICE)          # the window's process keeps the CPU when the cores are few
    except (AttributeError, OSError):
        pass
    try:
        from app.workbench.logs import setup_logging
        setup_logging()
    except Exception:  # noqa: BLE001 - logging must not stop the work
        pass


def child_main(inbox, queue, stop_event, log_dir=None) -> None:
    """Entry point of the processing process (multiprocessing, spawn): warm up unless the jobs are
    waiting already, then run the one batch ``(jobs, batch_s, write, process)`` taken from ``inbox``
    (None: end without work), its messages put on ``queue``."""
    import queue as _queue
    _child_setup(log_dir)
    try:
        job = inbox.get_nowait()
    except _queue.Empty:
        try:
            log.info("processing process ready: %d engine modules imported", warm_up())
        except Exception:  # noqa: BLE001 - the work imports what it needs itself
            log.exception("processing process warm-up failed")
        job = inbox.get()
    if job is None:
        return
    jobs, batch_s, write, process = job
    try:
        run_jobs(jobs, queue.put, stop_event.is_set, batch_s, write, process)
    except BaseException as err:  # noqa: BLE001 - the parent must hear of it
        queue.put(("failed", "", describe(err), traceback.format_exc()))
        queue.put(("finished", stop_event.is_set()))


class EngineChild:
    """One processing process (spawned at once, at CHILD_NICE, warming up): ``run(...)`` gives it its
    one batch of jobs, whose messages come on ``messages``; ``stop`` is its Cancel.  ``close()`` ends
    a child that was never used (or stops one that is) without waiting long."""

    def __init__(self, log_dir=None):
        import multiprocessing as mp
        ctx = mp.get_context("spawn")
        self.messages = ctx.Queue()
        self.stop = ctx.Event()
        self._inbox = ctx.Queue()
        self.used = False
        self.process = ctx.Process(target=child_main, name="armcap-processing", daemon=True,
                                   args=(self._inbox, self.messages, self.stop, log_dir))
        self.process.start()

    @property
    def ready(self) -> bool:
        """Alive and not given its jobs yet."""
        return not self.used and self.process.is_alive()

    def run(self, jobs, batch_s: float, write: bool, process=None) -> None:
        self.used = True
        self._inbox.put((list(jobs), batch_s, write, process))

    def close(self, timeout: float = 2.0) -> None:
        if not self.used:
            self.used = True
            self._inbox.put(None)
        else:
            self.stop.set()
        self.process.join(timeout)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(1.0)
        for q in (self.messages, self._inbox):
            q.close()
