"""The Capture dock: two simulated cameras previewed with their blobs, the writers of the next take
started with the previews and used by Record, R records, Space stops, and the take is in the study;
the reference marker set by clicking it in each preview."""
from __future__ import annotations

import time

import numpy as np
from PySide6.QtCore import Qt

from tests.core.study_takes import make_calibration, make_take


def test_capture_dock_records_a_take_into_the_study(qtbot, tmp_path):
    from app.core.capture.simulated import SimulatedCamera
    from app.widgets.capture import show_capture
    from app.widgets.main_window import MainWindow
    from app.workbench.study_ops import new_study

    make_calibration(tmp_path / "in")
    take = make_take(tmp_path / "take", frames=30)
    project = new_study(tmp_path / "lab")
    project.subjects.append("S01")
    project.save()
    win = MainWindow()
    qtbot.addWidget(win)
    assert win.open_path(project.root)
    assert win.capture_action.text() == "&Capture…"
    srcs = [SimulatedCamera(v, loop=True) for v in take["videos"]]
    for s in srcs:
        s.open()
    dock = show_capture(win, srcs, "S01", "drinking")
    p = dock.panel
    win.show()
    qtbot.waitUntil(lambda: all(v.pixmap() is not None and not v.pixmap().isNull() for v in p.previews), timeout=5000)
    qtbot.waitUntil(lambda: "7 of 7 markers" in p.checks[0].text() and "7 of 7" in p.checks[1].text(), timeout=5000)
    assert p.trial.placeholderText() == "next: 1"
    # the writers of the take are started with the previews (importing their codecs meanwhile): Record uses them
    assert len(p.writers) == 2 and all(w.process.is_alive() for w in p.writers)
    qtbot.waitUntil(lambda: all(w.idle() for w in p.writers), timeout=60000)
    ahead = [w.pid for w in p.writers]
    assert [w.video_path for w in p.writers] == [None, None]        # no take's files yet
    qtbot.keyClick(p, Qt.Key.Key_R)
    assert p.take is not None and not p.record_button.isEnabled(), p.messages
    assert [c.pid for c in p.take.recorder.cameras] == ahead and p.writers == []
    qtbot.waitUntil(lambda: p.take.recorder.cameras[0].stats.frames >= 15, timeout=10000)
    time.sleep(0.2)
    p.refresh()
    assert "frames" in p.counts[0].text() and "dropped by the camera" in p.counts[0].text()
    qtbot.keyClick(p, Qt.Key.Key_Space)
    assert p.result and p.result.entry.id == "S01/drinking/1"
    assert "recorded S01/drinking/1" in p.status.text()
    assert win.state.project.trial("S01/drinking/1").videos[0].path.endswith("camera1.mkv")
    # right after the take, the next take's writers are started
    assert len(p.writers) == 2 and not {w.pid for w in p.writers} & set(ahead)
    assert all(w.fits(c + 1, s) for c, (w, s) in enumerate(zip(p.writers, srcs)))
    nxt = list(p.writers)
    p.close_sources()
    assert p.writers == [] and [w.process.exitcode for w in nxt] == [0, 0]     # ended, nothing written
    win.shutdown()


def test_the_still_button_writes_the_sessions_calibration_images(qtbot, tmp_path):
    import numpy as np

    from app.core.capture.simulated import SimulatedCamera
    from app.core.video.source import open_video
    from app.widgets.capture import show_capture
    from app.widgets.main_window import MainWindow
    from app.workbench.project import Project
    from app.workbench.study_ops import new_study

    cal = make_calibration(tmp_path / "in")
    project = new_study(tmp_path / "lab")
    win = MainWindow()
    qtbot.addWidget(win)
    assert win.open_path(project.root)
    srcs = [SimulatedCamera(v, loop=True) for v in cal["videos"]]      # the calibration frame in view
    for s in srcs:
        s.open()
    dock = show_capture(win, srcs, session="day1")
    p = dock.panel
    win.show()
    assert "standard" in [p.task.itemText(i) for i in range(p.task.count())]   # the standard-position take
    qtbot.waitUntil(lambda: all(s.latest is not None for s in srcs), timeout=5000)
    paths = p.still()
    assert [x.name for x in paths] == ["still_camera1.png", "still_camera2.png"], p.messages
    assert "calibration image" in p.status.text()
    import cv2
    for c, path in enumerate(paths):                 # the still is one of the camera's frames, bit for bit
        v = open_video(cal["videos"][c])
        still = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        assert any(np.array_equal(still, v.frame(i)) for i in range(len(v)))
    ses = Project.load(project.root).sessions["day1"]
    assert ses.sources == ["calibration/day1/still_camera1.png", "calibration/day1/still_camera2.png"]
    assert ses.calibrations == [None, None]
    p.refresh()                        # no reference marker stored yet: the check says a bump is not checked
    assert "bump not checked (no reference marker in session day1's calibration" in p.checks[0].text()
    p.session.setText("")
    p._session_changed()
    assert p.still() == [] and "give the session" in p.status.text()
    p.close_sources()
    win.shutdown()


def test_the_reference_marker_is_set_by_clicking_it_in_each_preview(qtbot, tmp_path):
    """The operator clicks the room's fixed marker (here a control marker of the calibration frame) a
    few pixels off in each preview: it is found in the session's calibration image and stored in the
    session's calibration of each camera, as armcap capture --reference-marker does; the live checks
    then measure its place.  A click on no marker is one line, and nothing is stored."""
    from PySide6.QtCore import QPoint

    from app.core.calib.calibration import Calibration
    from app.core.capture.simulated import SimulatedCamera
    from app.widgets.capture import show_capture
    from app.widgets.main_window import MainWindow
    from app.workbench.study_ops import calibrate_session, new_study

    cal = make_calibration(tmp_path / "in")
    project = new_study(tmp_path / "lab")
    paths = [calibrate_session(project, "day1", c, cal["images"][c - 1], cal["points"], cal["guesses"][c - 1])
             for c in (1, 2)]
    project.save()
    k = 5                                               # a control marker stands in for the room's fixed marker
    at = [Calibration.load(path).uv[k] for path in paths]
    win = MainWindow()
    qtbot.addWidget(win)
    assert win.open_path(project.root)
    srcs = [SimulatedCamera(v, loop=True) for v in cal["videos"]]
    for s in srcs:
        s.open()
    dock = show_capture(win, srcs)
    p = dock.panel
    win.resize(1400, 900)
    win.show()
    qtbot.waitUntil(lambda: all(v.pixmap() is not None and not v.pixmap().isNull() for v in p.previews), timeout=5000)

    def click(c, u, v):
        pv = p.previews[c - 1]
        w = pv.widget_point(u, v)
        qtbot.mouseClick(pv, Qt.MouseButton.LeftButton, pos=QPoint(round(w.x()), round(w.y())))

    p.reference_button.click()                          # no session given: said, and the mode is left
    assert not p.reference_button.isChecked() and "give the session first" in p.status.text()
    p.session.setText("day1")
    p._session_changed()
    before = [path.read_bytes() for path in paths]
    p.reference_button.click()
    assert p.reference_button.isChecked() and "camera 1's preview" in p.status.text()
    click(1, 3, 3)                                      # a corner without a marker
    assert "now the reference marker in camera 2's preview" in p.status.text()
    click(2, *(at[1] + (3, -2)))
    assert "camera 1: no marker within 24 px" in p.status.text() and "click again" in p.status.text(), p.messages
    assert [path.read_bytes() for path in paths] == before and p.reference_button.isChecked()
    for c in (1, 2):
        click(c, *(at[c - 1] + (-3, 2)))
    assert not p.reference_button.isChecked(), p.messages
    assert "camera 1: reference marker at" in p.status.text() and "stored in camera2.json" in p.status.text()
    for c, path in enumerate(paths):
        ref = Calibration.load(path).reference_marker
        assert np.hypot(*(np.array(ref["uv_px"]) - at[c])) < 0.3, ref
        assert ref["image"].startswith("calib") and p.checkers[c].reference_uv == tuple(ref["uv_px"])
    p.refresh()
    for c in (1, 2):                                    # the camera did not move: the check measures 0 px
        assert f"camera {c}: reference marker 0.0 px from its place at calibration" in p.checks[c - 1].text()
    p.close_sources()
    win.shutdown()
