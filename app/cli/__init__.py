"""The ``armcap`` command: the workbench with no arguments, else a sub-command.

Each sub-command lives in its own module ``app/cli/cmd_<name>.py`` exposing
``register(subparsers)``; the parser it adds sets ``func=run(args) -> int``.
User errors (:class:`app.core.errors.ArmcapError`) become one clear line on
stderr and exit code 2 — never a traceback.  So do bad options: every
sub-command's parser is an :class:`OptionParser`, whose errors are one line
naming the option, the value given and what the option takes (no usage block).
"""
from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import re
import signal
import sys

from app import __version__
from app.core.errors import ArmcapError, Interrupted

#: Sub-command modules, in the order ``armcap --help`` lists them.
COMMANDS = [
    "gui", "demo", "calibrate", "reconstruct", "angles", "probe", "frame",
    "process", "report", "export", "study", "capture", "export_calibration",
]


class OptionError(Exception):
    """A bad command line (an unknown option, a value the option does not take); ``str(err)`` is the line."""

    def __init__(self, prog: str, message: str):
        super().__init__(message)
        self.prog = prog


def _takes(action) -> str:
    """What an option takes, in words (its type or its choices)."""
    if action is None:
        return "a value"
    if action.choices is not None:
        return "one of " + ", ".join(str(c) for c in action.choices)
    kind = {int: "a whole number", float: "a number"}.get(action.type)
    what = kind or (f"a {action.metavar}" if isinstance(action.metavar, str) else "a value")
    return what + (" per camera" if action.nargs in ("+", "*") and kind else "")


class OptionParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (:class:`OptionError`, shown by :func:`main` with exit
    code 2): the option, the value given and what the option takes, and where to read more."""

    def _action_named(self, name: str):
        if name in self._option_string_actions:
            return self._option_string_actions[name]
        for a in self._actions:
            if name in (a.dest, a.metavar) or "/".join(a.option_strings) == name:
                return a
        return None

    def error(self, message: str):          # argparse calls it with its message
        more = f"see {self.prog} --help"
        m = re.fullmatch(r"argument (\S+?): invalid (int|float) value: '(.*)'", message, flags=re.S)
        if m:
            name, kind, value = m.groups()
            raise OptionError(self.prog, f"{name} {value!r}: not {'a whole number' if kind == 'int' else 'a number'};"
                                         f" {name} takes {_takes(self._action_named(name))}")
        m = re.fullmatch(r"argument (\S+?): invalid choice: '(.*?)' \(choose from (.*)\)", message, flags=re.S)
        if m:
            name, value, choices = m.groups()
            choices = choices.replace("'", "")
            if name in ("COMMAND", "STEP", "command"):
                raise OptionError(self.prog, f"unknown {name.lower()} {value!r}: choose from {choices}; {more}")
            raise OptionError(self.prog, f"{name} {value!r}: choose from {choices}")
        m = re.fullmatch(r"argument (\S+?): expected (one|at least one) arguments?", message, flags=re.S)
        if m:
            name, n = m.groups()
            takes = _takes(self._action_named(name))
            raise OptionError(self.prog, f"{name} needs {'a value' if n == 'one' else 'at least one value'}"
                                         + (f"; {more}" if takes == "a value" else f": {takes}"))
        m = re.fullmatch(r"argument (\S+?): (.*)", message, flags=re.S)
        if m:                                   # a type's own message (ArgumentTypeError): "VALUE: why"
            name, why = m.groups()
            glue = " " if re.match(r"('[^']*'|[^\s:']+): ", why) else ": "
            raise OptionError(self.prog, f"{name}{glue}{why}")
        m = re.fullmatch(r"the following arguments are required: (.*)", message, flags=re.S)
        if m:
            raise OptionError(self.prog, f"missing {m.group(1)}; {more}")
        m = re.fullmatch(r"unrecognized arguments: (.*)", message, flags=re.S)
        if m:
            raise OptionError(self.prog, f"unknown option or extra value {m.group(1)}; {more}")
        raise OptionError(self.prog, f"{message}; {more}")


def build_parser() -> argparse.ArgumentParser:
    parser = OptionParser(
        prog="armcap",
        description="Video-based 3-D motion capture of the human arm. "
        "With no sub-command the workbench opens on the demo study.",
    )
    parser.add_argument("--version", action="version", version=f"armcap {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        modname = f"app.cli.cmd_{name}"
        if importlib.util.find_spec(modname) is None:
            continue  # sub-command not part of this build yet
        importlib.import_module(modname).register(sub)
    return parser


_running: list[str] = []        # the sub-command being run, once the arguments are parsed
_OWN = os.path.dirname(os.path.dirname(os.path.abspath(__file__))) + os.sep   # armcap's own code (app/)


def _unsafe_to_raise(frame) -> bool:
    """True when an exception raised in ``frame`` may never reach the command or may not unwind
    safely: inside an import (an extension module being initialised may swallow it, so the run goes
    on to exit 0, or turn it into ``ImportError: initialization failed``), or in a library's Python
    code, which may be a callback from C (llvmlite's object cache: "ignored", the run goes on).
    Raising in a library's code was also seen to end in a segmentation fault (1 in ~40 signals)."""
    if frame is not None:
        name = frame.f_code.co_filename
        if ("site-packages" in name or "dist-packages" in name) and not name.startswith(_OWN):
            return True
    while frame is not None:
        if frame.f_code.co_filename.startswith("<frozen importlib"):
            return True
        frame = frame.f_back
    return False


def _interrupted_line() -> str:
    """The one line a Ctrl-C prints, saying what state the output is in."""
    t = sys.modules.get("app.core.files.transaction")        # not imported yet: no output was begun
    done = t.committed_folders() if t is not None else []
    who = f"armcap {_running[0]}" if _running else "armcap"
    if done:
        return f"{who}: interrupted after its output was written (" + ", ".join(str(p) for p in done) + " is complete)"
    if not _running:
        return "armcap: interrupted before the command started; nothing was written"
    return f"{who}: interrupted (the previous output is left as it was)"


def _on_sigint(_sig, frame):
    """Ctrl-C: raise :class:`Interrupted`, so that the command unwinds (an output folder under way is
    dropped, the previous one left whole, temporary files removed).  Where the exception might not
    reach the command (see :func:`_unsafe_to_raise`: an import, a library's code) the program ends at
    once instead, as a kill would end it: the output folders under way are removed and no earlier
    output is touched (they are written as transactions)."""
    if not _unsafe_to_raise(frame):
        raise Interrupted
    from app.core.files.transaction import abandon_all
    abandon_all()
    try:
        sys.stdout.flush()
    except Exception:
        pass
    print(_interrupted_line(), file=sys.stderr, flush=True)
    os._exit(130)


def main(argv: list[str] | None = None) -> int:
    from app.core.files.transaction import committed_folders
    committed_folders(clear=True)
    previous = signal.getsignal(signal.SIGINT)
    ours = previous is signal.default_int_handler
    if ours:
        try:
            signal.signal(signal.SIGINT, _on_sigint)     # see Interrupted: exit 130, never -2
        except ValueError:                                # called from a thread other than the main one
            ours = False
    try:
        return _main(argv)
    except KeyboardInterrupt:           # Ctrl-C while the sub-commands are imported or the arguments parsed
        print(_interrupted_line(), file=sys.stderr)
        return 130
    finally:
        _running.clear()
        if ours:
            # As a program (no argv given) the work is done: a Ctrl-C while Python shuts down would only
            # kill it by SIGINT (exit -2) after the results are written; it is ignored from here on.
            signal.signal(signal.SIGINT, signal.SIG_IGN if argv is None else previous)


def _main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv is not None and (not argv or argv[0] == "gui") and os.environ.get("ARMCAP_NO_EARLY_DEMO") != "1":
        from app.cli import demo_first  # light: the demo's first trial begins while the rest loads
        demo_first.start_early(argv)
    parser = build_parser()
    if not argv:
        argv = ["gui", "--demo"] if "gui" in parser._subparsers._group_actions[0].choices else ["--help"]
    try:
        args, extra = parser.parse_known_args(argv)
        if extra:                               # said by the sub-command they were given to
            prog = " ".join(["armcap", *[v for v in (getattr(args, "command", None),
                                                      getattr(args, "study_command", None)) if v]])
            raise OptionError(prog, f"unknown option or extra value {' '.join(extra)}; see {prog} --help")
    except OptionError as err:
        print(f"{err.prog}: error: {err}", file=sys.stderr)
        return 2
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    _running[:] = [args.command]
    if args.command == "gui" and signal.getsignal(signal.SIGINT) is _on_sigint:
        signal.signal(signal.SIGINT, signal.default_int_handler)    # the window keeps Python's own Ctrl-C
    try:
        return int(args.func(args) or 0)
    except ArmcapError as err:
        print(f"armcap {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(_interrupted_line(), file=sys.stderr)
        return 130
    except SystemError as err:      # Ctrl-C inside a numba-compiled call: "CPUDispatcher(...) returned a result
        if not (_interrupted(err) or "CPUDispatcher" in str(err)):   # with an exception set"
            raise
        print(_interrupted_line(), file=sys.stderr)
        return 130
    except OSError as err:          # the file system refused (read-only, full disk, a name too long ...)
        from app.core.files.place import os_error_line
        print(f"armcap {args.command}: error: {os_error_line(err, getattr(args, 'out', None))}", file=sys.stderr)
        return 2


def _interrupted(err: BaseException) -> bool:
    """True when a KeyboardInterrupt is the cause or context of ``err`` (at any depth)."""
    seen = set()
    e = err
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
