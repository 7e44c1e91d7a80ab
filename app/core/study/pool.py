"""A process pool whose workers leave Ctrl-C to the program that started them.

A terminal's Ctrl-C reaches every process of the foreground group: without this, each worker
(and multiprocessing's fork server) raises KeyboardInterrupt and prints its own traceback
("Process ForkServerProcess-2: Traceback ...") while the program itself answers the Ctrl-C
with its one line.  Here the fork server is started with SIGINT ignored (the workers it forks
inherit that) and each worker ignores it as it starts (for the spawn start method); the program
cancels the jobs not started and waits for the running ones, which finish their file.
"""
from __future__ import annotations

import concurrent.futures as cf
import contextlib
import signal
import threading

from app.core.study.batch import default_workers, mp_context


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextlib.contextmanager
def quiet_pool(workers: int | None = None, jobs: int | None = None):
    """A :class:`concurrent.futures.ProcessPoolExecutor` of ``workers`` (default: the cores this
    process may use; at most ``jobs``) whose workers ignore Ctrl-C; shut down on exit (the jobs
    not started cancelled, the running ones waited for)."""
    n = max(1, min(workers or default_workers(), jobs or 1 << 30))
    ctx = mp_context()
    if ctx.get_start_method() == "forkserver" and threading.current_thread() is threading.main_thread():
        from multiprocessing import forkserver
        old = signal.signal(signal.SIGINT, signal.SIG_IGN)      # the fork server inherits "ignored"
        try:
            forkserver.ensure_running()
        finally:
            signal.signal(signal.SIGINT, old)
    ex = cf.ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_ignore_sigint)
    try:
        yield ex
    finally:
        ex.shutdown(wait=True, cancel_futures=True)


__all__ = ["quiet_pool"]
