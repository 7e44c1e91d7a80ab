"""Saving while another process writes the study, and saving a recovered autosave (pytest-qt,
offscreen).

* The study's lock held by another process: File ▸ Save returns at once, the status bar names the
  holder and says the study is saved when it is free, and it is, once the holder lets go.
* An autosave restored after a crash is saved as Save saves: its own changes merged into the record
  as it is then (:mod:`app.core.formats.study_merge`), so what another command wrote into the
  record after the autosave is kept."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from app.core.formats.study_file import STUDY_FILE
from tests.gui.conftest import open_and_wait

pytestmark = pytest.mark.gui
ROOT = Path(__file__).resolve().parents[2]
TRIAL = "S01/drinking/1"

# Another process holding the study's lock (as `armcap study process` does while it writes the record)
# until a line arrives on its standard input.
HOLDER = r'''
import sys
from app.core.formats.study_file import study_lock
with study_lock(sys.argv[1]):
    print("HOLDING", flush=True)
    sys.stdin.readline()
'''


def _record(study: Path) -> dict:
    return json.loads((study / STUDY_FILE).read_text(encoding="utf-8"))


def test_save_never_waits_for_the_lock_another_process_holds_and_saves_when_it_is_free(qtbot, window, study):
    open_and_wait(qtbot, window, study, TRIAL)
    window.state.set_mark("start", 21)                     # the operator's change, unsaved
    holder = subprocess.Popen([sys.executable, "-c", HOLDER, str(study)], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
    try:
        assert holder.stdout.readline().strip() == "HOLDING"
        assert not window.save()                           # back at once: the lock is not free
        assert window.save_waiting
        msg = window.statusBar().currentMessage()
        assert f"the study is being written by process {holder.pid}" in msg and "saving when it is free" in msg, msg
        assert window.state.modified and not window.errors
        assert {t["id"]: t for t in _record(study)["trials"]}[TRIAL]["marks"]["start"] != 21   # not written yet
        with qtbot.waitSignal(window.saveDone, timeout=15000):
            holder.stdin.write("go\n")
            holder.stdin.flush()
    finally:
        holder.stdin.close()
        holder.wait(10)
    assert not window.save_waiting and not window.state.modified
    assert {t["id"]: t for t in _record(study)["trials"]}[TRIAL]["marks"]["start"] == 21
    assert "saved" in window.statusBar().currentMessage()


def test_a_restored_autosave_is_merged_into_the_record_as_it_is_when_saved(qtbot, study, settings, tmp_path):
    from app.widgets.main_window import MainWindow
    from app.workbench import autosave as A
    from app.workbench.project import Project

    first = MainWindow(settings)
    first.report_error = lambda *a: None
    first.ask_save = lambda: "discard"
    qtbot.addWidget(first)
    first.show()
    open_and_wait(qtbot, first, study, TRIAL)
    first.state.set_mark("start", 14)                      # the change the crash would lose
    assert first.autosave.tick()
    kept = tmp_path / "autosave"                           # the crash: its recovery folder outlives it
    shutil.copytree(first.autosave.store.folder, kept)
    first.shutdown()
    first.close()
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait(10)
    folder = A.RecoveryStore(study).folder
    shutil.rmtree(folder, ignore_errors=True)
    shutil.copytree(kept, folder)
    meta = json.loads((folder / "recovery.json").read_text())
    meta["pid"] = dead.pid                                  # written by a process that is gone
    (folder / "recovery.json").write_text(json.dumps(meta))

    other = Project.load(study)                            # another command writes the record meanwhile
    other.subjects.append("S07")
    other.save()
    assert "S07" in _record(study)["subjects"]

    offered = []
    win = MainWindow(settings)
    win.report_error = lambda *a: None
    win.ask_save = lambda: "discard"
    win.offer_recovery = lambda rec: offered.append(rec) or True
    qtbot.addWidget(win)
    win.show()
    open_and_wait(qtbot, win, study, TRIAL)
    assert len(offered) == 1 and win.state.modified
    assert win.state.project.trial(TRIAL).marks["start"] == 14
    assert win.save()
    rec = _record(study)
    assert {t["id"]: t for t in rec["trials"]}[TRIAL]["marks"]["start"] == 14     # the recovered change
    assert "S07" in rec["subjects"]                                                # and the other command's
    assert "S07" in win.state.project.subjects
    win.shutdown()
