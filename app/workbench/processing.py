"""Processing trials for the workbench, Qt-free: the loop and its child process.

:func:`run_jobs` processes (project, entry) pairs one after the other with the
functions ``armcap study process`` uses (:func:`app.workbench.trial_data.trial_spec`,
:func:`app.core.pipeline.runner.process_spec`, :func:`app.workbench.study_ops.write_entry`), so
both give the same files, and reports through ``emit(message)``:

* ``("started", trial_id, index, count)``
* ``("progress", trial_id, done, total)``
* ``("samples", trial_id, [(j, frame, xyz (M, 3), angles (K,)), ...])`` — batched,
  at most one message every ``batch_s`` seconds
* ``("done", trial_id, TrialResult, out_dir or None)`` — None: stopped, nothing written
* ``("failed", trial_id, message, traceback)``
* ``("finished", cancelled)``

``should_stop()`` is polled once per sample, so a Cancel takes effect within
a frame.  :func:`child_main` runs the same loop in a separate process (the
workbench's default): the engine is CPU-bound Python, and in a thread it
would take the GIL from the GUI thread's painting (measured: event-loop
stalls of ~200 ms on two cores); in its own process the window stays
responsive.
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
    from app.core.pipeline.runner import process_spec
    from app.workbench.study_ops import check_entry, write_entry
    from app.workbench.trial_data import trial_spec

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
            spec = trial_spec(project, entry)
            if write:
                check_entry(project, entry)          # what `armcap process` checks before the work
            log.info("processing %s (%d cameras, every %d)", tid, len(spec.cameras), spec.every)
            res = proc(spec, progress=progress, should_stop=should_stop, on_sample=on_sample)
            if batch:
                emit(("samples", tid, list(batch)))
                batch.clear()
            if res.stopped:
                log.info("processing %s stopped by the operator after %d samples", tid, len(res.frames))
                emit(("done", tid, res, None))
                break
            # the same writer as `armcap study process` (study_ops.process_entry): one engine, one result
            out = write_entry(project, entry, res) if write else None
            log.info("processed %s: %d samples -> %s", tid, len(res.frames), out)
            emit(("done", tid, res, out))
        except Exception as err:  # noqa: BLE001 - reported, never lost
            log.exception("processing %s failed", tid)
            emit(("failed", tid, describe(err), traceback.format_exc()))
    stopped = bool(should_stop())
    emit(("finished", stopped))
    return stopped


def child_main(jobs, queue, stop_event, batch_s: float, write: bool, process=None, log_dir=None) -> None:
    """Entry point of the processing process (multiprocessing, spawn)."""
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
    try:
        run_jobs(jobs, queue.put, stop_event.is_set, batch_s, write, process)
    except BaseException as err:  # noqa: BLE001 - the parent must hear of it
        queue.put(("failed", "", describe(err), traceback.format_exc()))
        queue.put(("finished", stop_event.is_set()))
