"""The demo's first trial made in a child process, started before Qt loads.

On a fresh install ``armcap gui`` spends seconds importing and building its
window, and the first demo trial takes seconds to render and process; done
one after the other that is twice as long as it need be.  :func:`start_child`
starts ``ensure_first_trial`` in its own process at once (the other core),
:func:`wait_child` (on the GUI's worker thread) relays its progress lines
and, when it is done, returns the study folder; if the child failed or was
never started it does the work itself, so a failure is reported as usual.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path


def child_main() -> int:
    """Entry point of the child: progress as lines ``P <done> <total>`` and ``T <phase text>``."""
    from app.core.pipeline.demo import ensure_first_trial

    def phase(text):
        print(f"T {text}", flush=True)

    def progress(d, t):
        print(f"P {int(d)} {int(t)}", flush=True)
    ensure_first_trial(progress=progress, phase=phase)
    return 0


def needed() -> bool:
    """True when neither the processed demo nor its first trial is ready."""
    from app.core.synthetic.demo_paths import first_trial_dir, processed_demo, processing_stamp  # light: no engine
    if processed_demo() is not None:
        return False
    stamp = first_trial_dir() / ".processed"
    return not (stamp.is_file() and stamp.read_text().strip() == processing_stamp())


def child_env() -> dict:
    """The child's environment: the compiled kernels run as plain Python there
    (``NUMBA_DISABLE_JIT``) unless the user chose otherwise.  On a fresh install
    compiling them costs ~20 s, while one short take runs in seconds without
    them, to the same bytes (tests/core/test_first_trial.py); the full demo,
    made in the background, compiles them for everything after."""
    env = dict(os.environ)
    env.setdefault("NUMBA_DISABLE_JIT", "1")
    return env


def start_child() -> subprocess.Popen | None:
    try:
        return subprocess.Popen([sys.executable, "-c", "import sys; from app.cli.demo_first import child_main; "
                                 "sys.exit(child_main())"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL,
                                text=True, bufsize=1, env=child_env())
    except OSError:
        return None


def wait_child(proc, progress, should_stop, phase) -> Path:
    """Relay the child's progress until it exits (or ``should_stop``: it is
    ended), then the first-trial study folder (made here if the child failed)."""
    from app.core.pipeline.demo import ensure_first_trial
    if proc is not None:
        try:
            for line in proc.stdout:
                if should_stop():
                    proc.terminate()
                    break
                kind, _, rest = line.rstrip("\n").partition(" ")
                if kind == "T":
                    phase(rest)
                elif kind == "P":
                    d, _, t = rest.partition(" ")
                    if d.isdigit() and t.isdigit():
                        progress(int(d), int(t))
        finally:
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    return ensure_first_trial(progress=progress, should_stop=should_stop, phase=phase)


#: The first-trial child started by :func:`start_early` (taken by ``armcap gui``).
EARLY: list = []
_VALUED = {"--frame", "--screenshot", "--timeout", "--size"}


def start_early(argv) -> None:
    """Start the child before the command line is even parsed, when ``argv`` opens the demo on
    its first trial (``armcap``, ``armcap gui [--demo] [--screenshot X] ...`` without a
    project or another trial) and the demo's first trial is not made yet: the import of the
    whole program (seconds) then runs beside it."""
    argv = list(argv)
    if argv and argv[0] != "gui":
        return
    rest, skip = argv[1:], False
    for a in rest:
        if skip:
            skip = False
            continue
        if a in _VALUED:
            skip = True
        elif a.startswith("--trial") or a in ("-h", "--help") or not a.startswith("-"):
            return                          # another trial, help, or a project: not the first trial
    try:
        if needed():
            child = start_child()
            if child is not None:
                EARLY.append(child)
    except Exception:  # noqa: BLE001 - the GUI starts the child itself then
        return


def take_early():
    """The child :func:`start_early` started (None: none)."""
    return EARLY.pop() if EARLY else None

