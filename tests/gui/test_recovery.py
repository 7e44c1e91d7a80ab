"""Crash recovery in the window: edits made, the process killed, the next start
offers them back and restores them exactly; a second window finds the project
locked and opens it read-only; the autosave is written only when something changed."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from app.workbench import autosave as A

ROOT = Path(__file__).resolve().parents[2]

# The crashing session: open the study, move marker 3 of camera 1 at sample 5 by (+3.25, -1.5) px,
# hide marker 6 there, set the task's start mark to 12, autosave (the 30 s timer's tick), write the
# edited arrays for the test to compare, print READY and wait to be killed.
CHILD = r'''
import sys, time
import numpy as np
from PySide6.QtCore import QEventLoop, QTimer, QSettings
from PySide6.QtWidgets import QApplication
app = QApplication([])
from app.widgets.main_window import MainWindow
from app.workbench.commands import LabelPatchCommand
from app.workbench import autosave as A
study, expect, ini = sys.argv[1:4]
win = MainWindow(QSettings(ini, QSettings.Format.IniFormat))
win.report_error = lambda *a: print("error", a, flush=True)
win.show()
win.open_path(study)
loop = QEventLoop(); t0 = time.time()
poll = QTimer(); poll.setInterval(20)
poll.timeout.connect(lambda: (win.state.trial is not None or time.time() - t0 > 60) and loop.quit())
poll.start(); loop.exec(); poll.stop()
s = win.labelling.session_for(win.state.trial)
st = s.store.labels(0).copy()
st.track.uv[5, 2] += (3.25, -1.5)
st.hidden[5, 5] = True
win.state.undo.push(LabelPatchCommand(s.store, 0, st, "edit"))
win.state.set_mark("start", 12)
assert win.autosave.tick()
assert not win.autosave.tick()                       # unchanged: not written again
a = A.label_arrays(s.store.labels(0))
np.savez(expect, **a)
print("READY", flush=True)
time.sleep(120)
'''


def _env(tmp_path):
    env = dict(os.environ)
    env["QT_QPA_PLATFORM"] = "offscreen"
    env["ARMCAP_NO_GL"] = "1"
    env["PYTHONPATH"] = str(ROOT)
    return env


def _wait_for_trial(qtbot, win):
    qtbot.waitUntil(lambda: win.state.trial is not None, timeout=30000)


@pytest.mark.slow
def test_killed_session_is_offered_back_and_restored_exactly(qtbot, study, tmp_path, settings):
    from app.widgets.main_window import MainWindow
    expect = tmp_path / "expect.npz"
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(study), str(expect), str(tmp_path / "c.ini")],
                             env=_env(tmp_path), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        line = ""
        t0 = time.time()
        while "READY" not in line and time.time() - t0 < 90:
            line = child.stdout.readline()
            if not line and child.poll() is not None:
                break
        assert "READY" in line, f"child did not get ready: {line!r} {child.stdout.read()}"

        # a second window while the first lives: read-only, with the banner, Save refused
        second = MainWindow(settings)
        second.report_error = lambda *a: None
        second.offer_recovery = lambda rec: pytest.fail("no recovery offered while its window lives")
        qtbot.addWidget(second)
        second.show()
        second.open_path(study)
        assert second.autosave.read_only and "read-only" in second.autosave.banner.text()
        assert str(child.pid) in second.autosave.banner.text()
        assert not second.save()
        second.shutdown()
        second.close()
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(10)
        child.stdout.close()

    offered = []
    win = MainWindow(settings)
    win.report_error = lambda *a: None
    win.ask_save = lambda: "discard"
    win.offer_recovery = lambda rec: offered.append(rec) or True
    qtbot.addWidget(win)
    win.show()
    win.open_path(study)
    _wait_for_trial(qtbot, win)
    assert len(offered) == 1 and offered[0].project is not None and list(offered[0].labels) == [win.state.trial.id]
    assert not win.autosave.read_only                     # the dead window's lock is stale
    s = win.labelling.session_for(win.state.trial)
    got = A.label_arrays(s.store.labels(0))
    with np.load(expect) as z:
        for k in z.files:
            np.testing.assert_array_equal(got[k], z[k], err_msg=k)
    assert win.state.marks()["start"] == 12               # the project change came back too
    assert win.state.modified                              # recovered, not saved yet
    win.state.undo.undo()                                  # the restore is an undo step
    assert not np.array_equal(A.label_arrays(s.store.labels(0))["uv"], got["uv"], equal_nan=True)
    win.state.undo.redo()
    assert win.save()
    assert A.RecoveryStore(study).load() is None          # saved: nothing left to recover
    win.shutdown()


def test_autosaver_writes_only_changes_and_clears(tmp_path):
    store = A.RecoveryStore(tmp_path / "proj", base=tmp_path / "rec")
    snap = {"p": None, "l": {}}
    saver = A.Autosaver(store, lambda: (snap["p"], snap["l"]))
    assert not saver.tick() and store.load() is None
    arrays = {"uv": np.arange(12.0).reshape(2, 3, 2), "status": np.ones((2, 3), np.int8),
              "confidence": np.full((2, 3), np.nan), "predicted": np.zeros((2, 3, 2)),
              "det_index": -np.ones((2, 3), np.int64), "frames": np.array([4, 5]), "hidden": np.zeros((2, 3), bool)}
    snap["l"] = {"S01/drinking/1": {1: arrays}}
    assert saver.tick() and not saver.tick()
    rec = store.load()
    for k, v in arrays.items():
        np.testing.assert_array_equal(rec.labels["S01/drinking/1"][1][k], v)
    assert store.pending() is None                        # written by this (live) process
    snap["p"] = {"name": "x"}
    assert saver.tick() and store.load().project == {"name": "x"}
    saver.saved()
    assert store.load() is None


def test_lock_of_a_dead_process_is_stale(tmp_path):
    (tmp_path / A.LOCK_FILE).write_text('{"pid": 999999999, "host": "%s"}' % __import__("socket").gethostname())
    lock = A.ProjectLock(tmp_path)
    assert lock.holder() is None and lock.acquire()
    assert A.ProjectLock(tmp_path).holder() is None       # held by this process: not another's
    lock.release()
    assert not (tmp_path / A.LOCK_FILE).exists()


def test_screenshot_with_a_deleted_video_prints_the_problem_instead_of_a_dialog(qtbot, study, tmp_path, capsys):
    """`gui PROJECT --screenshot` never waits on the relink dialog: the missing video is printed
    and the window (the other camera) is grabbed within --timeout."""
    from app.cli import main
    (study / "raw" / "S01" / "drinking" / "1" / "camera2.avi").unlink()
    png = tmp_path / "shot.png"
    t0 = time.perf_counter()
    rc = main(["gui", str(study), "--screenshot", str(png), "--timeout", "20"])
    took = time.perf_counter() - t0
    err = capsys.readouterr().err
    assert took < 25 and png.is_file()
    assert "camera2.avi" in err and "video not found" in err and "Traceback" not in err
    assert rc in (0, 2)
