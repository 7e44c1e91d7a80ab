"""Marker labelling and correction on one camera's view (SPEC §5).

:class:`QtLabellingOverlay` is a controller that draws into a pyqtgraph
``ViewBox`` it is given (the host's video view) and turns gestures into the
undoable commands of :mod:`app.workbench.commands`, pushed on a
``QUndoStack`` it is given:

=======================  ==============================================
gesture                  command
=======================  ==============================================
keys 1-7                 choose the marker number to place
click near a blob        label it with the chosen number (LabelMarker)
Alt/Shift + click        place the chosen number there, no blob needed
click a marker           select it
drag a marker            move it, snapped to the nearest detected centroid
                         (Alt/Shift: placed freely) - one MoveMarker on release
Delete                   delete the selected marker here (DeleteMarker)
H                        mark the chosen marker hidden here (HideMarker)
S, then click a marker   swap its label with the selected one (SwapLabels)
Ctrl+R / Ctrl+Shift+R    re-track forward / backward from here (Retrack)
=======================  ==============================================

An automatic proposal (:attr:`QtLabellingOverlay.proposal`, the window's Identify) is drawn as
dotted rings with ``N auto`` beside them where it differs from the labels; the markers the search
could not tell apart get a wide orange ring and ``N ?``.  The frame's summary lists the labels
found automatically (``auto``) beside the operator's.

Gap filling (FillGap) is asked for in :class:`~app.widgets.labelling_panel.QtLabellingPanel`.
Points are rings (the blob under them stays visible) drawn by status: tracked =
a ring, seeded/edited = a thicker ring, filled by interpolation = a dashed ring;
the selected marker is larger with a white rim; the numbers sit on dark boxes,
placed clear of each other and of the rings.  Coordinates are pixels with the centre of the top-left pixel
at (0, 0) (the engine's convention): an ImageItem showing the frame must sit
at (-0.5, -0.5).

:class:`~app.widgets.labelling_panel.QtLabellingView` is a self-contained view
(ViewBox + ImageItem + overlay + panel) for use without the main window.
"""
from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QObject, QRectF, Qt, Signal
from PySide6.QtGui import QAction, QKeySequence, QUndoStack

from app.core.errors import ArmcapError
from app.core.ident import labels as L
from app.core.ident.gapfill import DEFAULT_MAX_GAP
from app.core.ident.track_types import PointStatus
from app.workbench import commands as C
from app.workbench.label_placement import place_labels
from app.workbench.overlays import LABEL_BOX_RGBA, MARKER_COLOURS  # one palette for every view

SNAP_PX = 15.0
UNSURE_COLOUR = "#ff8c00"      # the ring around a proposed marker the search is not sure of


def marker_colour(m: int) -> str:
    return MARKER_COLOURS[m % len(MARKER_COLOURS)]


def _free_modifier(mods) -> bool:
    return bool(mods & (Qt.KeyboardModifier.AltModifier | Qt.KeyboardModifier.ShiftModifier))


class _ClickCatcher(pg.GraphicsObject):
    """Invisible item over the whole view that reports left clicks (drags pass to the ViewBox: panning)."""

    def __init__(self, overlay: "QtLabellingOverlay"):
        super().__init__()
        self._overlay = overlay
        self.setFlag(self.GraphicsItemFlag.ItemHasNoContents)

    def boundingRect(self):
        return QRectF(-1e6, -1e6, 2e6, 2e6)

    def paint(self, *args):
        pass

    def mouseClickEvent(self, ev):
        if ev.button() != Qt.MouseButton.LeftButton:
            ev.ignore()
            return
        ev.accept()
        p = ev.pos()
        self._overlay.click(p.x(), p.y(), free=_free_modifier(ev.modifiers()))


class _PassiveScatter(pg.ScatterPlotItem):
    """Drawn only: clicks go through to the click catcher below."""

    def mouseClickEvent(self, ev):
        ev.ignore()


class _MarkerScatter(pg.ScatterPlotItem):
    """The labelled markers; a left drag on one moves it."""

    def __init__(self, overlay: "QtLabellingOverlay"):
        super().__init__(pxMode=True)
        self._overlay = overlay

    def mouseClickEvent(self, ev):
        if ev.button() != Qt.MouseButton.LeftButton:
            ev.ignore()
            return
        pts = self.pointsAt(ev.pos())
        if len(pts) == 0:
            ev.ignore()
            return
        ev.accept()
        self._overlay.click_marker(int(pts[0].data()))

    def mouseDragEvent(self, ev):
        if ev.button() != Qt.MouseButton.LeftButton:
            ev.ignore()
            return
        if ev.isStart():
            pts = self.pointsAt(ev.buttonDownPos())
            if len(pts) == 0:
                ev.ignore()
                return
            self._overlay.begin_drag(int(pts[0].data()))
        if self._overlay.dragging is None:
            ev.ignore()
            return
        ev.accept()
        p = ev.pos()
        if ev.isFinish():
            self._overlay.finish_drag(p.x(), p.y(), free=_free_modifier(ev.modifiers()))
        else:
            self._overlay.drag_to(p.x(), p.y())


class QtLabellingOverlay(QObject):
    """Labels of camera ``camera`` drawn in ``viewbox``; gestures -> commands on ``stack``.

    Signals: ``guidanceChanged(str)`` - what to do next (guided first
    labelling of the seed samples); ``summaryChanged(str)`` - this frame's
    hidden / missing / filled / operator-placed markers; ``message(str)`` - a refusal or a hint;
    ``selectionChanged(int)`` (-1 = none); ``currentMarkerChanged(int)``;
    ``cleanChanged(bool)`` - the stack's clean state (no unsaved changes);
    ``activated()`` - the operator clicked or dragged in this view.

    ``prepare_retrack(sample, direction, go)``, when set, is called instead of
    pushing a Retrack at once: a host that must first detect the markers of
    the samples to re-track calls ``go()`` when they are ready.
    """

    guidanceChanged = Signal(str)
    summaryChanged = Signal(str)
    message = Signal(str)
    selectionChanged = Signal(int)
    currentMarkerChanged = Signal(int)
    cleanChanged = Signal(bool)
    activated = Signal()

    def __init__(self, viewbox: pg.ViewBox, store: C.LabelStore, camera: int, stack: QUndoStack,
                 snap_px: float = SNAP_PX, parent=None):
        super().__init__(parent)
        self.viewbox, self.store, self.camera, self.stack = viewbox, store, camera, stack
        self.snap_px = float(snap_px)
        self.sample: int | None = 0 if store.labels(camera).n_samples else None
        self.current_marker = 0
        self.selected: int | None = None
        self.dragging: int | None = None
        self._drag_pos = None
        self.swap_pending = False
        self.guided = True
        self._catcher = _ClickCatcher(self)
        self._dets = _PassiveScatter(pxMode=True, symbol="+", size=9, pen=pg.mkPen("#bbbbbb", width=1),
                                        brush=None)
        self._markers = _MarkerScatter(self)
        self._proposed = _PassiveScatter(pxMode=True)
        self._texts = [pg.TextItem(str(m + 1), color=marker_colour(m), anchor=(0, 0),
                                   fill=pg.mkBrush(*LABEL_BOX_RGBA))
                       for m in range(store.labels(camera).n_markers)]
        self._ptexts = [pg.TextItem(f"{m + 1} auto", color=marker_colour(m), anchor=(0, 1),
                                    fill=pg.mkBrush(*LABEL_BOX_RGBA))
                        for m in range(store.labels(camera).n_markers)]
        self.proposal = None                 # an automatic proposal (app.workbench.auto_labels.Proposal)
        self.auto_mask = None                # () -> (F, M) bool: labels found automatically
        for z, item in ((5, self._catcher), (6, self._dets), (7, self._proposed), (8, self._markers)):
            item.setZValue(z)
            viewbox.addItem(item, ignoreBounds=True)
        for t in self._texts + self._ptexts:
            t.setZValue(9)
            viewbox.addItem(t, ignoreBounds=True)
        store.changed.connect(self._on_store_changed)
        stack.cleanChanged.connect(self.cleanChanged)
        viewbox.sigRangeChanged.connect(self._zoomed)            # numbers re-placed at the new scale
        self.prepare_retrack = None
        self.avoid_lines = None              # () -> polylines (K, 2) px the numbers must not cross (the stick)
        self.actions = self._make_actions()
        self.refresh()

    def detach(self) -> None:
        """Take the overlay's items out of the view and stop following the store (the view lives on)."""
        self.cancel_drag()
        for it in (self._catcher, self._dets, self._proposed, self._markers, *self._texts, *self._ptexts):
            if it.scene() is not None:
                self.viewbox.removeItem(it)
        for sig, slot in ((self.store.changed, self._on_store_changed), (self.stack.cleanChanged, self.cleanChanged),
                          (self.viewbox.sigRangeChanged, self._zoomed)):
            try:
                sig.disconnect(slot)
            except (RuntimeError, TypeError):
                pass

    # ------------------------------------------------------------------ state
    @property
    def state(self) -> L.LabelState:
        return self.store.labels(self.camera)

    def detections(self) -> np.ndarray:
        if self.sample is None:
            return np.zeros((0, 2))
        return np.asarray(self.store.detections(self.camera)[self.sample], float).reshape(-1, 2)

    def set_sample(self, i: int | None) -> None:
        self.sample = i if i is None or 0 <= i < self.state.n_samples else None
        self.cancel_drag()
        self.select(None)
        self.swap_pending = False
        self.refresh()
        self.advance_guided()

    def set_frame(self, frame: int) -> None:
        """Show camera frame ``frame`` (its own index); frames that are not samples show no labels."""
        self.set_sample(self.state.sample_of(int(frame)))

    def set_current_marker(self, m: int) -> None:
        if 0 <= m < self.state.n_markers and m != self.current_marker:
            self.current_marker = m
            self.currentMarkerChanged.emit(m)
        self._update_guidance()

    def select(self, m: int | None) -> None:
        if m != self.selected:
            self.selected = m
            self.selectionChanged.emit(-1 if m is None else m)
            self._draw()

    # ------------------------------------------------------------------ gestures
    def push(self, make) -> bool:
        """Build a command (``make()``) and push it; an ArmcapError becomes a ``message``."""
        try:
            cmd = make()
        except ArmcapError as err:
            self.message.emit(str(err))
            return False
        self.stack.push(cmd)
        return True

    def click(self, u: float, v: float, free: bool = False) -> None:
        """A click at ``(u, v)`` px: on a marker selects it (or completes a swap),
        near a blob labels it with the current number, anywhere with ``free`` places it."""
        self.activated.emit()
        if self.sample is None:
            self.message.emit("this frame is not one of the tracked samples")
            return
        m = L.marker_at(self.state, self.sample, (u, v), self.snap_px / 2)
        if m is not None and not free:
            self.click_marker(m)
            return
        if free:
            uv, j = (u, v), -1
        else:
            j, uv = L.snap((u, v), self.detections(), self.snap_px)
            if j is None:
                self.message.emit("no detected marker here; Alt/Shift+click places a marker freely")
                return
        target = self.current_marker
        if self.push(lambda: C.LabelMarker(self.store, self.camera, self.sample, target, uv, j)):
            self.select(target)
            self.advance_guided()

    def click_marker(self, m: int) -> None:
        self.activated.emit()
        if self.swap_pending and self.selected is not None:
            self.swap_pending = False
            if m != self.selected:
                self.swap(self.selected, m)
            return
        self.select(m)
        self.set_current_marker(m)

    def begin_drag(self, m: int) -> None:
        self.activated.emit()
        self.dragging = m
        self._drag_pos = self.state.track.uv[self.sample, m].copy() if self.sample is not None else None
        self.select(m)

    def drag_to(self, u: float, v: float) -> None:
        """Preview only: the data changes once, at :meth:`finish_drag`."""
        if self.dragging is None:
            return
        self._drag_pos = np.array([u, v], float)
        self._draw()

    def finish_drag(self, u: float, v: float, free: bool = False) -> None:
        m, self.dragging = self.dragging, None
        if m is None or self.sample is None:
            return
        j, uv = (-1, (u, v))
        if not free:
            jj, snapped = L.snap((u, v), self.detections(), self.snap_px)
            if jj is not None:
                j, uv = jj, snapped
        self._drag_pos = None
        if not self.push(lambda: C.MoveMarker(self.store, self.camera, self.sample, m, uv, j)):
            self._draw()

    def cancel_drag(self) -> None:
        if self.dragging is not None:
            self.dragging, self._drag_pos = None, None
            self._draw()

    def delete_selected(self) -> None:
        if self.sample is None or self.selected is None:
            self.message.emit("select a marker to delete (click it)")
            return
        m = self.selected
        if self.push(lambda: C.DeleteMarker(self.store, self.camera, self.sample, m)):
            self.select(None)

    def hide_current(self) -> None:
        if self.sample is None:
            return
        m = self.selected if self.selected is not None else self.current_marker
        hidden = not bool(self.state.hidden[self.sample, m])
        if self.push(lambda: C.HideMarker(self.store, self.camera, self.sample, m, hidden)):
            self.advance_guided()

    def start_swap(self) -> None:
        if self.selected is None:
            self.message.emit("select the first marker of the swap (click it), then S, then click the other")
            return
        self.swap_pending = True
        self.message.emit(f"click the marker to swap with marker {self.selected + 1}")

    def swap(self, a: int, b: int) -> None:
        if self.sample is not None:
            self.push(lambda: C.SwapLabels(self.store, self.camera, self.sample, a, b))

    def retrack(self, direction: int = +1) -> None:
        if self.sample is None:
            self.message.emit("this frame is not one of the tracked samples")
            return
        i = self.sample

        def go():
            return self.push(lambda: C.Retrack(self.store, self.camera, i, direction))
        if self.prepare_retrack is not None:
            self.prepare_retrack(i, direction, go)
        else:
            go()

    def fill_gap(self, marker: int, start: int, stop: int, method: str = "linear",
                 max_gap: int = DEFAULT_MAX_GAP) -> bool:
        """Fill marker ``marker``'s gaps in samples ``start..stop-1``; refusals come as ``message``."""
        ok = self.push(lambda: C.FillGap(self.store, self.camera, marker, start, stop, method, max_gap))
        if ok:
            self.message.emit(self.stack.text(self.stack.index() - 1))
        return ok

    # ------------------------------------------------------------------ guidance
    def advance_guided(self) -> None:
        nxt = L.next_to_label(self.state)
        if self.guided and nxt is not None and nxt[0] == self.sample:
            self.set_current_marker(nxt[1])
        self._update_guidance()

    def guidance(self) -> str:
        nxt = L.next_to_label(self.state)
        frames = self.state.track.frames
        if nxt is None:
            return "Seeds complete (re-track forward with Ctrl+R to track the rest)."
        i, m = nxt
        if self.sample != i:
            return f"Seeds: go to frame {int(frames[i])} and label marker {L.marker_label(m)}."
        return (f"Seeds, frame {int(frames[i])}: click marker {L.marker_label(m)} "
                f"(H if it is hidden here).")

    def frame_summary(self) -> str:
        """This sample's markers that are hidden, missing, filled or placed by the operator."""
        if self.sample is None:
            return "this frame is not one of the tracked samples"
        st, i = self.state, self.sample
        status = st.track.status[i]
        pending, unsure = self.pending()
        auto = self._auto_here()
        placed = np.isin(status, [PointStatus.SEEDED, PointStatus.EDITED])
        groups = (("hidden", st.hidden[i]),
                  ("missing", (status == PointStatus.MISSING) & ~st.hidden[i] & ~pending & ~unsure),
                  ("filled", status == PointStatus.FILLED),
                  ("auto", (placed & auto) | pending),
                  ("operator", placed & ~auto),
                  ("unsure", unsure))
        parts = [f"{name} {', '.join(str(m + 1) for m in np.flatnonzero(mask))}" for name, mask in groups
                 if mask.any()]
        if pending.any():
            parts[[p.split(" ")[0] for p in parts].index("auto")] += " (Enter accepts)"
        return f"frame {int(st.track.frames[i])}: " + (" · ".join(parts) if parts else "all markers tracked")

    # ------------------------------------------------------------------ the automatic proposal
    def set_proposal(self, proposal) -> None:
        """Show an automatic proposal (``at(camera, sample) -> (M, 2) | None`` and ``unsure``, 0-based
        markers), or none."""
        self.proposal = proposal
        self.refresh()

    def pending(self) -> tuple[np.ndarray, np.ndarray]:
        """At the shown sample, (M,) bool each: the proposed markers an Accept would place (the labels
        differ from the proposal there), and the unsure proposed markers the operator has not labelled."""
        M = self.state.n_markers
        pend, unsure = np.zeros(M, bool), np.zeros(M, bool)
        uv = self.proposal.at(self.camera, self.sample) if self.proposal is not None else None
        if uv is None:
            return pend, unsure
        st, i = self.state, self.sample
        for m in range(min(M, len(uv))):
            if not np.isfinite(uv[m]).all() or st.hidden[i, m]:
                continue
            cur = st.track.uv[i, m]
            if m in self.proposal.unsure:
                unsure[m] = not np.isfinite(cur).all()
            else:
                pend[m] = not np.isfinite(cur).all() or np.hypot(*(cur - uv[m])) > L.SAME_BLOB_PX
        return pend, unsure

    def _auto_here(self) -> np.ndarray:
        M = self.state.n_markers
        if self.auto_mask is None or self.sample is None:
            return np.zeros(M, bool)
        mask = self.auto_mask()
        return np.zeros(M, bool) if mask is None else np.asarray(mask[self.sample], bool)

    def _draw_proposal(self) -> list:
        """The proposal's rings and numbers at the shown sample; the (marker, uv) of the numbers shown."""
        for t in self._ptexts:
            t.setVisible(False)
        pend, unsure = self.pending() if self.sample is not None else (None, None)
        if pend is None or not (pend.any() or unsure.any()):
            self._proposed.setData([])
            return []
        uv = self.proposal.at(self.camera, self.sample)
        spots, shown = [], []
        for m in np.flatnonzero(pend | unsure):
            p = (float(uv[m, 0]), float(uv[m, 1]))
            col = marker_colour(int(m))
            if unsure[m]:
                spots.append({"pos": p, "size": 30, "pen": pg.mkPen(UNSURE_COLOUR, width=3.5),
                              "brush": pg.mkBrush(255, 140, 0, 40), "symbol": "o"})
            spots.append({"pos": p, "size": 15, "pen": pg.mkPen(col, width=2.2, style=Qt.PenStyle.DotLine),
                          "brush": pg.mkBrush(0, 0, 0, 0), "symbol": "o"})
            t = self._ptexts[int(m)]
            t.setText(f"{m + 1} ?" if unsure[m] else f"{m + 1} auto")
            t.setColor(UNSURE_COLOUR if unsure[m] else col)
            t.setPos(p[0] + 6 * max(self.viewbox.viewPixelSize()[0], 0.0), p[1])
            t.setVisible(True)
            shown.append((int(m), p))
        self._proposed.setData(spots=spots)
        return shown

    def _update_guidance(self) -> None:
        self.guidanceChanged.emit(self.guidance())
        self.summaryChanged.emit(self.frame_summary())

    # ------------------------------------------------------------------ drawing
    def _on_store_changed(self, camera: int) -> None:
        if camera == self.camera:
            self.refresh()

    def refresh(self) -> None:
        d = self.detections()
        self._dets.setData(pos=d) if len(d) else self._dets.setData([])
        self._draw()
        self._update_guidance()

    def _zoomed(self, *_a) -> None:
        if self.sample is not None and any(t.isVisible() for t in self._texts):
            self._draw()

    def _place_texts(self, shown) -> None:
        """The numbers beside their markers, clear of each other and of every ring
        (:func:`~app.workbench.label_placement.place_labels`, in screen pixels)."""
        if not shown:
            return
        px = self.viewbox.viewPixelSize()[0]
        if not px > 0:
            for m, p in shown:
                self._texts[m].setPos(float(p[0]), float(p[1]))
            return
        uv = np.array([p for _m, p in shown], float)
        sizes = []
        for m, _p in shown:
            r = self._texts[m].textItem.boundingRect()
            sizes.append((r.width(), r.height()))
        lines = [np.asarray(pl_, float) / px for pl_ in (self.avoid_lines() if self.avoid_lines else ())
                 if pl_ is not None]
        pl = place_labels(uv / px, np.array(sizes), lines=lines, ring=9.0)
        for (m, _p), b in zip(shown, pl.boxes):
            self._texts[m].setPos(float(b[0] * px), float(b[1] * px))

    def _draw(self) -> None:
        spots = []
        shown = []
        st = self.state
        for t in self._texts:
            t.setVisible(False)
        if self.sample is not None:
            for m in range(st.n_markers):
                p = st.track.uv[self.sample, m]
                if self.dragging == m and self._drag_pos is not None:
                    p = self._drag_pos
                if not np.isfinite(p).all():
                    continue
                s = int(st.track.status[self.sample, m])
                col = marker_colour(m)
                sel = m == self.selected
                # rings, so the blob under a marker stays visible for a precise click: thicker where the
                # operator placed it, thin and dashed where a gap was filled
                if s == PointStatus.FILLED:
                    pen = pg.mkPen(col, width=1.6, style=Qt.PenStyle.DashLine)
                elif s in (PointStatus.SEEDED, PointStatus.EDITED):
                    pen = pg.mkPen(col, width=3.4)
                else:
                    pen = pg.mkPen(col, width=2.2)
                if sel:
                    pen = pg.mkPen("#ffffff", width=3)
                spots.append({"pos": (float(p[0]), float(p[1])), "size": 17 if sel else 13, "pen": pen,
                              "brush": pg.mkBrush(0, 0, 0, 0), "symbol": "o", "data": m})
                shown.append((m, p))
                self._texts[m].setVisible(True)
        self._place_texts(shown)
        self._markers.setData(spots=spots) if spots else self._markers.setData([])
        self._draw_proposal()

    # ------------------------------------------------------------------ actions
    def _make_actions(self) -> list[QAction]:
        acts = []

        def act(text, keys, slot):
            a = QAction(text, self)
            a.setShortcut(QKeySequence(keys))
            a.setShortcutContext(Qt.ShortcutContext.WidgetWithChildrenShortcut)
            a.triggered.connect(slot)
            acts.append(a)
            return a

        for m in range(self.state.n_markers):
            act(f"Marker {L.marker_label(m)}", str(m + 1), lambda _=False, m=m: self.set_current_marker(m))
        act("Delete marker", QKeySequence.StandardKey.Delete, self.delete_selected)
        act("Hide marker here", "H", self.hide_current)
        act("Swap labels (then click the other marker)", "S", self.start_swap)
        act("Re-track forward from here", "Ctrl+R", lambda: self.retrack(+1))
        act("Re-track backward from here", "Ctrl+Shift+R", lambda: self.retrack(-1))
        act("Cancel", "Esc", lambda: (self.cancel_drag(), setattr(self, "swap_pending", False)))
        return acts


__all__ = ["QtLabellingOverlay", "MARKER_COLOURS", "marker_colour"]

