"""User-facing errors of the measurement engine.

Every problem with the operator's input (a file, a setting, a calibration set)
is raised as an :class:`ArmcapError` subclass whose message names what is
wrong and where (file, row, column).  The command line and the workbench show
the message; they never show a traceback for these.
"""
from __future__ import annotations


class ArmcapError(Exception):
    """An error the user can act on; ``str(err)`` is the whole message."""


class InputFileError(ArmcapError):
    """A file is missing, unreadable or malformed.

    ``path``, ``row`` (1-based, counting the header as row 1) and ``column``
    (its header name) say where, when known.
    """

    def __init__(self, message: str, path=None, row: int | None = None, column: str | None = None):
        where = []
        if path is not None:
            where.append(str(path))
        if row is not None:
            where.append(f"row {row}")
        if column is not None:
            where.append(f"column '{column}'")
        full = f"{': '.join([', '.join(where)]) + ': ' if where else ''}{message}"
        super().__init__(full)
        self.path = path
        self.row = row
        self.column = column
        self.reason = message


class CalibrationError(ArmcapError):
    """A control-point set cannot be calibrated (too few, coplanar, ...)."""


class VideoError(ArmcapError):
    """A video cannot be opened or decoded; the message carries the decoder's reason."""


class Interrupted(KeyboardInterrupt):
    """Ctrl-C, as the command line raises it (see :func:`app.cli.main`).

    A subclass so that every ``except KeyboardInterrupt`` still catches it,
    while CPython's own "was the program ended by an uncaught Ctrl-C" flag —
    which it sets, by an exact type test, whenever a plain KeyboardInterrupt
    leaves an ``exec`` of a string (numpy and scipy run such strings while
    they are imported) — is left alone: a Ctrl-C that armcap caught and
    answered with exit code 130 is not turned into death by SIGINT (-2).
    """
