"""File ▸ Save while ``armcap study`` changes the same study: the window writes only its own changes
into the record as it is then, so a trial added by a real ``armcap study add`` subprocess while the
window holds the study open is kept, and appears in the window's browser."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from app.core.formats.study_file import STUDY_FILE
from tests.gui.conftest import open_and_wait

ROOT = Path(__file__).resolve().parents[2]


def _armcap(*args) -> subprocess.CompletedProcess:
    env = {**os.environ, "ARMCAP_NO_EARLY_DEMO": "1"}
    return subprocess.run([sys.executable, "-m", "app", *map(str, args)], capture_output=True, text=True,
                          timeout=120, cwd=ROOT, env=env)


def _record(study: Path) -> dict:
    return json.loads((study / STUDY_FILE).read_text(encoding="utf-8"))


def test_save_keeps_a_trial_study_add_made_while_the_window_held_the_study(qtbot, window, study):
    open_and_wait(qtbot, window, study, "S01/drinking/1")
    assert _record(study)["kind"] == "armcap.study"          # the old folder migrated on open
    videos = sorted((study / "raw" / "S01" / "drinking" / "1").glob("camera*.avi"))
    r = _armcap("study", "add", study, "--subject", "S02", "--task", "drinking", "--video", *videos)
    assert r.returncode == 0, r.stderr
    assert "added S02/drinking/1" in r.stdout
    assert "S02/drinking/1" not in window.browser._items      # the window has not seen it yet

    entry = window.state.project.trial("S01/drinking/1")
    window.state.set_mark("start", 20)                         # the operator's own change, unsaved
    assert window.state.modified
    assert window.save()

    rec = _record(study)
    by_id = {t["id"]: t for t in rec["trials"]}
    assert set(by_id) == {"S01/drinking/1", "S02/drinking/1"}          # the command's trial kept
    assert by_id["S01/drinking/1"]["marks"]["start"] == 20             # and the window's change written
    assert by_id["S02/drinking/1"]["videos"][0]["path"] == "raw/S01/drinking/1/camera1.avi"
    assert rec["subjects"] == ["S01", "S02"]
    # the window shows the merged record: the trial in the browser, the same entry object kept
    assert "S02/drinking/1" in window.browser._items
    assert window.state.project.trial("S01/drinking/1") is entry and entry.marks["start"] == 20
    assert [t.id for t in window.state.project.trials] == ["S01/drinking/1", "S02/drinking/1"]
    assert not window.state.modified
    msg = window.statusBar().currentMessage()
    assert "trial S02/drinking/1 added" in msg and "subject S02 added" in msg, msg

    # an undo after the save still acts on the trial shown, and the next save writes it
    window.state.undo.undo()
    assert entry.marks["start"] != 20
    assert window.save()
    assert {t["id"]: t for t in _record(study)["trials"]}["S01/drinking/1"]["marks"]["start"] == entry.marks["start"]
    assert len(_record(study)["trials"]) == 2


def test_save_while_study_add_holds_the_study_lock_waits_for_it(qtbot, window, study):
    """The window's save and a command's change are made one at a time: the save waits for the lock
    the command holds (without holding up the window: Save returns at once, the status bar says who
    holds the study, and the save is made when the lock is free), then writes its change into the
    record the command left."""
    open_and_wait(qtbot, window, study, "S01/drinking/1")
    videos = sorted((study / "raw" / "S01" / "drinking" / "1").glob("camera*.avi"))
    hold = (f"import sys, time; sys.path.insert(0, {str(ROOT)!r})\n"
            "from app.core.formats.study_file import study_lock\n"
            "from app.cli import main\n"
            f"with study_lock({str(study)!r}):\n"
            "    print('held', flush=True)\n"
            "    time.sleep(1.5)\n"
            f"    rc = main(['study', 'add', {str(study)!r}, '--subject', 'S03', '--task', 'drinking', '--video', "
            f"{str(videos[0])!r}, {str(videos[1])!r}])\n"
            "sys.exit(rc)\n")
    child = subprocess.Popen([sys.executable, "-c", hold], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             cwd=ROOT, env={**os.environ, "ARMCAP_NO_EARLY_DEMO": "1"})
    try:
        assert child.stdout.readline().strip() == "held"
        window.state.set_mark("end", 40)
        with qtbot.waitSignal(window.saveDone, timeout=60000):
            assert not window.save()                           # the command holds the lock: saved later
            assert window.save_waiting
            assert "being written by" in window.statusBar().currentMessage()
    finally:
        out, err = child.communicate(timeout=120)
    assert child.returncode == 0, err
    rec = _record(study)
    by_id = {t["id"]: t for t in rec["trials"]}
    assert set(by_id) == {"S01/drinking/1", "S03/drinking/1"}
    assert by_id["S01/drinking/1"]["marks"]["end"] == 40
    assert "S03/drinking/1" in window.browser._items
