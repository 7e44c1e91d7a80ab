"""Ctrl-C answered as the command line promises: one line, exit 130, never a kill by SIGINT (-2), never
swallowed — wherever the signal lands.  Each case lands it deterministically (the process signals
itself) where a plain KeyboardInterrupt goes wrong."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _run(tmp_path, body: str) -> subprocess.CompletedProcess:
    (tmp_path / "busy_import.py").write_text(textwrap.dedent("""
        import os, signal
        os.kill(os.getpid(), signal.SIGINT)
        total = 0
        for i in range(3_000_000):        # Python code inside the import: where the handler runs
            total += i
    """))
    script = textwrap.dedent("""
        import signal, sys
        from app.cli import _on_sigint
        signal.signal(signal.SIGINT, _on_sigint)
    """) + textwrap.dedent(body)
    (tmp_path / "as_main.py").write_text(script)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(tmp_path)])}
    return subprocess.run([sys.executable, "-m", "as_main"], env=env, capture_output=True, text=True,  # as `python -m app`
                          timeout=60)


def test_ctrl_c_in_an_exec_string_still_exits_130(tmp_path):
    """numpy and scipy run ``exec("from numpy import *")`` while imported: a plain KeyboardInterrupt
    leaving such an exec makes CPython end the program by SIGINT (-2) though the command caught it."""
    r = _run(tmp_path, """
        try:
            exec("import os, signal\\nos.kill(os.getpid(), signal.SIGINT)\\nfor i in range(3_000_000): pass")
        except KeyboardInterrupt:
            print("caught", file=sys.stderr)
            sys.exit(130)
        sys.exit(0)
    """)
    assert r.returncode == 130, (r.returncode, r.stderr)
    assert r.stderr.strip() == "caught"


def test_ctrl_c_inside_an_import_ends_the_program_with_one_line(tmp_path):
    """Inside an import the exception may be swallowed by an extension module being initialised (the run
    went on to exit 0) or become ``ImportError: initialization failed``: the program ends at once."""
    r = _run(tmp_path, """
        import busy_import
        print("went on", file=sys.stderr)
        sys.exit(0)
    """)
    assert r.returncode == 130, (r.returncode, r.stderr)
    assert r.stderr.strip() == "armcap: interrupted before the command started; nothing was written"


def test_ctrl_c_inside_an_import_removes_the_output_under_way_and_keeps_the_old(tmp_path):
    old = tmp_path / "out"
    old.mkdir()
    (old / "a.txt").write_text("old run")
    r = _run(tmp_path, f"""
        from app.core.files.transaction import FolderTransaction
        with FolderTransaction({str(old)!r}) as tx:
            (tx.path / "a.txt").write_text("new run")
            import busy_import
            tx.commit()
    """)
    assert r.returncode == 130, (r.returncode, r.stderr)
    assert (old / "a.txt").read_text() == "old run"
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".out")) == []


def test_ctrl_c_between_the_swaps_two_renames_puts_the_old_folder_back(tmp_path, monkeypatch):
    from app.core.files import transaction as t
    old = tmp_path / "out"
    old.mkdir()
    (old / "a.txt").write_text("old run")
    real = os.rename
    calls = []

    def rename(a, b):
        calls.append((a, b))
        real(a, b)
        if len(calls) == 1:             # the old folder is now the backup: Ctrl-C here
            raise KeyboardInterrupt
    monkeypatch.setattr(t.os, "rename", rename)
    try:
        with t.FolderTransaction(old) as tx:
            (tx.path / "a.txt").write_text("new run")
            tx.commit()
    except KeyboardInterrupt:
        pass
    monkeypatch.setattr(t.os, "rename", real)
    assert (old / "a.txt").read_text() == "old run"
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_where_ctrl_c_ends_at_once_and_where_it_unwinds():
    """At once in an import and in a library's Python code (where the exception may be lost or
    unwind badly); in armcap's own code it unwinds, so that the clean-ups under way run."""
    import sys as _sys

    from app.cli import _unsafe_to_raise

    def frame_in(path):
        ns = {}
        exec(compile("import sys\ndef f():\n    return sys._getframe()\n", path, "exec"), ns)
        return ns["f"]()
    lib = "/x/lib/python3.11/site-packages"
    assert _unsafe_to_raise(frame_in(f"{lib}/llvmlite/binding/executionengine.py"))
    assert _unsafe_to_raise(frame_in(f"{lib}/numba/core/caching.py"))
    assert _unsafe_to_raise(frame_in("/usr/lib/python3/dist-packages/cv2/__init__.py"))
    assert not _unsafe_to_raise(frame_in(str(ROOT / "app" / "core" / "io" / "transaction.py")))
    assert not _unsafe_to_raise(_sys._getframe())
    # armcap installed into site-packages (not editable) is still armcap's own code
    from app import cli
    own = cli._OWN
    try:
        cli._OWN = f"{lib}/app/"
        assert not _unsafe_to_raise(frame_in(f"{lib}/app/core/pipeline/process.py"))
        assert _unsafe_to_raise(frame_in(f"{lib}/numba/core/caching.py"))
    finally:
        cli._OWN = own
