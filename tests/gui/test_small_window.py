"""The trial view in a lab laptop's window (1280 × 720, 1366 × 768) and a netbook's (1024 × 600): every
pane whole and usable.

Measured on the window's geometry (offscreen): the angle graphs at least PLOT_MIN_HEIGHT high as
shown (not only as laid out: the part the window clips off does not count), every pane's title
whole, the stick planes inside their column; and the 3-D view's numbers and axis names clear of
the scene's points in a column as narrow as labelling leaves it.
"""
from __future__ import annotations

import numpy as np
import pytest
from PySide6.QtGui import QFontMetricsF
from PySide6.QtWidgets import QDockWidget

from tests.gui.conftest import open_and_wait


def _shown_rect(widget):
    """The part of ``widget`` inside every one of its parents (what the window can show of it), in the
    window's coordinates."""
    from PySide6.QtCore import QPoint, QRect
    top = widget.window()
    shown = QRect(widget.mapTo(top, QPoint(0, 0)), widget.size())
    p = widget.parentWidget()
    while p is not None and p is not top:
        shown = shown.intersected(QRect(p.mapTo(top, QPoint(0, 0)), p.size()))
        p = p.parentWidget()
    return shown.intersected(top.rect())


def _label_whole(label) -> bool:
    """A QLabel shows all of its text: wrapped, all its lines; on one line, its width."""
    if not label.isVisible() or not label.text():
        return True
    if label.wordWrap():
        return label.heightForWidth(label.width()) <= label.height() and _shown_rect(label).height() >= label.height()
    return label.sizeHint().width() <= label.width()


def _problems(win) -> list[str]:
    from app.widgets.angle_graphs import PLOT_MIN_HEIGHT
    out = []
    for joint, pw in win.angles.plots.items():
        if win.angles.fold_level == "strip":           # folded to one line while labelling on a short screen
            break
        shown = _shown_rect(pw).height()
        if shown < PLOT_MIN_HEIGHT:
            out.append(f"{joint} graph shown {shown} px high (laid out {pw.height()})")
    for lab in [win.angles.convention, *win.angles.headers.values(), win.sticks.view3d.title]:
        if not _label_whole(lab):
            out.append(f"label cut: {lab.text()[:40]!r} ({lab.width()} x {lab.height()})")
    for lab in [v.header for v in win.views]:          # the videos' titles
        if lab.isVisible() and not lab.fits():
            out.append(f"text cut: {lab.text()!r}")
    sticks = win.sticks
    column = sticks.scroll.viewport()
    for box, pw in zip(sticks.boxes, sticks.plots):
        if not box.isVisible():
            continue
        title = pw.plotItem.titleLabel
        if title.item.boundingRect().width() > pw.width():
            out.append(f"plane title cut: {title.text}")
        scene = pw.plotItem.geometry()                  # the plot as drawn: never wider than its widget
        if scene.width() > pw.width() + 0.5 or scene.height() > pw.height() + 0.5:
            out.append(f"{title.text}: drawn {scene.width():.0f} x {scene.height():.0f} in {pw.width()} x {pw.height()}")
        g = pw.geometry()
        if g.left() < 0 or g.top() < 0 or g.right() >= box.width() or g.bottom() >= box.height():
            out.append(f"{title.text}: plot {g} outside its cell {box.size()}")
        left = box.mapTo(column, box.rect().topLeft()).x()
        right = box.mapTo(column, box.rect().bottomRight()).x()
        if left < 0 or right >= column.width():
            out.append(f"{title.text}: cell {left}..{right} outside its column 0..{column.width()}")
    v3 = sticks.view3d
    left, right = v3.mapTo(column, v3.rect().topLeft()).x(), v3.mapTo(column, v3.rect().bottomRight()).x()
    if left < 0 or right >= column.width():
        out.append(f"3-D view {left}..{right} outside its column 0..{column.width()}")
    for dock in win.findChildren(QDockWidget):
        if dock.isVisible() and not dock.isFloating():
            need = QFontMetricsF(dock.font()).horizontalAdvance(dock.windowTitle())
            if need > dock.width():
                out.append(f"dock title cut: {dock.windowTitle()!r} in {dock.width()} px")
    bar = win.pages.tabBar()
    for i in range(bar.count()):
        need = QFontMetricsF(bar.font()).horizontalAdvance(bar.tabText(i))
        if need > bar.tabRect(i).width():
            out.append(f"page tab cut: {bar.tabText(i)!r}")
    return out


@pytest.mark.parametrize("size", [(1280, 720), (1366, 768), (1024, 600)])
def test_a_laptop_window_shows_every_pane_whole(qtbot, window, study_src, size):
    """The trial view, labelling, and the trial view again: graphs at their least height or more,
    titles whole, the stick planes and the 3-D view inside their column."""
    win = open_and_wait(qtbot, window, study_src, frame=40)
    win.resize(*size)
    qtbot.waitUntil(lambda: win.size().width() == size[0] and win.size().height() == size[1], timeout=3000)
    qtbot.wait(100)
    assert win.angles.curves, "the fixture trial has angle curves to show"
    assert _problems(win) == [], f"trial view at {size}"
    assert all(b.isVisible() for b in win.sticks.boxes) and win.sticks.arrangement in ("grid", "column")
    win.labelling.set_mode(True)
    qtbot.waitUntil(lambda: win.labelling.dock.isVisible(), timeout=3000)
    qtbot.wait(100)
    assert _problems(win) == [], f"labelling at {size}"
    if size[1] >= 720:                                  # a laptop's window holds the videos and the whole graphs
        assert win.angles.fold_level == "full", size
    assert win.sticks.view3d.isVisible() and win.sticks.arrangement == "alone"
    win.labelling.set_mode(False)
    qtbot.wait(100)
    assert _problems(win) == [], f"the trial view again at {size}"


def test_labelling_on_a_netbook_gives_the_videos_the_room(qtbot, window, study_src):
    """At 1024 x 600 while labelling the video pictures are at least LABELLING_VIDEO_MIN_HEIGHT high as shown and
    every labelled marker of the frame is drawn inside its picture; the graphs give way (not all of them
    shown); leaving labelling brings back the graphs as the trial view shows them at that size."""
    from PySide6.QtCore import QPoint, QPointF
    from app.widgets.main_layout import LABELLING_VIDEO_MIN_HEIGHT
    from app.widgets.angle_graphs import PLOT_MIN_HEIGHT
    from app.workbench.overlays import overlay_for
    win = open_and_wait(qtbot, window, study_src, frame=40)
    win.resize(1024, 600)
    qtbot.waitUntil(lambda: win.size().width() == 1024 and win.size().height() == 600, timeout=3000)
    qtbot.wait(100)
    trial_view_level = win.angles.fold_level
    win.labelling.set_mode(True)
    qtbot.waitUntil(lambda: win.labelling.dock.isVisible(), timeout=3000)
    qtbot.wait(150)
    assert win.angles.fold_level != "full"
    assert not win.angles.convention.isVisible() and not any(h.isVisible() for h in win.angles.headers.values())
    top = win.window()
    n_markers = 0
    for c, v in enumerate(win.views[:win.state.trial.timeline.n_cameras]):
        shown = _shown_rect(v.graphics)
        assert shown.height() >= LABELLING_VIDEO_MIN_HEIGHT, f"camera {c + 1}: picture {shown.height()} px high"
        uv = overlay_for(win.state.trial, c, win.state.frame).uv
        assert uv is not None
        for m, (x, y) in enumerate(uv):
            if not np.isfinite([x, y]).all():
                continue
            at = v.graphics.mapFromScene(v.vb.mapViewToScene(QPointF(float(x), float(y))))
            assert shown.contains(v.graphics.mapTo(top, at)), f"camera {c + 1} marker {m + 1} at {at} outside {shown}"
            assert v.vb.sceneBoundingRect().contains(v.vb.mapViewToScene(QPointF(float(x), float(y))))
            n_markers += 1
    assert n_markers >= 10, "the fixture frame has its markers labelled in both cameras"
    if win.angles.fold_level == "bare":
        assert min(_shown_rect(pw).height() for pw in win.angles.plots.values()) >= PLOT_MIN_HEIGHT
        assert "flexion" in win.angles.plots["elbow"].toolTip()        # the hidden header's curve names
    else:
        assert win.angles.strip.isVisible()
    win.labelling.set_mode(False)
    qtbot.wait(150)
    assert win.angles.fold_level == trial_view_level != "strip" and not win.angles.strip.isVisible()
    assert all(pw.isVisible() for pw in win.angles.plots.values())
    assert _problems(win) == []


def test_the_trial_view_on_a_netbook_keeps_the_pictures_and_a_share_for_the_dock(qtbot, window, study_src):
    """At 1024 x 600 in the trial view (not labelling) the video pictures are at least LABELLING_VIDEO_MIN_HEIGHT
    high as shown, the graphs fold as far as that needs (each plot still PLOT_MIN_HEIGHT high), and the Study
    dock takes at most STUDY_DOCK_SHARE of the width (and no less than its least); at 1600 x 960 the dock has
    its whole width again and the graphs are whole, with their note and headers, at their share of the column."""
    from app.widgets.main_layout import GRAPHS_SHARE, LABELLING_VIDEO_MIN_HEIGHT, STUDY_DOCK_SHARE
    from app.widgets.angle_graphs import PLOT_MIN_HEIGHT
    from app.widgets.study_browser import LEAST_WIDTH, WIDTH
    win = open_and_wait(qtbot, window, study_src, frame=40)
    assert win.browser_dock.width() == WIDTH
    win.resize(1024, 600)
    qtbot.waitUntil(lambda: win.size().width() == 1024 and win.size().height() == 600, timeout=3000)
    qtbot.waitUntil(lambda: win.browser_dock.width() <= int(1024 * STUDY_DOCK_SHARE), timeout=3000)
    qtbot.wait(100)
    assert LEAST_WIDTH <= win.browser_dock.width() <= int(1024 * STUDY_DOCK_SHARE) < WIDTH
    assert not win.labelling.on
    for c, v in enumerate(win.views[:win.state.trial.timeline.n_cameras]):
        shown = _shown_rect(v.graphics).height()
        assert shown >= LABELLING_VIDEO_MIN_HEIGHT, f"camera {c + 1}: picture {shown} px high"
    angles = win.angles
    assert angles.fold_level == "bare"                  # the full graphs do not fit under 150 px pictures here
    assert not angles.convention.isVisible() and not any(h.isVisible() for h in angles.headers.values())
    assert min(_shown_rect(pw).height() for pw in angles.plots.values()) >= PLOT_MIN_HEIGHT
    assert "flexion" in angles.plots["elbow"].toolTip()
    assert _problems(win) == []
    win.resize(1600, 960)
    qtbot.waitUntil(lambda: angles.fold_level == "full", timeout=3000)
    qtbot.waitUntil(lambda: win.browser_dock.width() == WIDTH, timeout=3000)
    qtbot.wait(100)
    assert angles.convention.isVisible() and all(h.isVisible() for h in angles.headers.values())
    sizes = win.centre_splitter.sizes()
    assert abs(sizes[1] / sum(sizes) - GRAPHS_SHARE) < 0.02, sizes
    assert min(_shown_rect(v.graphics).height() for v in win.views) >= 2 * LABELLING_VIDEO_MIN_HEIGHT
    assert _problems(win) == []


def test_the_study_dock_keeps_the_width_the_operator_drags_it_to(qtbot, window, study_src, settings):
    """Dragging the Study dock's edge to 330 px keeps 330 px in the settings, and a 1024 x 600 window then
    leaves the dock at that width (not its share of the window); a new window with those settings starts
    with it."""
    from PySide6.QtCore import QPoint, Qt
    from app.widgets.main_layout import LAYOUT_KEYS
    from app.widgets.main_window import MainWindow
    win = open_and_wait(qtbot, window, study_src, frame=40)
    dock = win.browser_dock
    qtbot.wait(100)
    start = dock.width()
    y = dock.geometry().center().y()
    edge = next(x for x in range(dock.geometry().right(), dock.geometry().right() + 12)
                if win.childAt(QPoint(x, y)) is None or win.childAt(QPoint(x, y)) is win)
    qtbot.mousePress(win, Qt.MouseButton.LeftButton, pos=QPoint(edge, y))
    for x in range(edge, edge - (start - 330) - 1, -5):
        qtbot.mouseMove(win, QPoint(x, y))
        qtbot.wait(5)
    qtbot.mouseMove(win, QPoint(edge - (start - 330), y))
    qtbot.wait(50)
    qtbot.mouseRelease(win, Qt.MouseButton.LeftButton, pos=QPoint(edge - (start - 330), y))
    qtbot.wait(50)
    assert abs(dock.width() - 330) <= 2, dock.width()
    assert int(settings.value(LAYOUT_KEYS["study_dock"])) == dock.width()
    dragged = dock.width()
    win.resize(1024, 600)
    qtbot.waitUntil(lambda: win.size().width() == 1024, timeout=3000)
    qtbot.wait(150)
    assert dock.width() == dragged
    again = MainWindow(settings)
    again.ask_save = lambda: "discard"
    qtbot.addWidget(again)
    again.show()
    qtbot.waitUntil(lambda: again.browser_dock.width() == dragged, timeout=3000)
    again.shutdown()


def test_the_graphs_unfold_when_the_window_grows_while_labelling(qtbot, window, study_src):
    """Labelling at 1024 x 600 folds the graphs; the window made 1280 x 800 while still labelling shows them whole;
    folded to one line they take that line alone."""
    from app.widgets.main_layout import LABELLING_VIDEO_MIN_HEIGHT
    from app.widgets.angle_graphs import PLOT_MIN_HEIGHT
    win = open_and_wait(qtbot, window, study_src, frame=40)
    win.resize(1024, 600)
    qtbot.wait(100)
    win.labelling.set_mode(True)
    qtbot.waitUntil(lambda: win.labelling.dock.isVisible(), timeout=3000)
    qtbot.waitUntil(lambda: win.angles.fold_level != "full", timeout=3000)
    win.resize(1280, 800)
    qtbot.waitUntil(lambda: win.angles.fold_level == "full", timeout=3000)
    qtbot.wait(100)
    assert _problems(win) == []
    assert min(_shown_rect(v.graphics).height() for v in win.views) >= LABELLING_VIDEO_MIN_HEIGHT
    angles = win.angles
    angles.fold("strip")                                # the least: one line in the graphs' place
    qtbot.wait(50)
    assert angles.strip.isVisible() and not any(pw.isVisible() for pw in angles.plots.values())
    assert angles.minimumSizeHint().height() == angles.strip.sizeHint().height() < PLOT_MIN_HEIGHT / 4
    angles.fold("full")
    qtbot.wait(50)
    assert not angles.strip.isVisible() and all(pw.isVisible() for pw in angles.plots.values())
    assert angles.minimumSizeHint().height() > PLOT_MIN_HEIGHT
    win.labelling.set_mode(False)


def test_the_note_over_the_graphs_is_shortened_not_the_graphs(qtbot, window, study_src):
    """In a short window the convention note takes one short wording (the whole in its tooltip) and the
    graphs keep their height; with room, the whole note shows."""
    from app.widgets.angle_graphs import PLOT_MIN_HEIGHT
    win = open_and_wait(qtbot, window, study_src, frame=40)
    note = win.angles.convention
    win.resize(1280, 720)
    qtbot.wait(100)
    win.labelling.set_mode(True)                         # the graphs at their least height
    qtbot.waitUntil(lambda: win.labelling.dock.isVisible(), timeout=3000)
    qtbot.wait(100)
    assert "wrist ψ" in note.text() and "cannot be measured" in note.text()
    assert "rows of T = segment unit axes" in note.toolTip() and "rows of T" not in note.text()
    assert min(_shown_rect(pw).height() for pw in win.angles.plots.values()) >= PLOT_MIN_HEIGHT
    win.labelling.set_mode(False)
    win.resize(1600, 1000)
    c = win.centre_splitter
    c.setSizes([sum(c.sizes()) - 480, 480])              # the graphs given room
    qtbot.wait(100)
    assert "rows of T = segment unit axes" in note.text() and _label_whole(note)


def _sticks(qtbot, width, height, aspects):
    from app.widgets.plots import StickViews
    from app.workbench.state import WorkbenchState
    st = WorkbenchState()
    sv = StickViews(st)
    qtbot.addWidget(sv)
    sv.resize(width, height)
    sv.show()
    for box, a in zip(sv.boxes, aspects):
        box.set_aspect(a)
    qtbot.wait(50)
    return sv


def test_the_planes_stand_as_they_are_drawn_larger(qtbot):
    """Planes about as high as wide are stacked in a narrow tall column (2 x 2 would leave each a tall thin
    cell); planes 2.5 times higher than wide stand 2 x 2 there; a column too narrow for two planes' titles
    side by side stacks them; every plot inside its cell."""
    square = _sticks(qtbot, 340, 900, (1.0, 1.0, 1.0))
    assert square.arrangement == "column"
    tall = _sticks(qtbot, 340, 900, (2.5, 2.5, 2.5))
    assert tall.arrangement == "grid"
    for box in tall.boxes:                              # the planes turned square: now stacked
        box.set_aspect(1.0)
    qtbot.wait(50)
    assert tall.arrangement == "column"
    narrow = _sticks(qtbot, 277, 900, (2.5, 2.5, 2.5))      # 2 x 2 cells narrower than a plane's title
    assert narrow.arrangement == "column"
    for sv in (square, tall, narrow):
        for box in sv.boxes:
            g = box.plot.geometry()
            assert g.left() >= 0 and g.right() < box.width() and g.top() >= 0 and g.bottom() < box.height()
            assert box.plot.plotItem.geometry().width() <= box.plot.width() + 0.5


def _takes():
    """The arm of generalisation takes drawn from their parameter ranges (fixed seeds and fresh ones), each
    with the demo's calibration frame."""
    from app.core.synthetic.arm import markers_from_angles
    from app.core.synthetic.demo import control_points
    from app.core.synthetic.generalisation import FIXED_SEEDS, draw_params, make_motion, make_subject
    _names, frame = control_points()
    draws = [(v, FIXED_SEEDS[v]) for v in ("baseline", "small_subject", "large_subject", "combing", "wide_up")]
    draws += [("baseline", s) for s in (101, 202, 303)]
    for variant, seed in draws:
        rng = np.random.default_rng(seed)
        p = draw_params(variant, rng)
        subject = make_subject(p)
        yield f"{variant}/{seed}", markers_from_angles(subject, make_motion(p, subject, 0, rng)), frame


@pytest.mark.qt_log_ignore("QOpenGLWidget is not supported on this platform", extend=True)
@pytest.mark.parametrize("size", [(174, 540), (180, 640), (226, 140), (271, 160), (368, 220), (600, 800)])
def test_the_3d_numbers_and_names_keep_clear_of_the_data(qtbot, size):
    """In the 3-D view beside the videos while labelling (about 180 px wide), in a stacked cell and in a large
    pane, turned as a trial opens and turned by the operator: no number is drawn over a marker, the stick's
    trace or a control point (as GLTextItem paints it: left end of its base line at the projected point),
    and a view at least 160 px each way as a trial opens keeps at least one number; the axis names, at or beside their axes' ends,
    are clear of the data in all but a few of the views (in a small pane the scene may fill every place
    beside an axis's end)."""
    import pyqtgraph.opengl as gl
    from PySide6.QtGui import QFont
    from app.widgets.view3d import AZIMUTH_DEG, ELEVATION_DEG, TICK_FONT_PT, grid_extent, scene_box, scene_points
    from app.widgets.view3d_labels import MARKER_PX, axis_labels, frame_view, project, project_points, text_box
    w, h = size
    font = QFont()
    font.setPointSize(TICK_FONT_PT)
    fm = QFontMetricsF(font)
    names, names_over = 0, []
    for name, P, frame in _takes():
        data = scene_points(P, frame)
        extent = grid_extent(scene_box(P, frame))
        for elevation, azimuth in ((ELEVATION_DEG, AZIMUTH_DEG), (30.0, -100.0), (15.0, 20.0)):
            view = gl.GLViewWidget()
            view.resize(w, h)
            view.setCameraPosition(distance=2000, elevation=elevation, azimuth=azimuth)
            frame_view(view, extent)
            labels = axis_labels(view, extent, text_box(font), data=data)
            dots = project_points(view, data)
            dots = dots[np.isfinite(dots).all(axis=1)]
            where = (name, size, elevation, azimuth)
            numbers = 0
            for k, text, xyz in labels:
                x, y = project(view, xyz)
                r = fm.tightBoundingRect(text).translated(x, y)
                over = ((dots[:, 0] > r.left() - MARKER_PX / 2) & (dots[:, 0] < r.right() + MARKER_PX / 2)
                        & (dots[:, 1] > r.top() - MARKER_PX / 2) & (dots[:, 1] < r.bottom() + MARKER_PX / 2))
                if text.endswith("(mm)"):
                    names += 1
                    if over.any():
                        names_over.append((where, text))
                    continue
                assert not over.any(), (where, f"{'XYZ'[k]} {text}", dots[over][:3].round(1).tolist())
                numbers += 1
            if (elevation, azimuth) == (ELEVATION_DEG, AZIMUTH_DEG) and min(size) >= 160:
                assert numbers >= 1, where
    print(f"{size}: {len(names_over)} of {names} axis names over the data")
    assert len(names_over) <= 0.1 * names, names_over
