"""Run one job per item in parallel, with progress and a way to stop.

:func:`run_batch` submits ``fn(item)`` for every item to an executor — by
default a :class:`concurrent.futures.ProcessPoolExecutor` on the machine's
cores — and collects the results in item order.  It uses only
``executor.submit(fn, *args)`` and the futures' ``done()``, ``result()`` and
``cancel()``, so any executor with that interface (a thread pool, a Dask
``distributed.Client``) can be passed in instead: :func:`cluster_executor` gives one on a Dask
cluster (an address, or ``"local"`` for a LocalCluster; Dask is the optional extra
``armcap[cluster]``).

A job's exception never stops the batch: it becomes the job's ``error``
text (an :class:`~app.core.errors.ArmcapError` message as is, anything else
with its type).  ``should_stop()`` is polled between completions; when it
turns true the jobs not yet started are cancelled (running ones finish —
a process cannot be interrupted safely) and marked ``cancelled``.

``fn`` must be picklable for a process pool: a module-level function (or a
:func:`functools.partial` of one) taking one plain argument.
"""
from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing
import os
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Iterable

from app.core.errors import ArmcapError


@dataclass
class JobResult:
    index: int
    item: Any
    value: Any = None
    error: str | None = None
    cancelled: bool = False
    seconds: float = float("nan")

    @property
    def ok(self) -> bool:
        return self.error is None and not self.cancelled


class StopFlag:
    """A thread-safe stop request usable as ``should_stop``."""

    def __init__(self):
        self._e = threading.Event()

    def stop(self) -> None:
        self._e.set()

    def __call__(self) -> bool:
        return self._e.is_set()


def _run_one(fn, item):
    """Worker side: never raises; returns (ok, value-or-message, seconds)."""
    t0 = time.perf_counter()
    try:
        return True, fn(item), time.perf_counter() - t0
    except ArmcapError as err:
        return False, str(err), time.perf_counter() - t0
    except Exception as err:  # any failure of one job is reported, not raised
        return False, f"{type(err).__name__}: {err}", time.perf_counter() - t0


def default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on Linux
        return max(1, os.cpu_count() or 1)


def mp_context():
    methods = multiprocessing.get_all_start_methods()
    # forkserver/spawn: safe when the parent has threads (a GUI); fork is not
    return multiprocessing.get_context("forkserver" if "forkserver" in methods else "spawn")


def run_batch(fn: Callable, items: Iterable, *, executor=None, workers: int | None = None,
              progress: Callable | None = None, should_stop: Callable[[], bool] | None = None,
              poll_s: float = 0.1) -> list[JobResult]:
    """``fn(item)`` for every item; results (:class:`JobResult`) in item order.

    executor: an object with ``submit``; None = a process pool of ``workers``
        (default: the cores this process may use) created and shut down here.
        ``workers=1`` without an executor runs in this process (no pool).
    progress(done, total, result): called in this process after each job.
    should_stop(): polled; True cancels the jobs not yet started.
    """
    items = list(items)
    total = len(items)
    results = [JobResult(i, it) for i, it in enumerate(items)]
    if not total:
        return results
    stop = should_stop or (lambda: False)
    if executor is None and (total == 1 or (workers or default_workers()) == 1):
        for i, it in enumerate(items):
            if stop():
                for r in results[i:]:
                    r.cancelled = True
                break
            ok, val, sec = _run_one(fn, it)
            _store(results[i], ok, val, sec)
            if progress:
                progress(i + 1, total, results[i])
        return results
    own = executor is None
    if own:
        executor = cf.ProcessPoolExecutor(max_workers=min(workers or default_workers(), total),
                                          mp_context=mp_context())
    try:
        futures = {executor.submit(_run_one, fn, it): i for i, it in enumerate(items)}
        pending = set(futures)
        done_n = 0
        stopped = False
        while pending:
            if not stopped and stop():
                stopped = True
                for f in list(pending):
                    if f.cancel():
                        results[futures[f]].cancelled = True
                        pending.discard(f)
                if own:
                    executor.shutdown(wait=False, cancel_futures=True)
            finished = _wait_some(pending, poll_s)
            for f in finished:
                pending.discard(f)
                r = results[futures[f]]
                try:
                    ok, val, sec = f.result()
                except cf.CancelledError:
                    r.cancelled = True
                    continue
                except Exception as err:  # the executor itself failed (a worker died)
                    ok, val, sec = False, f"{type(err).__name__}: {err}", float("nan")
                _store(r, ok, val, sec)
                done_n += 1
                if progress:
                    progress(done_n, total, r)
    finally:
        if own:
            executor.shutdown(wait=True, cancel_futures=True)
    return results


def _store(r: JobResult, ok: bool, val, sec: float) -> None:
    r.seconds = sec
    if ok:
        r.value = val
    else:
        r.error = val


def _wait_some(pending: set, timeout: float) -> set:
    """Futures of ``pending`` that are done, waiting up to ``timeout``."""
    if not pending:
        return set()
    if all(isinstance(f, cf.Future) for f in pending):
        done, _ = cf.wait(pending, timeout=timeout, return_when=cf.FIRST_COMPLETED)
        return set(done)
    deadline = time.monotonic() + timeout      # other futures (e.g. Dask): poll done()
    while True:
        done = {f for f in pending if f.done()}
        if done or time.monotonic() >= deadline:
            return done
        time.sleep(min(0.02, timeout))


def summary_line(results: list[JobResult]) -> str:
    ok = sum(r.ok for r in results)
    bad = sum(r.error is not None for r in results)
    can = sum(r.cancelled for r in results)
    return f"{ok} done, {bad} failed, {can} cancelled of {len(results)}"


# --------------------------------------------------------------------------- Dask clusters
class DaskExecutor:
    """A ``distributed.Client`` seen through :func:`run_batch`'s executor interface: each job
    submitted impure (``pure=False``: the same item twice runs twice)."""

    def __init__(self, client):
        self.client = client

    def submit(self, fn, *args):
        return self.client.submit(fn, *args, pure=False)


NO_DASK = ("--cluster needs Dask distributed, an optional extra: pip install 'armcap[cluster]' "
           "(or pip install distributed)")


@contextlib.contextmanager
def cluster_executor(address: str, workers: int = 2, threads: int = 1):
    """An executor on a Dask distributed cluster for :func:`run_batch`, closed on exit.

    ``address``: a running scheduler's (``tcp://host:8786``), or ``"local"`` for a
    :class:`distributed.LocalCluster` of ``workers`` processes × ``threads`` threads started on
    this machine.  The workers must see the same files (the videos, the project folder) at the
    same paths.  Without Dask installed: an :class:`ArmcapError` saying how to install it."""
    try:
        import distributed
    except ImportError:
        raise ArmcapError(NO_DASK) from None
    cluster = None
    try:
        if address == "local":
            cluster = distributed.LocalCluster(n_workers=workers, threads_per_worker=threads, processes=True,
                                               dashboard_address=None, silence_logs=40)
            client = distributed.Client(cluster)
        else:
            try:
                client = distributed.Client(address, timeout=10)
            except (OSError, TimeoutError, ValueError) as err:
                raise ArmcapError(f"--cluster {address}: cannot reach the Dask scheduler ({err}); start one "
                                  "(dask scheduler) or use --cluster local") from None
        try:
            yield DaskExecutor(client)
        finally:
            client.close()
    finally:
        if cluster is not None:
            cluster.close()
