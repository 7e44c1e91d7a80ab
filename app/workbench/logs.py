"""The workbench's log file: Python logging to ``armcap.log`` in the user log
folder (platformdirs), so an error in a worker is never lost.

``ARMCAP_LOG_DIR`` overrides the folder (tests, portable installs).
:func:`enable_crash_log` points :mod:`faulthandler` at ``crash.log`` there, so a
native crash (a segfault in Qt or a decoder) leaves the Python stacks of every
thread behind.
"""
from __future__ import annotations

import logging
import logging.handlers
import os
from pathlib import Path

_handler: logging.Handler | None = None
_crash_file = None


def log_dir() -> Path:
    env = os.environ.get("ARMCAP_LOG_DIR")
    if env:
        return Path(env)
    from platformdirs import user_log_dir
    return Path(user_log_dir("armcap", appauthor=False))


def setup_logging(level: int = logging.INFO) -> Path:
    """Attach a rotating file handler to the ``app`` logger (once); returns the file."""
    global _handler
    folder = log_dir()
    path = folder / "armcap.log"
    if _handler is not None:
        return Path(_handler.baseFilename)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        _handler = logging.handlers.RotatingFileHandler(path, maxBytes=2_000_000, backupCount=3, encoding="utf-8")
    except OSError:
        return path
    _handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(threadName)s %(name)s: %(message)s"))
    logger = logging.getLogger("app")
    logger.addHandler(_handler)
    if logger.level == logging.NOTSET or logger.level > level:
        logger.setLevel(level)
    return path


def enable_crash_log() -> Path | None:
    """Native crashes (SIGSEGV, SIGABRT, ...) write every thread's stack to
    ``crash.log`` in the log folder (appended, with a start line per session);
    returns the file, None where it cannot be opened."""
    global _crash_file
    import datetime as _dt
    import faulthandler
    path = log_dir() / "crash.log"
    if _crash_file is not None:
        return path
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        _crash_file = open(path, "a", encoding="utf-8")       # kept open: faulthandler writes to its fd
        _crash_file.write(f"--- armcap session {os.getpid()} started "
                          f"{_dt.datetime.now().isoformat(timespec='seconds')}\n")
        _crash_file.flush()
        faulthandler.enable(file=_crash_file, all_threads=True)
    except OSError:
        return None
    return path
