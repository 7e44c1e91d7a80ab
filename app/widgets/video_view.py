"""One camera's frame with zoom/pan, grey levels and toggleable overlays.

The view shows the frame its :class:`~app.workbench.frame_loader.FrameLoader`
delivers for the frame it last asked for (newest request wins: an older
frame arriving late is ignored).  The header names the camera, its own
frame number and time code — or says "no frame here" when the common frame
lies outside this camera's video.  Overlays (:data:`OVERLAYS`): detected
blobs, labelled markers (number and colour per marker, status shown by the
symbol), predicted positions, the stick 3 → 4 → M → 7, and the 3-D points
reprojected into this camera with their residual.

Pixels follow the engine's convention (u = column, v = row, the centre of
the top-left pixel at (0, 0)): the image item sits at (-0.5, -0.5), so a
point at a blob's centroid is drawn on the blob's centre pixel.  While the
window edits labels (:meth:`VideoView.set_labelling`) the labelling overlay
draws the markers and this view's own marker layer stands aside.
"""
from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import QHBoxLayout, QLabel, QVBoxLayout, QWidget
from superqt import QLabeledRangeSlider

from app.core.ident.track_types import PointStatus
from app.widgets.fast_label import FastLabel
from app.workbench.label_placement import label_text, place_labels
from app.workbench.overlays import EMPTY, LABEL_BOX_RGBA, MARKER_COLOURS, Overlay

pg.setConfigOptions(imageAxisOrder="row-major")

#: overlay key -> menu text
OVERLAYS = {
    "blobs": "Detected blobs",
    "markers": "Labelled markers",
    "predicted": "Predicted positions",
    "stick": "Stick 3-4-M-7",
    "reprojection": "3-D reprojection + residual",
}
DEFAULT_ON = {"blobs": False, "markers": True, "predicted": False, "stick": True, "reprojection": True}
#: pixel (0, 0)'s centre is at view coordinates (0, 0): the image item's corner is half a pixel up-left
IMAGE_ORIGIN = (-0.5, -0.5)
STEADY_NOTE_PX = 0.5          # a frame steadied by at least this much says so in its header
_STATUS_SYMBOL = {int(PointStatus.SEEDED): "s", int(PointStatus.TRACKED): "o", int(PointStatus.EDITED): "d",
                  int(PointStatus.FILLED): "t"}
_RING_PENS = [pg.mkPen(c, width=2.2) for c in MARKER_COLOURS]
_EDGE_PEN = pg.mkPen((0, 0, 0, 200), width=4.2)          # the dark edge under each ring (reads on light video)
_EDGE_SELECTED = pg.mkPen("#ffffff", width=5.0)
_NO_BRUSH = pg.mkBrush(0, 0, 0, 0)
_LABEL_BOX = pg.mkBrush(*LABEL_BOX_RGBA)
_NONE = np.zeros((0, 2))


class VideoView(QWidget):
    """``frameShown(camera, own_frame)`` after a frame is put on screen; ``markerClicked(marker 1..7)``."""

    frameShown = Signal(int, int)
    markerClicked = Signal(int)

    def __init__(self, camera: int, label: str | None = None, parent=None):
        super().__init__(parent)
        self.camera = camera
        self.label = label or f"camera {camera + 1}"
        self.loader = None
        self.wanted: int | None = None          # own frame last asked for (None: outside)
        self.shown: int | None = None           # own frame on screen
        self._time = None
        self._overlay: Overlay = EMPTY
        self._blobs = None
        self._selected = 0
        self.overlays = dict(DEFAULT_ON)
        self.labelling = False
        self._build()

    # -- layout -----------------------------------------------------------------
    def _build(self) -> None:
        self.header = FastLabel(f"{self.label} · no video", f"{self.label} · own frame 00000 · steadied +0.0, +0.0 px",
                                bold=True)
        self.graphics = pg.GraphicsLayoutWidget()
        self.graphics.setBackground("#202020")
        self.vb = self.graphics.addViewBox(lockAspect=True, invertY=True, enableMenu=True)
        self.vb.setDefaultPadding(0.0)
        self.image = pg.ImageItem()
        self.image.setPos(*IMAGE_ORIGIN)
        self.vb.addItem(self.image)
        self.blob_item = pg.ScatterPlotItem(size=16, pen=pg.mkPen("#ffff66", width=1.2), brush=None,
                                            symbol="o", pxMode=True)
        self.pred_item = pg.ScatterPlotItem(size=12, pen=pg.mkPen("#00e5ff", width=1.5), brush=None,
                                            symbol="+", pxMode=True)
        self.stick_item = pg.PlotCurveItem(pen=pg.mkPen("#ffffff", width=2.0), connect="finite")
        self.reproj_lines = pg.PlotCurveItem(pen=pg.mkPen("#ff40ff", width=1.0), connect="pairs")
        # the reprojected 3-D point: a thin small cross inside the ring, so the blob still shows around it
        self.reproj_item = pg.ScatterPlotItem(size=7, pen=pg.mkPen("#ff40ff", width=1.0), brush=None,
                                              symbol="x", pxMode=True)
        # markers are rings (the blob under them stays visible): a dark edge, the colour on top
        self.marker_edge = pg.ScatterPlotItem(size=12, pxMode=True, brush=_NO_BRUSH, pen=_EDGE_PEN)
        self.marker_item = pg.ScatterPlotItem(size=12, pxMode=True, brush=_NO_BRUSH)
        self.marker_item.sigClicked.connect(self._clicked)
        self.leaders = pg.PlotCurveItem(pen=pg.mkPen((230, 230, 230, 200), width=1.0), connect="pairs")
        for it in (self.stick_item, self.blob_item, self.pred_item, self.reproj_lines, self.reproj_item,
                   self.leaders, self.marker_edge, self.marker_item):
            self.vb.addItem(it)
        self.labels = []
        for m in range(7):
            self._add_label(m)
        self.placement = None                    # the last label placement (screen px), for tests
        self.vb.sigRangeChanged.connect(lambda *_: self._place_labels())
        self.nothing = pg.TextItem("no frame here", color="#ffb0b0", anchor=(0.5, 0.5))
        self.nothing.setZValue(30)
        self.vb.addItem(self.nothing)
        self.nothing.hide()
        self.levels = QLabeledRangeSlider(Qt.Orientation.Horizontal)
        self.levels.setRange(0, 255)
        self.levels.setValue((0, 255))
        self.levels.setHandleLabelPosition(QLabeledRangeSlider.LabelPosition.NoLabel)
        self.levels.setEdgeLabelMode(QLabeledRangeSlider.EdgeLabelMode.LabelIsValue)
        self.levels.setToolTip("grey levels: black and white points of the display (the data are not changed)")
        self.levels.valueChanged.connect(self._levels_changed)
        lev = QHBoxLayout()
        lev.setContentsMargins(4, 0, 4, 0)
        lev.addWidget(QLabel("grey"))
        lev.addWidget(self.levels, 1)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.setSpacing(2)
        lay.addWidget(self.header)
        lay.addWidget(self.graphics, 1)
        lay.addLayout(lev)

    def _add_label(self, m: int) -> None:
        t = pg.TextItem("", color=MARKER_COLOURS[m % len(MARKER_COLOURS)], anchor=(0, 0), fill=_LABEL_BOX)
        t.setZValue(20)
        self.vb.addItem(t)
        self.labels.append(t)

    # -- source -----------------------------------------------------------------
    def set_loader(self, loader) -> None:
        if self.loader is not None:
            try:
                self.loader.frameReady.disconnect(self._ready)
            except (RuntimeError, TypeError):
                pass
        self.loader = loader
        self.wanted = self.shown = None
        self.image.clear()
        self._overlay = EMPTY
        if loader is not None:
            loader.frameReady.connect(self._ready)
            self._fit_next = True
            self._update_detect()
        else:
            self.header.setText(f"{self.label} · no video")
            self._draw_overlay()

    _fit_next = False
    detect_settings = None
    shift = (0.0, 0.0)                           # the shown frame's reference-marker shift (px)

    def _detect_settings(self):
        if self.detect_settings is None:
            from app.core.detect.settings import DetectSettings
            self.detect_settings = DetectSettings()
        return self.detect_settings

    def set_detect_settings(self, settings) -> None:
        """The detection settings of the blobs (the trial's); None = the defaults."""
        self.detect_settings = settings
        self._update_detect()

    def _update_detect(self) -> None:
        """The loader detects blobs in every frame while the blob overlay or labelling needs them,
        and measures each frame's reference-marker shift when the settings have a reference."""
        if self.loader is not None:
            ds = self._detect_settings()
            self.loader.set_detect(ds if self.overlays["blobs"] or self.labelling else None)
            if hasattr(self.loader, "set_reference"):
                self.loader.set_reference(ds)

    def set_labelling(self, on: bool) -> None:
        """Labelling mode: the labelling overlay draws the markers; the loader delivers blobs for snapping."""
        self.labelling = bool(on)
        self._update_detect()
        if self.wanted is not None and self.loader is not None and self.shown == self.wanted \
                and self.labelling and self._blobs is None:
            self.show_frame(self.wanted, self._time, self._overlay)       # again, with its blobs
        self._draw_overlay()

    @property
    def blobs(self):
        """The detections ``(N, 2)`` px of the frame shown, when the loader made them (else None)."""
        return self._blobs if self.shown is not None else None

    # -- showing frames -------------------------------------------------------------
    def show_frame(self, own: int | None, time_s: float | None = None, overlay: Overlay = EMPTY) -> bool:
        """Ask for own frame ``own`` (None: outside this video); True if it is on screen now."""
        self.wanted = own
        self._time = time_s
        self._overlay = overlay
        if own is None or self.loader is None:
            self.shown = None
            self.image.setOpacity(0.25)
            self.header.setText(f"{self.label} · no frame here")
            self.nothing.setText("no frame here" if self.loader is not None else "no video")
            self.nothing.show()
            self._centre_nothing()
            self._blobs = None
            self._draw_overlay(hide=True)
            return True
        got = self.loader.request(own)
        if got is not None:
            self._put(own, *got)
            return True
        return False

    def _ready(self, own: int, image, blobs, shift=(0.0, 0.0)) -> None:
        if own == self.wanted:                 # newest request wins
            self._put(own, image, blobs, shift)

    def _put(self, own: int, image, blobs, shift=(0.0, 0.0)) -> None:
        lo, hi = self.levels.value()
        self.image.setImage(image, autoLevels=False, levels=(lo, max(hi, lo + 1)))
        # steadied: the image moves back by its reference-marker shift, so that the tracks,
        # blobs and labels (all in corrected pixels) sit on what they mark
        shift = (float(shift[0]), float(shift[1]))
        if shift != self.shift:                  # moving an item costs the view a bounds update
            self.shift = shift
            self.image.setPos(IMAGE_ORIGIN[0] - shift[0], IMAGE_ORIGIN[1] - shift[1])
        self.image.setOpacity(1.0)
        self.nothing.hide()
        if self._fit_next:
            self._fit_next = False
            x0, y0 = IMAGE_ORIGIN
            self.vb.setRange(xRange=(x0, x0 + image.shape[1]), yRange=(y0, y0 + image.shape[0]), padding=0.0)
        self.shown = own
        self._blobs = blobs
        steadied = f" · steadied {-self.shift[0]:+.1f}, {-self.shift[1]:+.1f} px" \
            if max(abs(self.shift[0]), abs(self.shift[1])) >= STEADY_NOTE_PX else ""
        # the camera's own frame; the window's one time reference (common frame / seconds from sync) is the scrubber's
        self.header.setText(f"{self.label} · own frame {own}{steadied}")
        self._draw_overlay()
        self.frameShown.emit(self.camera, own)

    def _centre_nothing(self) -> None:
        r = self.vb.viewRect()
        self.nothing.setPos(r.center().x(), r.center().y())

    # -- overlays -------------------------------------------------------------------
    def set_overlay(self, key: str, on: bool) -> None:
        self.overlays[key] = bool(on)
        if key == "blobs" and self.loader is not None:
            self._update_detect()
            if on and self.wanted is not None:
                self.show_frame(self.wanted, self._time, self._overlay)
        self._draw_overlay()

    def set_overlay_data(self, overlay: Overlay) -> None:
        self._overlay = overlay
        self._draw_overlay()

    def set_selected(self, marker: int) -> None:
        self._selected = int(marker)
        self._draw_overlay()

    def _draw_overlay(self, hide: bool = False) -> None:
        ov = self._overlay
        on = self.overlays
        show = not hide and self.shown is not None
        # blobs
        b = self._blobs if show and on["blobs"] else None
        if b is not None and len(b) or len(self.blob_item.data):
            self.blob_item.setData(pos=_NONE if b is None or not len(b) else b)
        # markers + numbers (the labelling overlay draws them while labelling)
        uv = ov.uv if show and on["markers"] and not self.labelling else None
        if uv is not None:
            ids = np.flatnonzero(np.isfinite(uv).all(axis=1))
            st = ov.status if ov.status is not None else np.full(len(uv), int(PointStatus.TRACKED))
            sel = ids + 1 == self._selected
            symbols = [_STATUS_SYMBOL.get(int(st[m]), "o") for m in ids]
            sizes = np.where(sel, 16, 12)
            self.marker_edge.setData(pos=uv[ids], symbol=symbols, size=sizes,
                                     pen=[_EDGE_SELECTED if x else _EDGE_PEN for x in sel])
            self.marker_item.setData(pos=uv[ids], data=ids + 1, symbol=symbols, size=sizes,
                                     pen=[_RING_PENS[m % len(_RING_PENS)] for m in ids])
        else:
            self.marker_edge.setData(pos=_NONE)
            self.marker_item.setData(pos=_NONE)
        res = ov.residual if show and on["reprojection"] else None
        while uv is not None and len(self.labels) < len(uv):
            self._add_label(len(self.labels))
        for m, t in enumerate(self.labels):
            if uv is not None and m < len(uv) and np.isfinite(uv[m]).all():
                text = label_text(m, res[m] if res is not None and m < len(res) else None)
                if text != getattr(t, "_text", None):
                    t.setText(text)
                    t._text = text
                t.setVisible(True)
            else:
                t.setVisible(False)
        self._label_uv = uv
        self._place_labels()
        # predictions
        p = ov.predicted if show and on["predicted"] else None
        if p is not None or len(self.pred_item.data):
            self.pred_item.setData(pos=_NONE if p is None else p[np.isfinite(p).all(axis=1)])
        # stick
        s = ov.stick if show and on["stick"] else None
        if s is not None and np.isfinite(s).any():
            self.stick_item.setData(s[:, 0], s[:, 1])
            self.stick_item.show()
        else:
            self.stick_item.hide()
        # reprojection
        rp = ov.reprojected if show and on["reprojection"] else None
        if rp is not None:
            ok = np.isfinite(rp).all(axis=1)
            self.reproj_item.setData(pos=rp[ok])
            if ov.uv is not None:
                both = ok & np.isfinite(ov.uv).all(axis=1)
                seg = np.empty((2 * both.sum(), 2))
                seg[0::2], seg[1::2] = ov.uv[both], rp[both]
                if len(seg):
                    self.reproj_lines.setData(seg[:, 0], seg[:, 1])
                    self.reproj_lines.show()
                else:
                    self.reproj_lines.hide()
            else:
                self.reproj_lines.hide()
        else:
            if len(self.reproj_item.data):
                self.reproj_item.setData(pos=_NONE)
            self.reproj_lines.hide()

    _label_uv = None

    def _place_labels(self) -> None:
        """Put the shown labels where they touch no other label, marker ring or the stick
        (:func:`~app.workbench.label_placement.place_labels`, in screen pixels), leader lines
        from the markers to labels set farther out."""
        uv = self._label_uv
        if uv is None or not any(t.isVisible() for t in self.labels[:len(uv)]):
            self.leaders.hide()
            self.placement = None
            return
        px = self.vb.viewPixelSize()[0]                  # image px per screen px (aspect locked)
        if not px > 0:
            return
        s = 1.0 / px
        M = len(uv)
        centres = np.where([[self.labels[m].isVisible()] for m in range(M)], uv, np.nan) * s
        sizes = np.zeros((M, 2))
        for m in range(M):
            r = self.labels[m].textItem.boundingRect()
            sizes[m] = (r.width(), r.height())
        ov = self._overlay
        lines = [ov.stick * s] if ov.stick is not None and self.overlays["stick"] else []
        img = self.image.image
        bounds = None if img is None else (0.0, 0.0, img.shape[1] * s, img.shape[0] * s)
        pl = place_labels(centres, sizes, lines=lines, bounds=bounds)
        self.placement = pl
        seg = []
        for m in range(M):
            b = pl.boxes[m]
            if not np.isfinite(b).all():
                continue
            self.labels[m].setPos(float(b[0] * px), float(b[1] * px))
            if pl.leader[m]:
                c = centres[m]
                near = (min(max(c[0], b[0]), b[2]), min(max(c[1], b[1]), b[3]))
                seg += [uv[m], (near[0] * px, near[1] * px)]
        if seg:
            seg = np.asarray(seg, float)
            self.leaders.setData(seg[:, 0], seg[:, 1])
            self.leaders.show()
        else:
            self.leaders.hide()

    def _clicked(self, _item, points, *_):
        if len(points):
            self.markerClicked.emit(int(points[0].data()))

    # -- grey levels ------------------------------------------------------------------
    def _levels_changed(self, value) -> None:
        lo, hi = value
        self.image.setLevels((lo, max(hi, lo + 1)))

    def resizeEvent(self, ev):  # noqa: N802 - Qt name
        super().resizeEvent(ev)
        if self.nothing.isVisible():
            self._centre_nothing()
