"""The Capture dock: two simulated cameras previewed with their blobs, R records, Space stops, and
the take is in the study."""
from __future__ import annotations

import time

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
    qtbot.keyClick(p, Qt.Key.Key_R)
    assert p.take is not None and not p.record_button.isEnabled(), p.messages
    qtbot.waitUntil(lambda: p.take.recorder.cameras[0].stats.frames >= 15, timeout=10000)
    time.sleep(0.2)
    p.refresh()
    assert "frames" in p.counts[0].text() and "dropped by the camera" in p.counts[0].text()
    qtbot.keyClick(p, Qt.Key.Key_Space)
    assert p.result and p.result.entry.id == "S01/drinking/1"
    assert "recorded S01/drinking/1" in p.status.text()
    assert win.state.project.trial("S01/drinking/1").videos[0].path.endswith("camera1.mkv")
    p.close_sources()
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
