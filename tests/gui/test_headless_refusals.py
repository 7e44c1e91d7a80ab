"""`armcap gui --screenshot` is headless: it never waits on a dialog, its --timeout is honest
(a picture is written only when it is said to be), and a place it cannot write is refused before
Qt starts."""
from __future__ import annotations

import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))


@pytest.fixture
def moved_project(study, tmp_path, capsys):
    """A study made as a user makes one (study new, study add), whose videos were then moved away."""
    from app.cli import main
    raw = study / "raw" / "S01" / "drinking" / "1"
    vids = tmp_path / "videos"
    vids.mkdir()
    for c in (1, 2):
        shutil.copy(raw / f"camera{c}.avi", vids / f"camera{c}.avi")
    proj = tmp_path / "lab"
    assert main(["study", "new", str(proj)]) == 0
    assert main(["study", "add", str(proj), "--subject", "S ü", "--task", "drinking", "--video",
                 str(vids / "camera1.avi"), str(vids / "camera2.avi"), "--seeds", str(raw / "seeds.csv")]) == 0
    vids.rename(tmp_path / "videos_moved")
    capsys.readouterr()
    return proj


def test_screenshot_of_a_project_whose_videos_moved_does_not_wait_out_the_timeout(qtbot, moved_project, tmp_path,
                                                                                 capsys):
    from app.cli import main
    png = tmp_path / "shot.png"
    t0 = time.perf_counter()
    rc = main(["gui", str(moved_project), "--screenshot", str(png), "--timeout", "120"])
    took = time.perf_counter() - t0
    cap = capsys.readouterr()
    assert took < 60, took                                  # not the --timeout behind a relink dialog
    assert rc == 0 and png.is_file(), cap.err
    assert f"{png}:" in cap.out and "S ü/drinking/1" in cap.out and "problem(s)" in cap.out
    lines = [line for line in cap.err.splitlines() if line.strip()]
    assert lines and all(line.startswith("armcap gui: ") for line in lines), cap.err
    assert "video not found" in cap.err and "Traceback" not in cap.err


def test_no_modal_dialog_waits_in_a_headless_run(qtbot):
    from PySide6.QtWidgets import QDialog, QFileDialog, QMessageBox

    from app.cli.cmd_gui import no_modal_dialogs
    said = []
    restore = no_modal_dialogs(lambda title, text: said.append((title, text)))
    try:
        assert QMessageBox.question(None, "Replace saved label edits?", "Replace?") == QMessageBox.StandardButton.No
        QMessageBox.warning(None, "Capture", "camera 2 is gone")
        assert QDialog().exec() == QDialog.DialogCode.Rejected.value
        assert QFileDialog.getOpenFileName(None, "Open") == ("", "")
    finally:
        restore()
    assert said[:2] == [("Replace saved label edits?", "Replace?"), ("Capture", "camera 2 is gone")]
    assert "exec" not in QMessageBox.__dict__ and QFileDialog.getOpenFileName is not None


def test_timeout_writes_nothing_when_it_says_no_screenshot(study, tmp_path):
    """A --timeout too short for the trial to be shown: 'no screenshot', exit 2, and no file."""
    import os
    env = {**os.environ, "QT_QPA_PLATFORM": "offscreen", "ARMCAP_NO_EARLY_DEMO": "1", "ARMCAP_LOG_DIR": str(tmp_path)}
    png = tmp_path / "shot.png"
    r = subprocess.run([sys.executable, "-m", "app", "gui", str(study), "--screenshot", str(png),
                        "--timeout", "0.001"], capture_output=True, text=True, env=env, timeout=180, cwd=ROOT)
    if r.returncode == 0:                                    # shown within the millisecond: said and written
        assert png.is_file() and f"{png}:" in r.stdout
        return
    assert r.returncode == 2 and "no screenshot" in r.stderr and "nothing written" in r.stderr, r.stderr
    assert not png.exists()


def test_screenshot_into_a_place_that_cannot_be_written_is_refused_before_qt(tmp_path, capsys):
    from app.cli import main
    (tmp_path / "a_file").write_text("x")
    for shot, words in ((tmp_path / "a_file" / "x.png", ["a_file is a file, not a folder"]),
                        (tmp_path / "x.jpg", ["--screenshot", "PNG"]),
                        (Path("/proc/x.png"), ["system folder", "--screenshot"])):
        rc = main(["gui", str(tmp_path), "--screenshot", str(shot)])
        err = capsys.readouterr().err
        assert rc == 2 and len(err.strip().splitlines()) == 1, err
        for w in words:
            assert w in err, (w, err)
