"""The ``armcap`` command: the workbench with no arguments, else a sub-command.

Each sub-command lives in its own module ``app/cli/cmd_<name>.py`` exposing
``register(subparsers)``; the parser it adds sets ``func=run(args) -> int``.
User errors (:class:`app.core.errors.ArmcapError`) become one clear line on
stderr and exit code 2 — never a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import sys

from app import __version__
from app.core.errors import ArmcapError

#: Sub-command modules, in the order ``armcap --help`` lists them.
COMMANDS = [
    "gui", "demo", "calibrate", "reconstruct", "angles", "probe", "frame",
    "process", "report", "export", "study",
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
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


def main(argv: list[str] | None = None) -> int:
    try:
        return _main(argv)
    except KeyboardInterrupt:           # Ctrl-C while the sub-commands are imported or the arguments parsed
        print("armcap: interrupted", file=sys.stderr)
        return 130


def _main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv is not None and (not argv or argv[0] == "gui") and os.environ.get("ARMCAP_NO_EARLY_DEMO") != "1":
        from app.cli import demo_first           # light: the demo's first trial begins while the rest loads
        demo_first.start_early(argv)
    parser = build_parser()
    if not argv:
        argv = ["gui", "--demo"] if "gui" in parser._subparsers._group_actions[0].choices else ["--help"]
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except ArmcapError as err:
        print(f"armcap {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"armcap {args.command}: interrupted (the previous output is left as it was)", file=sys.stderr)
        return 130
    except SystemError as err:      # Ctrl-C inside a numba-compiled call: "CPUDispatcher(...) returned a result
        if not (_interrupted(err) or "CPUDispatcher" in str(err)):   # with an exception set"
            raise
        print(f"armcap {args.command}: interrupted (the previous output is left as it was)", file=sys.stderr)
        return 130
    except OSError as err:          # the file system refused (read-only, full disk, a system folder ...)
        where = err.filename or "the output"
        print(f"armcap {args.command}: error: {where}: {err.strerror or err}; free space or choose another place",
              file=sys.stderr)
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
