"""From an operator's own two videos to a processed study, in the window (issue 11), on a take
rendered here - not the demo's: another subject, task, camera pair and calibration frame.

The whole path through the window's own methods (the dialogs only collect their arguments):
New study → subject → a trial from two dropped videos (paired by name) → the session's
calibration in the wizard, prefilled from the session (the calibration image beside the
videos, the control points, the guesses) → guided labels placed at the true positions → the
camera offset found with its evidence → Process → results near the truth.  Then
``armcap study process`` on the same study gives the same points3d.csv, angles.csv and
sync.json (apart from time stamps).
"""
from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from app.core.files.tables import write_csv
from app.core.synthetic.arm import markers_from_angles
from app.core.synthetic.cameras import thesis_cameras
from app.core.synthetic.motions import make_subjects, task_motion
from app.core.synthetic.render import Renderer, render_calibration_image
from app.core.video.writer import write_video

pytestmark = pytest.mark.gui

OFFSET = 4                       # camera 2 started 4 frames before camera 1: its frame k = camera-1 frame k - 4
N_AFTER_SYNC = 14                # frames kept after the sync jerk (a short take)
FRAME = np.array([[x, y, z] for x in (150.0, 560.0) for y in (120.0, 540.0) for z in (120.0, 480.0)])
FRAME[[1, 6]] += [[25.0, -15.0, 0.0], [0.0, 20.0, 30.0]]        # an as-built frame, not a perfect box
NAMES = [f"K{i + 1}" for i in range(8)]


def _cameras():
    return thesis_cameras(separation_deg=40.0, bisector_azimuth_deg=30.0, elevation_deg=15.0)


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    return make_take(tmp_path_factory.mktemp("own_recordings"))


def make_take(d):
    """Two MJPG videos (fork_cam1.avi, fork_cam2.avi), each camera's calibration image and guesses and the
    control points, in folder ``d`` as an operator would bring them; plus the truth (also for screenshots)."""
    from pathlib import Path
    d = Path(d)
    d.mkdir(parents=True, exist_ok=True)
    subject = make_subjects(1, seed=23)[0]
    motion = task_motion("fork", subject, rng=np.random.default_rng(23))
    P = markers_from_angles(subject, motion)
    f_end = motion.events["sync"] + N_AFTER_SYNC
    P = P[:f_end]
    cams = _cameras()
    rng = np.random.default_rng(5)
    offsets = [0, OFFSET]
    uv_true = []
    for c, cam in enumerate(cams):
        n = len(P) + offsets[c]
        frames1 = np.clip(np.arange(n) - offsets[c], 0, len(P) - 1)
        ren = Renderer(cam)
        write_video(d / f"fork_cam{c + 1}.avi", (ren.render(P[f], rng=rng) for f in frames1), 30.0, codec="mjpeg")
        uv_true.append(np.stack([cam.project(P[f]) for f in frames1]))
        import cv2
        cv2.imwrite(str(d / f"calib_cam{c + 1}.png"), render_calibration_image(cam, FRAME, rng=rng))
        g = cam.project(FRAME) + rng.uniform(-3, 3, (8, 2))
        write_csv(d / f"guess_camera{c + 1}.csv", ["name", "u_px", "v_px"], [[n_, *q] for n_, q in zip(NAMES, g)],
                  digits=1)
    write_csv(d / "control_points.csv", ["name", "X_mm", "Y_mm", "Z_mm"], [[n_, *q] for n_, q in zip(NAMES, FRAME)],
              comments=["the lab's calibration frame, measured"], digits=2)
    for c in range(2):                                   # the take is usable: markers apart in both views
        uv = uv_true[c]
        dist = np.linalg.norm(uv[:, :, None] - uv[:, None, :], axis=-1) + np.eye(7)[None] * 1e9
        assert dist.min() > 14.0, f"camera {c + 1}: markers {dist.min():.1f} px apart"
    return {"dir": d, "P": P, "uv": uv_true, "cams": cams}


@pytest.mark.slow
def test_a_new_study_from_two_videos_to_results_like_the_cli(qtbot, window, take, tmp_path):
    from app.widgets.new_study import open_sync
    from app.widgets.study_dialogs import AddTrialDialog
    from app.widgets.sessions import SessionsDialog
    from app.workbench import study_ops
    from tests.gui.conftest import open_and_wait

    win, tools, src = window, window.study_tools, take["dir"]
    study = tmp_path / "lab"
    # 1. a new study, a subject, a trial from two dropped videos
    assert tools.new_study(study, ["standard", "drinking", "fork", "spoon"])
    p = win.state.project
    assert p.root == study and p.tasks == ["standard", "drinking", "fork", "spoon"]
    assert tools.add_subject("P07")
    std = win.browser.tree.topLevelItem(0).child(0)
    assert std.text(0) == "standard  (none yet)" and "no standard-position take" in std.toolTip(0)
    dlg = tools.drop([src / "fork_cam2.avi", src / "fork_cam1.avi"], subject="P07", task="fork")
    assert isinstance(dlg, AddTrialDialog)
    assert [e.text() for e in dlg.videos] == [str(src / "fork_cam1.avi"), str(src / "fork_cam2.avi")]
    assert not dlg.note.isVisibleTo(dlg)                    # the names said which is which
    dlg.session.setCurrentText("day1")
    dlg.accept()
    entry = p.trial("P07/fork/1")
    assert entry.session == "day1" and entry.videos[0].path == str(src / "fork_cam1.avi")
    view = win.browser.views[entry.id]
    assert "not calibrated" in view.status_text() and "no labels" in view.status_text()
    assert not win.browser._items[entry.id].icon(0).isNull()            # the warning icon
    # 2. the session's calibrations: the wizard prefilled from the session
    ses = SessionsDialog(win)
    qtbot.addWidget(ses)
    assert ses.rows == [("day1", 0), ("day1", 1)]
    assert ses.table.item(0, 3).text() == "not calibrated"
    for c in range(2):
        wiz = ses.calibrate("day1", c)
        assert wiz.camera_name == f"camera {c + 1}" and wiz.image is not None
        assert wiz.image_source == str(src / f"calib_cam{c + 1}.png")
        assert len(wiz.detections) == 8 and "one for each of the 8 control points" in wiz.threshold_page.count.text()
        assert wiz.points.check.ok and wiz.folder == study
        cal = wiz.solve()
        assert cal is not None and cal.rms_px < 0.3
        wiz.save(wiz.save_page.path.text())
        wiz.close()
    assert p.sessions["day1"].calibrations == ["calibration/day1/camera1.json", "calibration/day1/camera2.json"]
    assert p.sessions["day1"].image_sizes == [[640, 480], [640, 480]]
    ses.refresh()
    assert ses.table.item(1, 3).text() == "calibration/day1/camera2.json" and float(ses.table.item(1, 4).text()) < 0.3
    assert p.control_points == str(src / "control_points.csv")
    assert "not calibrated" not in win.browser.views[entry.id].status_text()
    assert win.save()
    # 3. guided labels on each camera's own first two frames, at the true positions
    open_and_wait(qtbot, win, study, entry.id)
    p = win.state.project                                   # the study as saved and opened again
    lab = win.labelling
    assert lab.on and "no labels yet" in win.statusBar().currentMessage()     # guided labelling at once
    s = lab.session
    assert s.from_scratch
    assert [int(f) for f in s.labels(0).track.frames[:2]] == [0, 1]      # camera 1 from its frame 0
    for c in range(2):
        for i in range(2):
            own = int(s.labels(c).track.frames[i])
            win.state.set_frame(own - win.state.timeline.offsets[c])
            qtbot.waitUntil(lambda c=c: len(lab.overlay(c).detections()) == 7, timeout=5000)
            lab.set_active(c)
            for m in range(7):
                lab.overlay(c).click(*take["uv"][c][own, m])
    assert "Seeds complete" in lab.banner.text()
    lab.set_mode(False)
    assert win.save()
    assert "no labels" not in win.browser.views[entry.id].status_text()
    # Process > Calibration wizard with the trial open starts from its session (issue 13 item 10)
    from app.widgets.edit_tools import open_calibration_wizard
    wiz = open_calibration_wizard(win)
    assert wiz.folder == study and wiz.image_source == str(src / "calib_cam1.png") and wiz.points.check.ok
    wiz.set_camera("camera 2")
    assert wiz.image_source == str(src / "calib_cam2.png")
    wiz.solve()
    again = study / "calibration" / "day1" / "camera2_again.json"
    wiz.save(again)                                          # a trial of a session: the session's calibration
    assert p.sessions["day1"].calibrations[1] == "calibration/day1/camera2_again.json"
    assert p.calibration_paths(p.trial(entry.id))[1] == "calibration/day1/camera2_again.json"
    wiz.close()
    # the camera offset, found from the videos, with its evidence
    sync = open_sync(win, entry.id)
    qtbot.addWidget(sync)
    res = sync.find(wait=True)
    assert res.offset == OFFSET and res.verdict == "confident"
    assert f"offset <b>{OFFSET}</b>" in sync.evidence.text() and "confidence" in sync.evidence.text()
    assert len(sync.plot.getPlotItem().listDataItems()) >= 2                 # the curve and the offset found
    sync.close()
    # 4. process this trial, in the window
    with qtbot.waitSignal(win.processingFinished, timeout=60000):
        win.process_current()
    assert not win.errors, win.errors
    out = p.path(p.trial(entry.id).results)
    assert (out / "points3d.csv").is_file() and json.loads((out / "sync.json").read_text())["offsets"] == [0, OFFSET]
    assert win.browser.views[entry.id].status_text() == "processed"
    assert p.trial(entry.id).offsets == [0, OFFSET]                     # the offset found, kept by the window
    qtbot.waitUntil(lambda: win.state.trial is not None and win.state.trial.timeline.offsets == [0, OFFSET]
                    and win.frames_ready(), timeout=15000)
    from app.core.formats.trial_folder import read_trial
    data = read_trial(out)
    f = np.asarray(data.frames)
    err = np.linalg.norm(data.points - take["P"][f], axis=-1)
    assert np.nanmax(err) < 6.0 and np.isfinite(err).mean() > 0.95
    assert win.save()
    # 5. the command line on the same study: the same files
    cli = tmp_path / "lab_cli"
    shutil.copytree(study, cli)
    shutil.rmtree(cli / "results")
    from app.cli import main as cli_main
    assert cli_main(["study", "process", str(cli)]) == 0
    for name in ("points3d.csv", "angles.csv"):
        assert (cli / "results" / entry.id / name).read_bytes() == (out / name).read_bytes(), name
    a, b = (json.loads((d / "results" / entry.id / "sync.json").read_text()) for d in (study, cli))
    assert _untimed(a) == _untimed(b)
    assert study_ops.trial_status(p, p.trial(entry.id)) == []
    # a session calibration older than the trial: a warning in the browser, processing still allowed
    from app.workbench.study_view import set_session_date
    set_session_date(p, "day1", "2020-01-02")
    win.browser.refresh()
    v = win.browser.views[entry.id]
    assert v.lacks == [] and any("older than the trial" in w for w in v.warnings)
    assert v.status_text().startswith("⚠") and not win.browser._items[entry.id].icon(0).isNull()


def _untimed(d):
    if isinstance(d, dict):
        return {k: _untimed(v) for k, v in d.items() if k not in ("created", "saved", "time", "timestamp")}
    if isinstance(d, list):
        return [_untimed(v) for v in d]
    return d


def test_pairing_dropped_videos_by_name(tmp_path):
    from app.workbench.study_view import pair_videos
    for a, b in (("t1_cam1.avi", "t1_cam2.avi"), ("camera_1.mp4", "camera_2.mp4"), ("left.avi", "right.avi"),
                 ("S01-C1.mov", "S01-C2.mov")):
        for n in (a, b):
            (tmp_path / n).write_bytes(b"x")
        got = pair_videos([tmp_path / b, tmp_path / a])
        assert got.sure and [v.name for v in got.videos] == [a, b]
        for n in (a, b):
            (tmp_path / n).unlink()
    for n in ("one.avi", "two.avi", "notes.txt"):
        (tmp_path / n).write_bytes(b"x")
    got = pair_videos([tmp_path])                           # a folder whose names do not tell
    assert not got.sure and len(got.videos) == 2 and "check the order" in got.why
    assert "needs one per camera" in pair_videos([tmp_path / "one.avi"]).why


def test_a_bad_video_is_a_clear_line_and_the_study_still_works(qtbot, window, take, tmp_path):
    tools = window.study_tools
    assert tools.new_study(tmp_path / "lab2")
    assert tools.add_subject("P01")
    src = take["dir"]
    bad = tmp_path / "broken_cam2.avi"
    bad.write_bytes(b"not a video at all")
    good = tools.add_trial("P01", "fork", [src / "fork_cam1.avi", src / "fork_cam2.avi"], session="day1")
    broken = tools.add_trial("P01", "drinking", [src / "fork_cam1.avi", bad], session="day1")
    assert good is not None and broken is not None
    v = window.browser.views[broken.id]
    assert v.status_text().startswith("camera 2 video will not open")
    assert "broken_cam2.avi" in window.browser._items[broken.id].toolTip(0)
    assert "will not open" not in window.browser.views[good.id].status_text()
    # the check mark, from the browser's menu
    menu = window.browser.menu_for(window.browser._items[good.id])
    act = next(a for a in menu.actions() if a.text().startswith("A check of the tracker"))
    act.trigger()
    assert window.state.project.trial(good.id).check and "(check)" in window.browser._items[good.id].text(0)
    # the camera offset set by hand, and back to automatic
    from app.widgets.new_study import open_sync
    sync = open_sync(window, good.id)
    qtbot.addWidget(sync)
    assert "found automatically" in sync.summary.text() and not sync.plot.isVisibleTo(sync)
    sync.offset.setValue(7)
    sync.use_manual(sync.offset.value())
    assert good.offset_mode == "manual" and good.offsets == [0, 7] and "set by hand, 7 frames" in sync.summary.text()
    sync.use_automatic()
    assert good.offset_mode == "auto" and window.isWindowModified()
    sync.close()
    from app.widgets.new_study import process_ready
    assert process_ready(window) == [] and not window.processing                # nothing ready: each one says why
    assert "P01/drinking/1: camera 2" in window.errors[-1][1] and "no calibration" in window.errors[-1][1]
    assert tools.remove_trial(broken.id) and broken.id not in window.browser._items
    # a missing video is refused when the trial is added, with the reason
    assert tools.add_trial("P01", "spoon", [src / "fork_cam1.avi", tmp_path / "nowhere.avi"]) is None
    assert "nowhere.avi" in window.errors[-1][1]


def test_videos_dropped_on_the_window_open_the_trial_dialog(qtbot, window, take, tmp_path):
    from PySide6.QtCore import QMimeData, QPoint, QPointF, Qt, QUrl
    from PySide6.QtGui import QDragEnterEvent, QDropEvent
    from PySide6.QtWidgets import QApplication

    from app.widgets.study_dialogs import AddTrialDialog
    assert window.study_tools.new_study(tmp_path / "lab3") and window.study_tools.add_subject("P02")
    src = take["dir"]
    md = QMimeData()
    md.setUrls([QUrl.fromLocalFile(str(src / "fork_cam2.avi")), QUrl.fromLocalFile(str(src / "fork_cam1.avi"))])
    copy = Qt.DropAction.CopyAction
    import warnings
    with warnings.catch_warnings():                       # PySide6 marks the only constructor deprecated
        warnings.simplefilter("ignore", DeprecationWarning)
        enter = QDragEnterEvent(QPoint(50, 50), copy, md, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier)
    QApplication.sendEvent(window, enter)
    assert enter.isAccepted()
    drop = QDropEvent(QPointF(50, 50), copy, md, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier)
    QApplication.sendEvent(window, drop)
    dlg = window.study_tools.last_dialog
    assert isinstance(dlg, AddTrialDialog) and dlg.isVisible()
    assert dlg.subject.currentText() == "P02"
    assert [e.text() for e in dlg.videos] == [str(src / "fork_cam1.avi"), str(src / "fork_cam2.avi")]
    dlg.swap()
    assert dlg.videos[0].text().endswith("fork_cam2.avi")
    dlg.task.setCurrentText("standard")
    assert dlg.standard.isChecked()
    dlg.accept()
    e = window.state.project.trial("P02/standard/1")
    assert e.is_standard and e.videos[0].path.endswith("fork_cam2.avi")


def test_the_new_trial_dialog_proposes_camera_2_and_looks_beside_the_videos(qtbot, window, tmp_path):
    """cam1.mp4 chosen: cam2.mp4 beside it fills camera 2; Browse opens beside the videos; the session
    field says what it wants; File has one "new" (New study…); guesses named cam1_guess.csv are found."""
    from app.widgets.study_dialogs import AddTrialDialog
    from app.workbench.study_view import guesses_near, partner_name
    vids = tmp_path / "videos"
    vids.mkdir()
    for n in ("cam1.mp4", "cam2.mp4", "cam1_guess.csv", "cam2_guess.csv", "guess_camera1.csv"):
        (vids / n).write_bytes(b"x")
    assert window.study_tools.new_study(tmp_path / "study")
    p = window.state.project
    dlg = AddTrialDialog(p, "S01", "drinking", parent=window)
    qtbot.addWidget(dlg)
    assert dlg.session.lineEdit().placeholderText().startswith("the recording day")
    assert dlg.browse_folder() == str(p.root)                       # nothing chosen yet: the study folder
    dlg.videos[0].setText(str(vids / "cam1.mp4"))
    assert dlg.propose_partners(0) == [1]
    assert dlg.videos[1].text() == str(vids / "cam2.mp4") and "cam2.mp4" in dlg.note.text()
    assert dlg.browse_folder() == str(vids)
    dlg.videos[1].setText(str(vids / "other.mp4"))                  # a field already filled is left alone
    assert dlg.propose_partners(0) == [] and dlg.videos[1].text().endswith("other.mp4")
    assert partner_name("S01_drink_camera1.avi", 1) == "S01_drink_camera2.avi" and partner_name("a.mp4", 1) is None
    assert guesses_near(vids, 0).name == "cam1_guess.csv" and guesses_near(vids, 1).name == "cam2_guess.csv"
    file_menu = next(a.menu() for a in window.menuBar().actions() if a.text().replace("&", "") == "File")
    texts = [a.text().replace("&", "") for a in file_menu.actions() if a.text()]
    assert texts[0] == "New study…" and not any("New project" in t for t in texts)
    assert sum(t.startswith("New") for t in texts) == 1
