"""The workbench's log file: Python logging to ``armcap.log`` in the user log
folder (platformdirs), so an error in a worker is never lost.

``ARMCAP_LOG_DIR`` overrides the folder (tests, portable installs).
"""
from __future__ import annotations

import logging
import logging.handlers
import os
from pathlib import Path

_handler: logging.Handler | None = None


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
