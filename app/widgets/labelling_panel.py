"""The labelling side panel and a stand-alone labelling view (split from :mod:`qt_labelling`).

* :class:`QtLabellingPanel` — the marker buttons, delete / hide / swap, re-track, "Fill a gap"
  (pointed at the gap of the shown sample), the guidance and the frame's summary, for one
  :class:`~app.widgets.labelling.QtLabellingOverlay`.
* :class:`QtLabellingView` — image, overlay, panel and a frame spin box in one widget (tests, tools).
"""
from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtGui import QUndoStack
from PySide6.QtWidgets import (
    QButtonGroup,
    QComboBox,
    QFormLayout,
    QGridLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QPushButton,
    QSpinBox,
    QVBoxLayout,
    QWidget,
)

from app.core.ident import labels as L
from app.core.ident.gapfill import DEFAULT_MAX_GAP, METHODS
from app.core.ident.track_types import PointStatus
from app.widgets.labelling import QtLabellingOverlay, marker_colour
from app.workbench import commands as C


# --------------------------------------------------------------------------- side panel
class QtLabellingPanel(QWidget):
    """Buttons and the gap-fill form for a :class:`QtLabellingOverlay`."""

    def __init__(self, overlay: QtLabellingOverlay, parent=None):
        super().__init__(parent)
        self.overlay = overlay
        lay = QVBoxLayout(self)
        self.guide = QLabel(objectName="labellingGuide", wordWrap=True)
        self.guide.setStyleSheet("font-weight: bold;")
        lay.addWidget(self.guide)
        self.summary = QLabel(objectName="labellingSummary", wordWrap=True)
        lay.addWidget(self.summary)
        grid = QGridLayout()
        self.marker_buttons = QButtonGroup(self)
        for m in range(overlay.state.n_markers):
            b = QPushButton(str(m + 1), checkable=True)
            b.setToolTip(L.marker_label(m))
            b.setStyleSheet(f"QPushButton:checked {{ background: {marker_colour(m)}; color: white; }}")
            self.marker_buttons.addButton(b, m)
            grid.addWidget(b, 0, m)
        self.marker_buttons.idClicked.connect(overlay.set_current_marker)
        lay.addLayout(grid)
        row = QHBoxLayout()
        for text, slot in (("Delete", overlay.delete_selected), ("Hide", overlay.hide_current),
                           ("Swap…", overlay.start_swap)):
            b = QPushButton(text)
            b.clicked.connect(slot)
            row.addWidget(b)
        lay.addLayout(row)
        row = QHBoxLayout()
        for text, d in (("Re-track ◀", -1), ("Re-track ▶", +1)):
            b = QPushButton(text)
            b.setToolTip(f"re-track {'backward' if d < 0 else 'forward'} from this frame")
            b.clicked.connect(lambda _=False, d=d: overlay.retrack(d))
            row.addWidget(b)
        lay.addLayout(row)

        box = QGroupBox("Fill a gap")
        form = QFormLayout(box)
        self.gap_marker = QComboBox()
        self.gap_marker.addItems([L.marker_label(m) for m in range(overlay.state.n_markers)])
        frames = overlay.state.track.frames
        lo, hi = (int(frames.min()), int(frames.max())) if len(frames) else (0, 0)
        self.gap_from, self.gap_to = QSpinBox(), QSpinBox()
        for s, val in ((self.gap_from, lo), (self.gap_to, hi)):
            s.setRange(lo, hi)
            s.setValue(val)
        self.gap_method = QComboBox()
        self.gap_method.addItems(list(METHODS))
        self.gap_max = QSpinBox()
        self.gap_max.setRange(1, 1000)
        self.gap_max.setValue(DEFAULT_MAX_GAP)
        self.gap_max.setSuffix(" samples")
        fill = QPushButton("Fill")
        fill.clicked.connect(self._fill)
        form.addRow("marker", self.gap_marker)
        form.addRow("from frame", self.gap_from)
        form.addRow("to frame", self.gap_to)
        form.addRow("method", self.gap_method)
        form.addRow("longest gap", self.gap_max)
        form.addRow(fill)
        lay.addWidget(box)
        self.msg = QLabel(objectName="labellingMessage", wordWrap=True)
        lay.addWidget(self.msg)
        self.help = QLabel("1–7 number · click blob: label · drag: move (Alt/Shift free) · Del · H hide · "
                           "S swap · Ctrl+R / Ctrl+Shift+R re-track", wordWrap=True)
        self.help.setStyleSheet("color: gray;")
        lay.addWidget(self.help)
        lay.addStretch(1)
        overlay.guidanceChanged.connect(self.guide.setText)
        overlay.summaryChanged.connect(self.summary.setText)
        overlay.summaryChanged.connect(lambda _t: self.gap_at_hand())
        self.summary.setText(overlay.frame_summary())
        self.setMaximumWidth(340)
        overlay.message.connect(self.msg.setText)
        overlay.currentMarkerChanged.connect(self._check_marker)
        self._check_marker(overlay.current_marker)
        self.guide.setText(overlay.guidance())

    def _check_marker(self, m: int) -> None:
        b = self.marker_buttons.button(m)
        if b is not None:
            b.setChecked(True)
        self.gap_marker.setCurrentIndex(m)

    def gap_at_hand(self) -> tuple[int, int, int] | None:
        """Point "Fill a gap" at the gap of the shown sample: the first marker missing here, from the
        last sample before its run of missing samples to the first after it.  Returns
        ``(marker 0-based, from frame, to frame)`` or None (no marker missing here: left as it was)."""
        tr = self.overlay.state.track
        i = self.overlay.sample
        if i is None or tr.status is None or not 0 <= i < len(tr.status):
            return None
        missing = tr.status == PointStatus.MISSING                        # (F, M)
        here = np.flatnonzero(missing[i])
        if not len(here):
            return None
        m = int(here[0])
        a = i
        while a > 0 and missing[a - 1, m]:
            a -= 1
        b = i
        while b + 1 < len(missing) and missing[b + 1, m]:
            b += 1
        f0, f1 = int(tr.frames[max(a - 1, 0)]), int(tr.frames[min(b + 1, len(tr.frames) - 1)])
        self.gap_marker.setCurrentIndex(m)
        self.gap_from.setValue(f0)
        self.gap_to.setValue(f1)
        return m, f0, f1

    def gap_samples(self) -> tuple[int, int]:
        """Sample range ``(start, stop)`` covering the chosen frames."""
        f = self.overlay.state.track.frames
        idx = np.flatnonzero((f >= self.gap_from.value()) & (f <= self.gap_to.value()))
        return (int(idx.min()), int(idx.max()) + 1) if idx.size else (0, 0)

    def _fill(self) -> None:
        start, stop = self.gap_samples()
        self.overlay.fill_gap(self.gap_marker.currentIndex(), start, stop, self.gap_method.currentText(),
                              self.gap_max.value())


# --------------------------------------------------------------------------- stand-alone view
class QtLabellingView(QWidget):
    """A self-contained labelling view: image, overlay, panel and a frame spin box.

    ``frame_image(frame) -> (H, W) uint8`` supplies the picture (None = no image).
    """

    def __init__(self, store: C.LabelStore, camera: int = 0, stack: QUndoStack | None = None,
                 frame_image=None, parent=None):
        super().__init__(parent)
        self.stack = stack or QUndoStack(self)
        self.frame_image = frame_image
        self.glw = pg.GraphicsLayoutWidget()
        self.viewbox = self.glw.addViewBox()
        self.viewbox.setAspectLocked(True)
        self.viewbox.invertY(True)
        self.image = pg.ImageItem(axisOrder="row-major")
        self.image.setPos(-0.5, -0.5)
        self.viewbox.addItem(self.image)
        self.overlay = QtLabellingOverlay(self.viewbox, store, camera, self.stack, parent=self)
        self.panel = QtLabellingPanel(self.overlay)
        self.frame = QSpinBox()
        frames = store.labels(camera).track.frames
        self.frame.setRange(int(frames.min()) if len(frames) else 0, int(frames.max()) if len(frames) else 0)
        self.frame.valueChanged.connect(self.show_frame)
        self.frame.setPrefix("frame ")
        left = QVBoxLayout()
        left.addWidget(self.glw, 1)
        left.addWidget(self.frame)
        lay = QHBoxLayout(self)
        lay.addLayout(left, 1)
        lay.addWidget(self.panel)
        self.addActions(self.overlay.actions)
        self.show_frame(self.frame.value())

    def show_frame(self, frame: int) -> None:
        if self.frame.value() != frame:
            self.frame.setValue(frame)
            return
        if self.frame_image is not None:
            img = self.frame_image(frame)
            if img is not None:
                self.image.setImage(np.asarray(img), autoLevels=False, levels=(0, 255))
                self.viewbox.autoRange(padding=0.02, items=[self.image])
        self.overlay.set_frame(frame)


__all__ = ["QtLabellingPanel", "QtLabellingView"]
