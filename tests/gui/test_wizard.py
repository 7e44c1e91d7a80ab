"""Calibration wizard on a rendered calibration image (pytest-qt, offscreen)."""
import json

import cv2
import numpy as np
import pytest
from PySide6.QtCore import Qt

from app.cli import main as cli_main
from app.core.calib.calibration import calibrate
from app.core.detect.control_points import find_control_markers
from app.core.files.tables import read_control_points, read_pixels, write_csv
from app.core.synthetic.cameras import thesis_cameras

pytestmark = pytest.mark.gui

#: A 440 x 440 x 340 mm box of 8 control markers (the thesis frame carried 8).
BOX = np.array([[x, y, z] for x in (120.0, 560.0) for y in (110.0, 550.0) for z in (130.0, 470.0)])
NAMES = [f"C{i + 1}" for i in range(8)]


def render(cam, xyz, radius_px=7.0, size=None):
    """Dark background, bright anti-aliased discs at the projections (sub-pixel centres)."""
    w, h = size or (cam.width, cam.height)
    img = np.full((h, w), 18, np.uint8)
    for u, v in cam.project(xyz):
        cv2.circle(img, (int(round(u * 16)), int(round(v * 16))), int(round(radius_px * 16)), 230,
                   thickness=-1, lineType=cv2.LINE_AA, shift=4)
    return img


@pytest.fixture(scope="module")
def calib_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("calib")
    cam = thesis_cameras()[0]
    uv = cam.project(BOX)
    assert (uv > 10).all() and (uv[:, 0] < cam.width - 10).all() and (uv[:, 1] < cam.height - 10).all()
    img = render(cam, BOX)
    cv2.imwrite(str(d / "calibration.png"), img)
    write_csv(d / "control_points.csv", ["name", "X_mm", "Y_mm", "Z_mm"],
              [[n, *p] for n, p in zip(NAMES, BOX)], comments=["test frame, mm"], digits=3)
    rng = np.random.default_rng(3)
    write_csv(d / "guess.csv", ["name", "u_px", "v_px"],
              [[n, *(p + rng.uniform(-4, 4, 2))] for n, p in zip(NAMES, uv)], digits=1)
    return {"dir": d, "image": d / "calibration.png", "points": d / "control_points.csv",
            "guess": d / "guess.csv", "cam": cam, "img": img}


@pytest.fixture
def wizard(qtbot):
    from app.widgets.calibration_wizard import QtCalibrationWizard
    w = QtCalibrationWizard()
    qtbot.addWidget(w)
    return w


def loaded(w, f):
    w.load_still(f["image"])
    assert w.import_control_points(f["points"])
    assert w.import_guesses(f["guess"])
    return w


def cli_L(f, tmp_path, *extra):
    out = tmp_path / "cli.json"
    rc = cli_main(["calibrate", "--points", str(f["points"]), "--image", str(f["image"]), "--guess", str(f["guess"]),
                   "--out", str(out), *extra])
    assert rc == 0
    return np.array(json.loads(out.read_text())["L"])


def test_wizard_reproduces_calibrate_and_the_cli(wizard, calib_files, tmp_path):
    f = calib_files
    w = loaded(wizard, f)
    assert len(w.detections) == 8
    assert w.points.units == "mm" and w.points.check.ok
    sp = w.solve_page
    assert sp.solve_button.isEnabled() and not sp.reason.isVisibleTo(sp)
    cal = w.solve()
    assert cal is not None
    names, uv, size = find_control_markers(f["image"], f["guess"])
    _, xyz, _ = read_control_points(f["points"])
    ref = calibrate(names, xyz, uv, image_size=size)
    np.testing.assert_allclose(cal.L, ref.L, rtol=0, atol=1e-9)
    np.testing.assert_allclose(cal.L, cli_L(f, tmp_path), rtol=0, atol=1e-9)
    np.testing.assert_allclose(cal.L, f["cam"].L, rtol=1e-2, atol=1e-4)      # and near the truth
    assert cal.rms_px < 0.5 and cal.image_size == (640, 480)
    assert np.linalg.norm(cal.pose.position - f["cam"].position) < 30
    # the result page shows it: residual table, worst point, pose, reprojections
    assert sp.table.rowCount() == 8 and "RMS reprojection error" in sp.summary.text()
    assert "Camera at X" in sp.pose.text()
    assert len(sp.proj.points()) == 8
    # the distortion model too
    sp.model.setCurrentIndex(1)
    assert not w.calibration_current and not sp.isComplete()
    cal2 = w.solve()
    np.testing.assert_allclose(cal2.L, cli_L(f, tmp_path, "--model", "distortion", "--terms", "k1,k2"),
                               rtol=0, atol=1e-9)
    assert cal2.model == "distortion" and cal2.distortion.terms == ("k1", "k2")


def test_wizard_save_records_size_and_date(wizard, calib_files, tmp_path, qtbot):
    from app.core.calib.calibration import Calibration
    w = loaded(wizard, calib_files)
    w.set_camera("camera 1")
    w.solve()
    got = []
    w.calibrationSaved.connect(lambda cal, path: got.append(path))
    out = tmp_path / "cam1.json"
    w.save(out)
    back = Calibration.load(out)
    assert got == [str(out)]
    assert back.image_size == (640, 480) and back.created and back.camera_name == "camera 1"
    np.testing.assert_array_equal(back.L, w.calibration.L)
    w.show_page("save")
    assert w.currentPage() is w.save_page and "RMS" in w.save_page.info.text()


@pytest.mark.parametrize("spoil,reason", [
    (lambda m: m.remove_rows([5, 6, 7]), "5 control points"),
    (lambda m: [m.edit(i, "Z", "80") for i in range(8)], "coplanar"),
    (lambda m: m.edit(2, "X", "forty"), "row 3 ('C3'), X: 'forty' is not a number"),
    (lambda m: m.edit(4, "Y", "90,5"), "comma as decimal mark"),
    (lambda m: m.edit(1, "Z", ""), "empty cell"),
    (lambda m: m.set_units(None), "choose the units"),
    (lambda m: m.assign(3, None), "no marker assigned to C4"),
    (lambda m: m.assign(3, m.rows[2].uv), "C3 and C4 are assigned the same marker"),
])
def test_invalid_input_disables_solve_with_the_reason(wizard, calib_files, spoil, reason):
    w = loaded(wizard, calib_files)
    sp = w.solve_page
    assert sp.solve_button.isEnabled()
    spoil(w.points)
    assert not sp.solve_button.isEnabled()
    assert reason in sp.reason.text()
    assert w.solve() is None
    while w.stack.canUndo() and not sp.solve_button.isEnabled():
        w.stack.undo()
    assert sp.solve_button.isEnabled()


def test_cell_checks_show_in_the_table(wizard, calib_files):
    from PySide6.QtCore import Qt

    from app.widgets.control_points import ERROR_BG, WARNING_BG
    w = loaded(wizard, calib_files)
    m = w.points
    m.setData(m.index(4, 2), "90,5")
    assert m.rows[4].Y == "90,5"
    assert m.data(m.index(4, 2), Qt.ItemDataRole.BackgroundRole).color() == ERROR_BG
    assert "'90.5'" in m.data(m.index(4, 2), Qt.ItemDataRole.ToolTipRole)
    assert "comma" in w.points_page.status.text()
    m.setData(m.index(4, 2), "90.5")
    m.setData(m.index(0, 1), "40000")                          # 40 m in a 1 m frame
    assert m.data(m.index(0, 1), Qt.ItemDataRole.BackgroundRole).color() == WARNING_BG
    assert "far outside" in w.points_page.status.text()
    assert w.solve_page.solve_button.isEnabled()               # questioned, not refused


def test_calibration_point_commands_undo_and_redo_exactly(wizard, calib_files):
    w = loaded(wizard, calib_files)
    m, stack = w.points, w.stack
    snap = lambda: (m.point_value(-1, "rows"), m.units, m.frame_size_mm)     # noqa: E731
    for change in (lambda: m.edit(0, "X", "41.5"), lambda: m.edit(3, "name", "corner"),
                   lambda: m.assign(2, None), lambda: m.set_units("cm"), lambda: m.add_row(),
                   lambda: m.remove_rows([1, 2]), lambda: m.set_frame_size_mm(750)):
        before = snap()
        n = stack.count()
        change()
        assert stack.count() == n + 1
        after = snap()
        assert after != before
        stack.undo()
        assert snap() == before
        stack.redo()
        assert snap() == after
    n = stack.count()
    m.edit(0, "X", m.rows[0].X)                                # no change: not a step
    assert stack.count() == n


def test_assign_by_clicking_and_guided_next_row(wizard, calib_files, qtbot):
    w = loaded(wizard, calib_files)
    m, ap = w.points, w.assign_page
    truth = [r.uv for r in m.rows]
    for r in (1, 5):
        m.assign(r, None)
    assert "unassigned: C2, C6" in m.check.status_line()
    w.show_page("assign")
    assert w.currentPage() is ap and ap.current_row() == 1
    ap.click(truth[1][0] + 3, truth[1][1] - 2)                 # a rough click on C2's marker
    assert m.rows[1].uv == truth[1] and ap.current_row() == 5
    ap.click(5, 5)                                             # nowhere near a marker
    assert "no detected marker" in ap.status.text() and m.rows[5].uv is None
    ap.click(*truth[5])
    assert m.check.ok and "8 of 8 points assigned" in ap.status.text()


def test_threshold_preview_and_lost_assignments(wizard, calib_files):
    w = loaded(wizard, calib_files)
    tp = w.threshold_page
    assert "8 markers found" in tp.count.text()
    assert tp.mask_item.image is not None and tp.mask_item.image.shape == (480, 640, 4)
    w.set_threshold(250)                                       # brighter than any marker
    assert len(w.detections) == 0 and not tp.isComplete()
    assert "no longer detected" in w.solve_page.reason.text()
    w.set_threshold(120)
    assert w.points.check.ok
    w.set_detect_settings(min_area=5000)
    assert len(w.detections) == 0 and "rejected" in tp.count.text()


def test_refused_files_say_why(wizard, calib_files, tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("name,X,Y,Z\nC1,1,2,3\nC2,\"12,5\",2,3\n")
    assert not wizard.import_control_points(bad)
    assert "comma as decimal mark" in wizard.points_page.status.text()
    assert wizard.points.rows == []
    w = loaded(wizard, calib_files)
    g = tmp_path / "far.csv"
    g.write_text("name,u_px,v_px\nC1,5,5\n")
    assert not w.import_guesses(g)
    assert "C1" in w.assign_page.status.text() and "no detected marker within" in w.assign_page.status.text()


def test_units_required_for_plain_headers_and_a_video_frame(wizard, calib_files, tmp_path):
    from app.core.video.writer import write_video
    f = calib_files
    plain = tmp_path / "plain.csv"
    plain.write_text("name,X,Y,Z\n" + "".join(f"{n},{p[0] / 10},{p[1] / 10},{p[2] / 10}\n"
                                              for n, p in zip(NAMES, BOX)))
    vid = tmp_path / "calib.avi"
    write_video(vid, [f["img"]] * 4, 25.0)
    w = wizard
    w.load_video_frame(vid, 2)
    assert w.image.shape == (480, 640) and "frame 2" in w.image_source
    assert w.import_control_points(plain) and w.points.units is None
    assert w.import_guesses(f["guess"])
    assert "choose the units" in w.solve_page.reason.text()
    w.points_page.units.setCurrentText("cm")
    assert w.points.units == "cm"
    cal = w.solve()
    assert cal is not None and cal.units == "mm"
    np.testing.assert_allclose(cal.xyz, BOX, atol=1e-9)


def test_edit_tools_hook_on_a_plain_main_window(qtbot):
    from PySide6.QtGui import QUndoStack
    from PySide6.QtWidgets import QDockWidget, QLabel, QMainWindow

    from app.widgets.calibration_wizard import QtCalibrationWizard
    from app.widgets.edit_tools import install_edit_tools
    win = QMainWindow()
    qtbot.addWidget(win)
    view, proc = win.menuBar().addMenu("&View"), win.menuBar().addMenu("P&rocess")
    study = QDockWidget("Study", win)
    study.setWidget(QLabel("study"))
    win.addDockWidget(Qt.DockWidgetArea.LeftDockWidgetArea, study)
    stack = QUndoStack(win)
    dock, act = install_edit_tools(win, stack)
    assert act in proc.actions() and dock.toggleViewAction() in view.actions()
    assert win.tabifiedDockWidgets(study) == [dock]
    assert dock.history.view.stack() is stack
    act.trigger()
    wiz = win.calibration_wizard
    assert isinstance(wiz, QtCalibrationWizard) and wiz.isVisible()
    wiz.close()


def test_main_window_has_the_hook(window):
    from PySide6.QtGui import QAction
    act = window.findChild(QAction, "action_calibration_wizard")
    if act is None:
        pytest.skip("the main window does not install the edit tools (yet)")
    assert window.undo_history_dock.history.view.stack() is window.state.undo
    assert act.text() == "Calibration wizard…"


# --------------------------------------------------------------------------- issue 14: small markers on a grey court
@pytest.fixture(scope="module")
def field_files(tmp_path_factory):
    from app.core.synthetic.field import render_field_take
    d = tmp_path_factory.mktemp("field")
    render_field_take(d, seed=5, n_frames=6)
    return {"image": d / "calib_camera1.png", "points": d / "control_points.csv", "guess": d / "guess_camera1.csv"}


def test_size_limits_and_background_are_live_beside_the_threshold(wizard, field_files):
    from app.core.detect.settings import contrast_image
    w = wizard
    w.load_still(field_files["image"])
    tp = w.threshold_page
    w.show_page("markers")
    tp.threshold.setValue(140)
    n_default = len(w.detections)                       # min area 20 px: most of the 2-8 px markers are dropped
    tp.min_area.setValue(3)
    tp.max_area.setValue(80)
    tp.roundness.setValue(0.3)
    s = w.detect_settings
    assert (s.threshold, s.min_area, s.max_area, s.min_roundness) == (140, 3, 80, 0.3)
    assert len(w.detections) > n_default and "rejected" in tp.count.text()
    assert "grey" in tp.threshold_label.text() and not tp.background_px.isEnabled()
    tp.background.setCurrentText("local")
    tp.threshold.setValue(60)
    assert w.detect_settings.background == "local" and "local background" in tp.threshold_label.text()
    assert tp.background_px.isEnabled() and tp.background_px.text() == "auto"
    on = tp.mask_item.image[..., 3] > 0                 # the preview shows what the local threshold takes
    assert np.array_equal(on, contrast_image(w.image, w.detect_settings) >= 60)
    tp.background_px.setValue(21)
    assert w.detect_settings.background_px == 21
    w.set_detect_settings(background="global", threshold=140, background_px=0)
    assert tp.background.currentText() == "global" and tp.threshold.value() == 140


def test_guesses_fall_back_to_suggested_settings_and_solve(wizard, field_files):
    w = wizard
    w.load_still(field_files["image"])                  # Otsu's threshold, min area 20: markers too small
    assert w.import_control_points(field_files["points"])
    assert w.import_guesses(field_files["guess"])
    assert "suggested from the guesses" in w.assign_page.status.text()
    s = w.detect_settings
    assert s.min_area < 20 and w.threshold_page.min_area.value() == s.min_area
    cal = w.solve()
    assert cal is not None and cal.rms_px <= 0.8


def test_guess_errors_name_the_setting_to_change(wizard, field_files, tmp_path):
    w = wizard
    w.load_still(field_files["image"])
    assert w.import_control_points(field_files["points"])
    g = tmp_path / "one.csv"
    names, guess = read_pixels(field_files["guess"])
    g.write_text(f"name,u_px,v_px\n{names[0]},{guess[0][0] + 60},{guess[0][1]}\n")
    w.set_detect_settings(threshold=140, min_area=3, max_area=80, min_roundness=0.3)
    assert not w.import_guesses(g)
    text = w.assign_page.status.text()
    assert names[0] in text and ("check the guess" in text or "--threshold" in text or "--min-area" in text)


# --------------------------------------------------------------------------- issue 13 item 10: what a newcomer tripped over
def test_first_page_has_no_empty_preview_and_the_count_matches_the_points(wizard, calib_files, tmp_path):
    w = wizard
    sp, tp = w.source_page, w.threshold_page
    assert not sp.view.isVisibleTo(sp) and sp.hint.isVisibleTo(sp) and "No image yet" in sp.hint.text()
    w.load_still(calib_files["image"])
    assert sp.view.isVisibleTo(sp) and not sp.hint.isVisibleTo(sp)
    assert "the control points (next page) say how many" in tp.count.text()
    assert w.import_control_points(calib_files["points"])
    assert "one for each of the 8 control points" in tp.count.text() and "1a7f37" in tp.count.styleSheet()
    w.points.remove_rows([7])                                  # 8 markers found for a 7-point frame: not green
    assert "8 markers found for 7 control points: 1 extra" in tp.count.text()
    assert "1a7f37" not in tp.count.styleSheet()
    w.stack.undo()
    w.points.add_row()                                          # 9 points, 8 markers: one missing, red
    assert "1 missing" in tp.count.text() and "b42318" in tp.count.styleSheet()


def test_frame_size_is_explained_and_dlt11_shows_no_distortion_terms(wizard, calib_files):
    w = loaded(wizard, calib_files)
    pp, sp = w.points_page, w.solve_page
    assert "question a coordinate" in pp.frame_size.toolTip() and pp.frame_size.decimals() == 1
    assert sp.model.currentIndex() == 0
    assert not any(cb.isChecked() or cb.isEnabled() for cb in sp.terms.values())
    assert sp.terms_note.isVisibleTo(sp) and "no lens distortion terms with DLT-11" in sp.terms_note.text()
    sp.model.setCurrentIndex(1)
    assert [t for t, cb in sp.terms.items() if cb.isChecked()] == ["k1", "k2"] and not sp.terms_note.isVisibleTo(sp)
    sp.terms["k2"].setChecked(False)
    sp.model.setCurrentIndex(0)
    assert not sp.terms["k1"].isChecked()
    sp.model.setCurrentIndex(1)
    assert [t for t, cb in sp.terms.items() if cb.isChecked()] == ["k1"]          # the choice is kept
    sp.model.setCurrentIndex(0)
    w.show_page("solve")
    w.solve()
    hh = sp.table.horizontalHeader()
    fm = sp.table.fontMetrics()
    for k, head in enumerate(sp.HEAD):                          # no header is cut ("MS without")
        assert hh.sectionSize(k) >= max(fm.horizontalAdvance(x) for x in head.split("\n")), head
    assert sum(hh.sectionSize(k) for k in range(len(sp.HEAD))) <= sp.table.viewport().width() + 2   # no scrolling
    assert sp.top.getPlotItem().getAxis("bottom").labelText == "X (mm)"
    assert sp.top.getPlotItem().getAxis("left").labelText == "Y (mm)"


def test_prefill_and_file_dialogs_start_in_the_study(qtbot, calib_files, tmp_path):
    from app.widgets.calibration_wizard import QtCalibrationWizard
    w = QtCalibrationWizard(folder=tmp_path)
    qtbot.addWidget(w)
    assert w.start_dir() == str(tmp_path)
    problems = w.prefill("camera 2", calib_files["image"], 0, calib_files["points"], calib_files["guess"],
                         tmp_path / "cam2.json")
    assert problems == [] and w.camera_name == "camera 2" and w.points.check.ok
    assert w.save_page.path.text() == str(tmp_path / "cam2.json")
    assert w.start_dir(str(calib_files["image"])) == str(calib_files["dir"])
    assert w.prefill(source=tmp_path / "missing.png") and "missing.png" in w.source_page.info.text()


# --------------------------------------------------------------------------- units asked once per file
def plain_cm(path, box=BOX):
    """The frame's control points in cm under a header without units."""
    path.write_text("name,X,Y,Z\n" + "".join(f"{n},{p[0] / 10},{p[1] / 10},{p[2] / 10}\n" for n, p in zip(NAMES, box)))
    return path


@pytest.fixture
def no_units_given():
    from app.widgets.calibration_wizard import QtCalibrationWizard
    QtCalibrationWizard.units_given.clear()
    yield
    QtCalibrationWizard.units_given.clear()


def test_units_given_for_a_file_are_not_asked_again(qtbot, calib_files, tmp_path, no_units_given):
    from app.widgets.calibration_wizard import QtCalibrationWizard
    f, plain = calib_files, plain_cm(tmp_path / "frame.csv")
    first = QtCalibrationWizard()
    qtbot.addWidget(first)
    loaded(first, {**f, "points": plain})
    assert first.points.units is None and "choose the units" in first.solve_page.reason.text()
    first.points_page.units.setCurrentText("cm")                 # the operator answers once
    cal1 = first.solve()
    first.close()
    second = QtCalibrationWizard()                                # the next camera, the same file
    qtbot.addWidget(second)
    second.set_camera("camera 2")
    loaded(second, {**f, "points": plain})
    assert second.points.units == "cm" and second.points_page.units.currentText() == "cm"
    assert "Units cm, as given before for frame.csv" in second.points_page.status.text()
    cal2 = second.solve()
    assert cal2 is not None
    np.testing.assert_allclose(cal2.xyz, BOX, atol=1e-9)          # read as cm, so the true frame in mm
    np.testing.assert_allclose(cal2.L, cal1.L, rtol=0, atol=1e-12)
    moved = plain_cm(tmp_path / "moved.csv", BOX + 10.0)          # another file's content is asked for
    third = QtCalibrationWizard()
    qtbot.addWidget(third)
    assert third.import_control_points(moved) and third.points.units is None
    assert third.points_page.status.text() == "Choose the units of X, Y, Z."
    header = QtCalibrationWizard()                                # units in the header are the file's own
    qtbot.addWidget(header)
    assert header.import_control_points(f["points"]) and header.points.units == "mm"
    assert header.control_points_sha256 is None and "as given before" not in header.points_page.status.text()


def test_units_given_are_kept_in_the_study_record(qtbot, window, calib_files, tmp_path, no_units_given):
    from app.widgets.calibration_wizard import UNITS_RECORD_KEY, QtCalibrationWizard, file_sha256
    assert window.study_tools.new_study(tmp_path / "lab", ["standard", "drinking"])
    study = window.state.project
    plain = plain_cm(tmp_path / "lab" / "frame.csv")
    first = QtCalibrationWizard(parent=window)
    qtbot.addWidget(first)
    assert first.import_control_points(plain) and first.points.units is None
    first.points_page.units.setCurrentText("cm")
    first.close()
    assert study.extra[UNITS_RECORD_KEY] == {"frame.csv": {"units": "cm", "sha256": file_sha256(plain)}}
    assert window.save()
    QtCalibrationWizard.units_given.clear()                       # a later run: only the record knows
    assert window.open_path(tmp_path / "lab") and window.state.project is not study
    assert window.state.project.extra[UNITS_RECORD_KEY]["frame.csv"]["units"] == "cm"
    second = QtCalibrationWizard(parent=window)
    qtbot.addWidget(second)
    assert second.import_control_points(plain) and second.points.units == "cm"
