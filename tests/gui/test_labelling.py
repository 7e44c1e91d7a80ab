"""Labelling overlay and undoable label commands (pytest-qt, offscreen)."""
import numpy as np
import pyqtgraph as pg
import pytest
from PySide6.QtCore import Qt
from PySide6.QtGui import QUndoStack
from PySide6.QtTest import QTest

from app.core.ident import labels as L
from app.core.ident.track import track
from app.core.ident.track_types import PointStatus, TrackSettings
from app.workbench import commands as C

pytestmark = pytest.mark.gui
F, M = 30, 7


def scene(seed=0):
    """Truth (F, M, 2) of 7 points moving smoothly and well apart; shuffled detections per sample."""
    rng = np.random.default_rng(seed)
    t = np.arange(F, dtype=float)
    base = np.array([[120, 90], [220, 110], [300, 200], [380, 260], [450, 330], [500, 300], [560, 380]], float)
    P = base[None] + np.stack([1.5 * t, -0.8 * t], axis=1)[:, None, :] * rng.uniform(0.5, 1.0, (M, 1))[None]
    P += 4 * np.sin(0.2 * t)[:, None, None]
    dets = [P[f][rng.permutation(M)] for f in range(F)]
    return P, dets


def snapshot(store, cam=0):
    return store.labels(cam).copy()


def same(a: L.LabelState, b: L.LabelState) -> bool:
    return all(np.array_equal(getattr(a.track, k), getattr(b.track, k), equal_nan=True)
               for k in ("uv", "status", "confidence", "predicted", "det_index", "frames")) \
        and np.array_equal(a.hidden, b.hidden)


@pytest.fixture
def tracked():
    P, dets = scene()
    res = track(dets, P[:2], TrackSettings())
    assert np.allclose(res.uv, P)
    store = C.LabelStore([L.LabelState.of(res)], [dets])
    return P, dets, store


@pytest.fixture
def view(qtbot, tracked):
    from app.widgets.labelling_panel import QtLabellingView
    P, dets, store = tracked
    img = np.full((480, 640), 20, np.uint8)
    w = QtLabellingView(store, 0, QUndoStack(), frame_image=lambda f: img)
    qtbot.addWidget(w)
    w.resize(900, 600)
    w.show()
    qtbot.waitExposed(w)
    return w


def check_undo_redo(stack, store, make):
    before = snapshot(store)
    n = stack.count()
    stack.push(make())
    assert stack.count() == n + 1
    after = snapshot(store)
    assert not same(before, after)
    stack.undo()
    assert same(snapshot(store), before)
    stack.redo()
    assert same(snapshot(store), after)
    return before, after


# --------------------------------------------------------------------------- commands, headless
def test_every_label_command_undoes_and_redoes_exactly(qapp, tracked):
    P, dets, store = tracked
    stack = QUndoStack()
    check_undo_redo(stack, store, lambda: C.LabelMarker(store, 0, 4, 2, (10.25, 11.5)))
    check_undo_redo(stack, store, lambda: C.MoveMarker(store, 0, 5, 3, (99.0, 98.0)))
    check_undo_redo(stack, store, lambda: C.DeleteMarker(store, 0, 6, 1))
    check_undo_redo(stack, store, lambda: C.SwapLabels(store, 0, 7, 0, 6))
    check_undo_redo(stack, store, lambda: C.HideMarker(store, 0, 8, 5))
    check_undo_redo(stack, store, lambda: C.Retrack(store, 0, 4, +1))
    check_undo_redo(stack, store, lambda: C.Retrack(store, 0, 20, -1))
    for i in range(12, 15):
        stack.push(C.DeleteMarker(store, 0, i, 4))
    _, after = check_undo_redo(stack, store, lambda: C.FillGap(store, 0, 4, 10, 20, "cubic"))
    assert (after.track.status[12:15, 4] == PointStatus.FILLED).all()
    # unwinding the whole stack gives back the tracked data exactly
    while stack.canUndo():
        stack.undo()
    assert np.array_equal(store.labels(0).track.uv, P)


def test_fill_gap_over_the_maximum_is_refused_and_not_pushed(qapp, tracked):
    _, _, store = tracked
    stack = QUndoStack()
    for i in range(5, 17):
        stack.push(C.DeleteMarker(store, 0, i, 2))
    n = stack.count()
    with pytest.raises(Exception, match="12 samples.*maximum of 10"):
        C.FillGap(store, 0, 2, 0, F, "linear", 10)
    assert stack.count() == n
    stack.push(C.FillGap(store, 0, 2, 0, F, "linear", 12))
    assert stack.count() == n + 1


def test_noop_command_leaves_the_stack(qapp, tracked):
    _, _, store = tracked
    stack = QUndoStack()
    p = store.labels(0).track.uv[3, 3].copy()
    stack.push(C.MoveMarker(store, 0, 3, 3, (p[0] + 1, p[1])))
    stack.push(C.MoveMarker(store, 0, 3, 3, (p[0] + 1, p[1])))      # moves nowhere
    assert stack.count() == 1


def test_live_drag_steps_merge_into_one(qapp, tracked):
    _, _, store = tracked
    stack = QUndoStack()
    before = snapshot(store)
    for k in range(6):
        stack.push(C.MoveMarker(store, 0, 3, 3, (200 + k, 100), drag_id=7))
    assert stack.count() == 1 and np.array_equal(store.labels(0).track.uv[3, 3], [205, 100])
    stack.undo()
    assert same(snapshot(store), before)


def test_swap_then_retrack_forward_restores_identities(qapp, tracked):
    P, dets, store = tracked
    k = 12
    bad = store.labels(0).track.copy()
    bad.uv[k:, [1, 4]] = bad.uv[k:, [4, 1]]            # the tracker swapped 2 and 5 from sample k on
    store.set_labels(0, L.LabelState.of(bad))
    stack = QUndoStack()
    stack.push(C.SwapLabels(store, 0, k, 1, 4))
    assert np.array_equal(store.labels(0).track.uv[k], P[k])
    assert not np.allclose(store.labels(0).track.uv[k + 1:], P[k + 1:])
    stack.push(C.Retrack(store, 0, k, +1))
    assert np.allclose(store.labels(0).track.uv[k:], P[k:])
    assert stack.count() == 2
    stack.undo()
    assert np.array_equal(store.labels(0).track.uv[k + 1:, 1], P[k + 1:, 4])


# --------------------------------------------------------------------------- the overlay
def test_guided_seed_labelling_then_retrack(qtbot):
    from app.widgets.labelling_panel import QtLabellingView
    P, dets = scene()
    store = C.LabelStore([L.empty_labels(np.arange(F))], [dets])
    w = QtLabellingView(store, 0)
    qtbot.addWidget(w)
    ov = w.overlay
    assert "frame 0: click marker 1" in ov.guidance()
    ov.set_current_marker(3)                           # any order: the guide follows what is missing
    ov.click(*(P[0, 3] + 2))                           # a rough click snaps to the centroid
    assert np.array_equal(store.labels(0).track.uv[0, 3], P[0, 3])
    assert ov.current_marker == 0 and "marker 1" in w.panel.guide.text()
    for m in range(M):
        if m != 3:
            assert ov.current_marker == m
            ov.click(*(P[0, m] - 1.5))
    assert "go to frame 1" in ov.guidance()
    w.show_frame(1)
    for m in range(M):
        assert ov.current_marker == m
        ov.click(*P[1, m])
    assert "Seeds complete" in ov.guidance()
    assert (store.labels(0).track.status[:2] == PointStatus.SEEDED).all()
    ov.retrack(+1)
    assert np.allclose(store.labels(0).track.uv, P)
    assert w.stack.count() == 2 * M + 1
    ov.click(300, 460)                                 # nothing there
    assert "no detected marker" in w.panel.msg.text()


def test_drag_is_one_undo_step_and_snaps(view, tracked):
    P, dets, store = tracked
    ov, stack = view.overlay, view.stack
    view.show_frame(5)
    before = snapshot(store)
    ov.begin_drag(2)
    for k in range(10):
        ov.drag_to(P[5, 2, 0] + 3 * k, P[5, 2, 1])
    assert same(snapshot(store), before)               # preview only
    # released 3 px from marker 4's centroid: snaps to it (a wrong label, but a snap)
    ov.finish_drag(P[5, 3, 0] + 3, P[5, 3, 1])
    assert stack.count() == 1
    assert np.array_equal(store.labels(0).track.uv[5, 2], P[5, 3])
    assert np.isnan(store.labels(0).track.uv[5, 3]).all()    # a blob has one number
    stack.undo()
    assert same(snapshot(store), before)
    ov.begin_drag(2)
    ov.finish_drag(P[5, 3, 0] + 3, P[5, 3, 1], free=True)
    assert np.array_equal(store.labels(0).track.uv[5, 2], P[5, 3] + [3, 0])


def test_real_mouse_drag_on_the_view(view, tracked, qtbot):
    P, dets, store = tracked
    ov = view.overlay
    view.show_frame(3)
    vb, gv = view.viewbox, view.glw
    qtbot.wait(50)

    def widget_pt(uv):
        sp = vb.mapViewToScene(pg.Point(*uv))
        return gv.mapFromScene(sp)

    a = widget_pt(P[3, 0])
    b = widget_pt(P[3, 0] + [40, 25])
    vp = gv.viewport()
    QTest.mousePress(vp, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, a)
    for k in range(1, 11):
        QTest.mouseMove(vp, a + (b - a) * (k / 10.0))
        qtbot.wait(5)
    QTest.mouseRelease(vp, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.AltModifier, b)
    assert view.stack.count() == 1, "one finished drag = one command"
    got = store.labels(0).track.uv[3, 0]
    assert np.hypot(*(got - (P[3, 0] + [40, 25]))) < 3     # placed freely (Alt), within a pixel or so
    assert store.labels(0).track.status[3, 0] == PointStatus.EDITED
    QTest.mouseClick(vp, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, widget_pt(P[3, 1]))
    assert ov.selected == 1                                 # a real click on a marker selects it
    view.stack.push(C.DeleteMarker(store, 0, 3, 1))
    ov.set_current_marker(1)
    QTest.mouseClick(vp, Qt.MouseButton.LeftButton, Qt.KeyboardModifier.NoModifier, widget_pt(P[3, 1] + 4))
    assert np.array_equal(store.labels(0).track.uv[3, 1], P[3, 1])   # a real click near a blob labels it


def test_keys_delete_hide_swap_and_clean_flag(view, tracked, qtbot):
    P, dets, store = tracked
    ov, stack = view.overlay, view.stack
    view.show_frame(8)
    stack.setClean()
    with qtbot.waitSignal(ov.cleanChanged) as sig:
        ov.click(*P[8, 4])                              # select marker 5
        assert ov.selected == 4 and ov.current_marker == 4
        QTest.keyClick(view, Qt.Key.Key_Delete)
    assert sig.args == [False]
    assert np.isnan(store.labels(0).track.uv[8, 4]).all()
    QTest.keyClick(view, Qt.Key.Key_3)
    assert ov.current_marker == 2
    QTest.keyClick(view, Qt.Key.Key_H)
    assert store.labels(0).hidden[8, 2]
    assert view.panel.summary.text() == "frame 8: hidden 3 · missing 5"
    ov.click(*P[8, 0])
    QTest.keyClick(view, Qt.Key.Key_S)
    ov.click(*P[8, 6])
    assert np.array_equal(store.labels(0).track.uv[8, 0], P[8, 6])
    assert stack.count() == 3
    while stack.canUndo():
        stack.undo()
    assert stack.isClean()


def test_panel_gap_fill_refusal_and_hollow_drawing(view, tracked):
    P, dets, store = tracked
    ov, stack, panel = view.overlay, view.stack, view.panel
    for i in range(5, 20):
        stack.push(C.DeleteMarker(store, 0, i, 6))
    panel.gap_marker.setCurrentIndex(6)
    panel.gap_from.setValue(0)
    panel.gap_to.setValue(29)
    panel._fill()
    assert "15 samples" in panel.msg.text() and "maximum of 10" in panel.msg.text()
    panel.gap_max.setValue(15)
    panel.gap_method.setCurrentText("linear")
    panel._fill()
    assert "Fill gap" in panel.msg.text()
    assert (store.labels(0).track.status[5:20, 6] == PointStatus.FILLED).all()
    view.show_frame(10)
    spots = {int(s.data()): s for s in ov._markers.points()}
    assert spots[6].brush().color().alpha() == 0      # hollow, and dashed: a filled gap
    assert spots[6].pen().style() == Qt.PenStyle.DashLine
    assert spots[0].brush().color().alpha() == 0      # every marker a ring (the blob shows through)
    assert spots[0].pen().style() == Qt.PenStyle.SolidLine
