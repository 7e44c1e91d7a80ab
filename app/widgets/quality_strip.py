"""Per-frame quality under the timeline: residuals, gaps and edited frames.

x is the window's one time axis (View ▸ Time axis: the common frame, camera 1's
numbering, or seconds from sync); a title line names every mark.  The grey area is each
processed sample's worst reprojection residual (px, right-hand scale up to
``RESIDUAL_TOP_PX``); red ticks mark samples where some marker has no 3-D
point (a gap), purple ticks samples with an ``ambiguous`` point (a gap
because its label could not be settled: trial.json says why), blue ticks
samples with an operator edit or a gap fill; the
orange line is the cursor and the green lines the start/end marks.
Clicking seeks.  The legend is one line: the longest of its wordings (:data:`LEGENDS`) that fits
the strip's width, the whole legend in its tooltip.
"""
from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QTimer, Signal
from PySide6.QtWidgets import QLabel, QSizePolicy, QVBoxLayout, QWidget

from app.widgets.time_axis import FollowsTimeAxis

DELAY_MS = 80
RESIDUAL_TOP_PX = 0.5         # the scale's top is at least this (px), else 1.2 × the worst residual


LEGEND = ("<b>Quality per sample</b> · <span style='color:#777'>▆</span> worst reprojection residual "
          "(px = image pixels: how far a marker's 3-D point, projected back, lies from where it was seen) · "
          "<span style='color:#d62728'>■</span> gap (a marker without a 3-D point) · "
          "<span style='color:#9467bd'>▲</span> ambiguous label, left as a gap · "
          "<span style='color:#1f77b4'>■</span> edited or filled · "
          "<span style='color:#ff7f0e'>│</span> cursor · <span style='color:#2ca02c'>│</span> marks")
LEGENDS = (                   # the legend's wordings, longest first: each names every mark
    LEGEND,
    ("<b>Quality per sample</b> · <span style='color:#777'>▆</span> worst reprojection residual "
     "(px = image pixels) · "
     "<span style='color:#d62728'>■</span> gap · <span style='color:#9467bd'>▲</span> ambiguous label (a gap) · "
     "<span style='color:#1f77b4'>■</span> edited or filled · "
     "<span style='color:#ff7f0e'>│</span> cursor · <span style='color:#2ca02c'>│</span> marks"),
    ("<b>Quality per sample</b> · <span style='color:#777'>▆</span> worst reprojection residual (px) · "
     "<span style='color:#d62728'>■</span> gap · <span style='color:#9467bd'>▲</span> ambiguous label (a gap) · "
     "<span style='color:#1f77b4'>■</span> edited or filled · "
     "<span style='color:#ff7f0e'>│</span> cursor · <span style='color:#2ca02c'>│</span> marks"),
    ("<b>Quality</b> · <span style='color:#777'>▆</span> residual (px) · "
     "<span style='color:#d62728'>■</span> gap · "
     "<span style='color:#9467bd'>▲</span> ambiguous · <span style='color:#1f77b4'>■</span> edited · "
     "<span style='color:#ff7f0e'>│</span> cursor · <span style='color:#2ca02c'>│</span> marks"),
    ("<span style='color:#777'>▆</span> px · <span style='color:#d62728'>■</span> gap · "
     "<span style='color:#9467bd'>▲</span> ambig. · <span style='color:#1f77b4'>■</span> edit · "
     "<span style='color:#ff7f0e'>│</span> now · <span style='color:#2ca02c'>│</span> marks"),
)
LEGEND_STYLE = "font-size: 8pt; color: #333;"


class QualityStrip(FollowsTimeAxis, QWidget):
    seek = Signal(int)

    def __init__(self, state, parent=None):
        super().__init__(parent)
        self.state = state
        self.plot = pg.PlotWidget()
        self.plot.setBackground("w")
        self.plot.setMouseEnabled(x=False, y=False)
        self.plot.hideButtons()
        self.plot.setMenuEnabled(False)
        self.plot.setFixedHeight(64)
        pi = self.plot.plotItem
        pi.setLabel("left", "px")
        pi.getAxis("left").setWidth(34)
        pi.getAxis("left").enableAutoSIPrefix(False)
        pi.getAxis("bottom").setHeight(16)
        pi.setYRange(0, RESIDUAL_TOP_PX * 1.25, padding=0)
        pi.disableAutoRange()
        self.residual = pi.plot(pen=pg.mkPen("#555555", width=1), fillLevel=0, brush=(120, 120, 120, 90))
        self.gaps = pg.ScatterPlotItem(symbol="s", size=6, pen=None, brush="#d62728")
        self.edits = pg.ScatterPlotItem(symbol="s", size=6, pen=None, brush="#1f77b4")
        self.ambiguous = pg.ScatterPlotItem(symbol="t", size=7, pen=None, brush="#9467bd")
        pi.addItem(self.ambiguous)
        pi.addItem(self.gaps)
        pi.addItem(self.edits)
        self.cursor = pg.InfiniteLine(angle=90, movable=False, pen=pg.mkPen("#ff7f0e", width=2))
        self.mark_start = pg.InfiniteLine(angle=90, movable=False, pen=pg.mkPen("#2ca02c", width=2))
        self.mark_end = pg.InfiniteLine(angle=90, movable=False, pen=pg.mkPen("#2ca02c", width=2))
        for it in (self.cursor, self.mark_start, self.mark_end):
            pi.addItem(it, ignoreBounds=True)
        self.plot.scene().sigMouseClicked.connect(self._clicked)
        self.setToolTip("worst reprojection residual per sample (grey, px); gaps (red); ambiguous labels, left as gaps "
                        "(purple triangles); edited or filled (blue); "
                        "marks (green); click to go there")
        self.title = QLabel(LEGEND)
        self.title.setStyleSheet(LEGEND_STYLE)
        self.title.setToolTip(LEGEND + "<br>Click the strip to go to that frame.")
        self.title.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Fixed)   # one line, any width
        self._measure = QLabel("")                  # never shown: measures the legend's wordings
        self._measure.setStyleSheet(LEGEND_STYLE)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.setSpacing(0)
        lay.addWidget(self.title)
        lay.addWidget(self.plot)
        self._later = QTimer(self)                  # after new results: redrawn after the plots (see qt_plots)
        self._later.setSingleShot(True)
        self._later.setInterval(DELAY_MS)
        self._later.timeout.connect(self.refresh)
        state.trialChanged.connect(lambda _t: self.refresh())
        state.resultsChanged.connect(lambda: self._later.isActive() or self._later.start())
        state.frameSettled.connect(lambda f: self.cursor.setValue(self._axis().x(f)))
        state.marksChanged.connect(self._marks)

    def legend_width(self, text: str) -> int:
        """px the legend ``text`` takes on one line."""
        self._measure.setText(text)
        return self._measure.sizeHint().width()

    def _fit_legend(self) -> None:
        """The longest wording of the legend that fits the strip's width (else the shortest)."""
        room = self.width()                         # the legend spans the strip
        text = next((t for t in LEGENDS if self.legend_width(t) <= room), LEGENDS[-1])
        if self.title.text() != text:
            self.title.setText(text)

    def resizeEvent(self, ev):  # noqa: N802 - Qt name
        super().resizeEvent(ev)
        if ev.size().width() != ev.oldSize().width():
            self._fit_legend()

    def refresh(self) -> None:
        tl = self.state.timeline
        res = self.state.results
        if res is not None and res.live:
            return                                  # drawn once the processed take is complete
        ax = self._axis()
        self.plot.plotItem.setLabel("bottom", None)
        if tl is not None:
            self.plot.plotItem.setXRange(*ax.span(tl.first, tl.last), padding=0)
        if res is None or not res.n_samples:
            self.residual.setData([], [])
            self.gaps.setData([], [])
            self.edits.setData([], [])
            self.ambiguous.setData([], [])
        else:
            q = res.quality()
            r = np.nan_to_num(q["residual"], nan=0.0)
            top = max(RESIDUAL_TOP_PX, 1.2 * float(r.max()) if len(r) else 0.0)
            X = ax.x(q["frames"])
            self.residual.setData(X, r)
            self.plot.plotItem.setYRange(0, top * 1.25, padding=0)
            self.plot.plotItem.getAxis("left").setTicks([[(0.0, "0"), (top, f"{top:.2g}")], []])
            y = top * 1.15
            g = X[q["gap"]]
            e = X[q["edited"]]
            self.gaps.setData(g, np.full(len(g), y))
            self.edits.setData(e, np.full(len(e), y * 0.9))
            a = X[q.get("ambiguous", np.zeros(len(q["frames"]), bool))]
            self.ambiguous.setData(a, np.full(len(a), y))
        self.cursor.setValue(ax.x(self.state.frame))
        self._marks()

    def _marks(self) -> None:
        m = self.state.marks()
        for line, key in ((self.mark_start, "start"), (self.mark_end, "end")):
            if m.get(key) is None:
                line.hide()
            else:
                line.setValue(self._axis().x(m[key]))
                line.show()

    def _clicked(self, ev) -> None:
        tl = self.state.timeline
        vb = self.plot.plotItem.vb
        if tl is None or not vb.sceneBoundingRect().contains(ev.scenePos()):
            return
        self.seek.emit(tl.clamp(self._axis().frame_at(vb.mapSceneToView(ev.scenePos()).x())))

    def _time_axis_changed(self) -> None:
        self.refresh()
