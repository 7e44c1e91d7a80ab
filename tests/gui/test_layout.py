"""One time axis for the scrubber, the quality strip and the angle graphs (View ▸ Time axis,
kept in the settings); the quality strip says what it shows."""
from __future__ import annotations

import pytest

from app.workbench.time_axis import TimeAxis
from tests.gui.conftest import open_and_wait


def test_time_axis_maps_frames_and_seconds_both_ways():
    ax = TimeAxis("seconds", sync_frame=10, fps=30.0)
    assert ax.x(40) == pytest.approx(1.0) and ax.frame_at(1.0) == 40 and ax.frame_at(-0.2) == 4
    assert "from sync" in ax.label and ax.text(40).startswith("t = +1.000 s from sync")
    fr = TimeAxis("frames", sync_frame=10, fps=30.0)
    assert fr.x(40) == 40 and fr.frame_at(39.6) == 40 and fr.text(40).startswith("frame 40")


def test_one_switch_moves_every_view_and_is_remembered(qtbot, window, study_src, settings):
    win = open_and_wait(qtbot, window, study_src, frame=40)
    tl = win.state.timeline
    g, q = win.angles, win.quality
    assert win.time_axis.mode == "frames"
    assert g.cursors["elbow"].value() == pytest.approx(40) and q.cursor.value() == pytest.approx(40)
    assert g.plots["elbow"].plotItem.getAxis("bottom").labelText == "frame (camera 1)"
    win.time_axis_actions["seconds"].trigger()
    t = (40 - tl.sync_frame) / tl.fps
    assert g.cursors["elbow"].value() == pytest.approx(t) and q.cursor.value() == pytest.approx(t)
    assert win.scrubber.frame_label.text().startswith(f"t = {t:+.3f} s from sync")
    assert "from sync" in g.plots["wrist"].plotItem.getAxis("bottom").labelText
    x0, x1 = q.plot.plotItem.vb.viewRange()[0]
    assert x0 == pytest.approx((tl.first - tl.sync_frame - 0.5) / tl.fps)
    assert settings.value("view/time_axis") == "seconds"
    # the quality strip's legend names its marks and the unit
    assert "px = image pixels" in q.title.text() and "gap" in q.title.text() and "ambiguous" in q.title.text()


def test_fill_a_gap_defaults_to_the_gap_at_hand(qtbot):
    """The panel points "Fill a gap" at the marker missing in the shown sample and its run."""
    import numpy as np

    from app.core.ident import labels as L
    from app.core.ident.track import track
    from app.core.ident.track_types import PointStatus, TrackSettings
    from app.widgets.labelling_panel import QtLabellingView
    from app.workbench import commands as C
    from tests.gui.test_labelling import scene  # the labelling tests' moving points
    P, dets = scene()
    res = track(dets, P[:2], TrackSettings())
    res.status[:] = PointStatus.TRACKED
    F = len(res.frames)
    a, b = F // 3, F // 3 + 4
    res.status[a:b + 1, 5] = PointStatus.MISSING                       # marker 6 missing for five samples
    res.uv[a:b + 1, 5] = np.nan
    store = C.LabelStore([L.LabelState.of(res)], [dets])
    tr = store.labels(0).track
    view = QtLabellingView(store, camera=0)
    qtbot.addWidget(view)
    view.show_frame(int(tr.frames[a + 2]))
    p = view.panel
    assert p.gap_marker.currentIndex() == 5
    assert (p.gap_from.value(), p.gap_to.value()) == (int(tr.frames[a - 1]), int(tr.frames[b + 1]))


def _hidden_toolbar_actions(bar) -> list[str]:
    """Texts of the tool bar's actions pushed behind its "»" extension (not shown)."""
    return [a.text() for a in bar.actions() if a.isVisible() and bar.widgetForAction(a) is not None
            and not bar.widgetForAction(a).isVisible()]


def test_window_texts_fit_and_labelling_gives_the_videos_room(qtbot, window, study_src):
    win = open_and_wait(qtbot, window, study_src, frame=40)
    window.resize(1600, 960)
    qtbot.wait(50)
    # the scrubber's texts and the view headers are whole (were "camera 1: 87 ·…", "st…")
    labels = [win.scrubber.frame_label, win.scrubber.marks_label, *win.scrubber.cam_labels,
              *[v.header for v in win.views]]
    assert all(lab.fits() for lab in labels), [lab.text() for lab in labels if not lab.fits()]
    # the stick planes' titles are not clipped
    for pw in win.sticks.plots:
        title = pw.plotItem.titleLabel
        assert title.item.boundingRect().width() <= pw.width(), title.text
    normal_scale = 1.0 / win.views[0].vb.viewPixelSize()[0]
    win.labelling.set_mode(True)
    qtbot.waitUntil(lambda: win.labelling.dock.isVisible(), timeout=3000)
    qtbot.wait(100)
    assert not _hidden_toolbar_actions(win.overlay_bar)             # nothing hidden behind "»"
    assert all(lab.fits() for lab in labels), [lab.text() for lab in labels if not lab.fits()]
    scale = 1.0 / win.views[0].vb.viewPixelSize()[0]
    assert scale >= 0.75 and scale > normal_scale                  # 640 x 480 drawn near full size
    assert win.sticks.view3d.isVisible() and win.sticks.view3d.width() >= 150   # the 3-D view stays, alone
    assert not any(b.isVisible() for b in win.sticks.boxes)
    win.labelling.set_mode(False)
    qtbot.wait(50)
    assert all(b.isVisible() for b in win.sticks.boxes) and win.sticks.width() > 300   # and back


def _graph_heights(win) -> list[int]:
    return [pw.height() for pw in win.angles.plots.values()]


def test_graphs_keep_a_usable_height_in_every_mode_and_the_3d_view_enlarges(qtbot, window, study_src, settings):
    """Normal, labelling, a large 3-D view, labelling with a large 3-D view, the splitter dragged to its
    end: the angle graphs never shrink below PLOT_MIN_HEIGHT; the large 3-D view takes half the page."""
    from app.widgets.angle_graphs import PLOT_MIN_HEIGHT
    win = open_and_wait(qtbot, window, study_src, frame=40)
    window.resize(1600, 960)
    qtbot.wait(50)
    small = win.sticks.view3d.size()
    assert min(_graph_heights(win)) >= PLOT_MIN_HEIGHT
    win.large_3d_action.trigger()                                   # View ▸ Large 3-D view
    qtbot.wait(50)
    assert win.sticks.large_3d and win.sticks.view3d.enlarge.isChecked()
    big = win.sticks.view3d.size()
    # (the small one's cell is 2 x 2 or stacked, as the planes are drawn larger: compare areas)
    assert big.width() > small.width() and big.height() > small.height()
    assert big.width() * big.height() >= 4 * small.width() * small.height()
    assert big.width() >= 0.45 * win.trial_page.width()
    assert not any(b.isVisible() for b in win.sticks.boxes) and min(_graph_heights(win)) >= PLOT_MIN_HEIGHT
    win.labelling.set_mode(True)
    qtbot.waitUntil(lambda: win.labelling.dock.isVisible(), timeout=3000)
    qtbot.wait(50)
    assert win.sticks.view3d.width() >= 0.45 * win.trial_page.width()      # still large while labelling
    assert min(_graph_heights(win)) >= PLOT_MIN_HEIGHT
    win.sticks.view3d.enlarge.click()                               # back to the small one, still labelling
    qtbot.wait(50)
    assert not win.large_3d_action.isChecked() and 150 <= win.sticks.view3d.width() < 300
    assert min(_graph_heights(win)) >= PLOT_MIN_HEIGHT
    win.labelling.set_mode(False)
    qtbot.wait(50)
    assert win.sticks.view3d.size() == small and all(b.isVisible() for b in win.sticks.boxes)
    # dragging the splitter to the bottom leaves the graphs their height, and the sizes are kept
    c = win.centre_splitter
    c.moveSplitter(sum(c.sizes()), 1)
    c.splitterMoved.emit(sum(c.sizes()), 1)
    qtbot.wait(50)
    assert min(_graph_heights(win)) >= PLOT_MIN_HEIGHT
    assert settings.value("layout/centre_splitter") is not None
