"""Plots that follow the cursor: stick diagrams and angle–time graphs.

* :class:`StickViews` — the thesis's stick figure 3 → 4 → M → 7 in the three
  orthogonal planes (XY top, XZ front, YZ side; mm, object frame Z up), the
  current frame bold over a faint trace of the whole take, and a 3-D view
  (pyqtgraph.opengl when it can run; otherwise — offscreen, no PyOpenGL — a
  2-D oblique projection, so the window always opens).
* :class:`AngleGraphs` — shoulder, elbow and wrist: the eight rotations as
  reported clinically (elbow ψ − 90° = forearm rotation), each curve's legend
  naming its meaning and sign, the convention in the title, a cursor line at
  the current frame; clicking a graph seeks there (``seek(frame)``).
"""
from __future__ import annotations

import logging
import os
import time

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QTimer, Signal
from PySide6.QtWidgets import QGridLayout, QLabel, QVBoxLayout, QWidget

from app.core.angles import CONVENTION_TEXT
from app.workbench.trial_data import angle_label, joint_columns

log = logging.getLogger(__name__)

PLANES = [("top (XY)", 0, 1, "X", "Y"), ("front (XZ)", 0, 2, "X", "Z"), ("side (YZ)", 1, 2, "Y", "Z")]
TRACE_STICKS = 80                      # at most this many sticks in the faint trace
LIVE_TRACE_S = 1.0                     # while processing, the trace is redrawn at most this often
CURVE_COLOURS = ["#1f77b4", "#d62728", "#2ca02c"]
CURRENT_PEN = pg.mkPen("#d62728", width=3)
TRACE_PEN = pg.mkPen((90, 90, 90, 70), width=1)


def _trace(sticks: np.ndarray) -> np.ndarray:
    """(S, 4, 3) sticks -> (≤ 5·TRACE_STICKS, 3) points with NaN rows between sticks."""
    if not len(sticks):
        return np.zeros((0, 3))
    step = max(1, int(np.ceil(len(sticks) / TRACE_STICKS)))
    s = sticks[::step]
    out = np.full((len(s), 5, 3), np.nan)
    out[:, :4] = s
    return out.reshape(-1, 3)


def _oblique(p: np.ndarray) -> np.ndarray:
    """A fixed 3-D → 2-D view for the fallback (azimuth −50°, elevation 25°)."""
    az, el = np.radians(-50.0), np.radians(25.0)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    u = np.cos(az) * x - np.sin(az) * y
    w = np.sin(az) * x + np.cos(az) * y
    v = np.cos(el) * z - np.sin(el) * w
    return np.stack([u, v], axis=-1)


def _nice_range(lo: float, hi: float, step: float = 10.0) -> tuple[float, float]:
    lo, hi = step * np.floor(lo / step), step * np.ceil(hi / step)
    return (lo, hi) if hi > lo else (lo - step, hi + step)


def deferred(owner, fn, ms: int) -> QTimer:
    """A single-shot timer running ``fn`` ``ms`` after its (first) start: views refresh in turn,
    so one change never paints every plot in the same event-loop pass."""
    t = QTimer(owner)
    t.setSingleShot(True)
    t.setInterval(ms)
    t.timeout.connect(fn)
    return t


STICKS_DELAY_MS = 40                   # after new results the stick views redraw this much later


def gl_available() -> bool:
    """True when a pyqtgraph.opengl view can be made here."""
    if os.environ.get("QT_QPA_PLATFORM", "").startswith(("offscreen", "minimal")):
        return False
    if os.environ.get("ARMCAP_NO_GL"):
        return False
    try:
        import OpenGL  # noqa: F401
        import pyqtgraph.opengl  # noqa: F401
    except Exception:  # noqa: BLE001 - any import failure means no GL
        return False
    return True


class StickViews(QWidget):
    """Three orthogonal stick views and a 3-D view of the current trial."""

    def __init__(self, state, parent=None):
        super().__init__(parent)
        self.state = state
        grid = QGridLayout(self)
        grid.setContentsMargins(0, 0, 6, 0)
        grid.setSpacing(2)
        self.plots, self.traces, self.current = [], [], []
        for k, (title, a, b, la, lb) in enumerate(PLANES):
            pw = pg.PlotWidget(title=f"stick {title}")
            pw.setBackground("w")
            pw.setAspectLocked(True)
            pw.setLabel("bottom", f"{la} (mm)")
            pw.setLabel("left", f"{lb} (mm)")
            pw.showGrid(x=True, y=True, alpha=0.2)
            tr = pw.plot(pen=TRACE_PEN, connect="finite")
            # the current stick is left out of auto-range: moving the cursor never re-ranges (and re-renders) axes
            cur = pg.PlotDataItem(pen=CURRENT_PEN, symbol="o", symbolSize=6, symbolBrush="#d62728", symbolPen=None,
                                  antialias=True)
            pw.plotItem.vb.addItem(cur, ignoreBounds=True)
            self.plots.append(pw)
            self.traces.append(tr)
            self.current.append(cur)
            grid.addWidget(pw, k // 2, k % 2)
        self.gl = None
        if gl_available():
            try:
                self._make_gl()
            except Exception:  # noqa: BLE001 - the fallback below is always there
                log.exception("3-D view unavailable; using the 2-D projection")
                self.gl = None
        if self.gl is None:
            pw = pg.PlotWidget(title="3-D (oblique view)")
            pw.setToolTip("a fixed oblique projection: OpenGL is not available here")
            pw.setBackground("w")
            pw.setAspectLocked(True)
            pw.hideAxis("left")
            pw.hideAxis("bottom")
            self.view3d = pw
            self.trace3d = pw.plot(pen=TRACE_PEN, connect="finite")
            self.current3d = pg.PlotDataItem(pen=CURRENT_PEN, symbol="o", symbolSize=6, symbolBrush="#d62728",
                                             symbolPen=None, antialias=True)
            pw.plotItem.vb.addItem(self.current3d, ignoreBounds=True)
            self.axes3d = pw.plot(pen=pg.mkPen("#888888", width=1), connect="pairs")
        grid.addWidget(self.view3d, 1, 1)
        self._trace_shown_at = 0.0
        self._drawn = None                                    # (results, sample) of the current stick drawn
        self._later = deferred(self, self.refresh, STICKS_DELAY_MS)
        state.trialChanged.connect(lambda _t: self.refresh())
        state.resultsChanged.connect(lambda: self._later.isActive() or self._later.start())
        state.frameSettled.connect(self.set_frame)

    def _make_gl(self) -> None:
        import pyqtgraph.opengl as gl
        v = gl.GLViewWidget()
        v.setBackgroundColor("w")
        v.setCameraPosition(distance=2000, elevation=25, azimuth=-50)
        g = gl.GLGridItem()
        g.setSize(1000, 1000)
        g.setSpacing(100, 100)
        v.addItem(g)
        self.gl_trace = gl.GLLinePlotItem(color=(0.4, 0.4, 0.4, 0.3), width=1, mode="line_strip")
        self.gl_current = gl.GLLinePlotItem(color=(0.85, 0.15, 0.15, 1), width=3, mode="line_strip")
        v.addItem(self.gl_trace)
        v.addItem(self.gl_current)
        self.gl = v
        self.view3d = v

    # -- data ---------------------------------------------------------------------------
    def refresh(self) -> None:
        res = self.state.results
        self._drawn = None
        if res is None or not res.n_samples:
            for tr, cur in zip(self.traces, self.current):
                tr.setData([], [])
                cur.setData([], [])
            if self.gl is None:
                self.trace3d.setData([], [])
                self.current3d.setData([], [])
            return
        if res.live and time.perf_counter() - self._trace_shown_at < LIVE_TRACE_S:
            i = res.nearest_sample(self.state.frame)
            if self._drawn != (id(res), i):                   # live: only a new current stick is drawn,
                self.set_frame(self.state.frame)              # the faint trace now and then
            return
        self._trace_shown_at = time.perf_counter()
        sticks = res.stick(slice(None))                       # (S, 4, 3)
        pts = _trace(sticks)
        for (title, a, b, *_), tr in zip(PLANES, self.traces):
            tr.setData(pts[:, a], pts[:, b], connect="finite")
        if self.gl is None:
            q = _oblique(pts)
            self.trace3d.setData(q[:, 0], q[:, 1], connect="finite")
            self._draw_axes(sticks)
        else:
            self.gl_trace.setData(pos=np.nan_to_num(pts), mode="line_strip")
        self.set_frame(self.state.frame)

    def _draw_axes(self, sticks) -> None:
        ok = np.isfinite(sticks).all(axis=-1)
        if not ok.any():
            self.axes3d.setData([], [])
            return
        o = np.nanmin(sticks[ok], axis=0)
        L = 150.0
        ends = np.array([o, o + [L, 0, 0], o, o + [0, L, 0], o, o + [0, 0, L]])
        q = _oblique(ends)
        self.axes3d.setData(q[:, 0], q[:, 1], connect="pairs")

    def set_frame(self, f: int) -> None:
        res = self.state.results
        i = None if res is None else res.nearest_sample(f)
        if i is None:
            return
        self._drawn = (id(res), i)
        s = res.stick(i)                                       # (4, 3)
        if not np.isfinite(s).any():
            s = np.zeros((0, 3))                               # no 3-D point in this sample: draw nothing
        for (title, a, b, *_), cur in zip(PLANES, self.current):
            cur.setData(s[:, a], s[:, b], connect="finite")
        if self.gl is None:
            q = _oblique(s)
            self.current3d.setData(q[:, 0], q[:, 1], connect="finite")
        else:
            self.gl_current.setData(pos=np.nan_to_num(s))


class AngleGraphs(QWidget):
    """Angle–time graphs of the current trial (shoulder | elbow | wrist side by side);
    ``seek(frame)`` when clicked.  Each graph's header names its curves with
    their clinical meaning and sign, in the curves' colours."""

    seek = Signal(int)

    def __init__(self, state, parent=None):
        super().__init__(parent)
        self.state = state
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.setSpacing(1)
        self.convention = QLabel("")
        self.convention.setWordWrap(True)
        self.convention.setStyleSheet("color: #555; font-size: 8pt;")
        lay.addWidget(self.convention)
        row = QGridLayout()
        row.setSpacing(2)
        lay.addLayout(row, 1)
        self.plots: dict[str, pg.PlotWidget] = {}
        self.headers: dict[str, QLabel] = {}
        self.curves: dict[str, pg.PlotDataItem] = {}
        self.cursors: dict[str, pg.InfiniteLine] = {}
        first = None
        for k, joint in enumerate(("shoulder", "elbow", "wrist")):
            head = QLabel(f"<b>{joint}</b>")
            head.setWordWrap(True)
            head.setStyleSheet("font-size: 8pt;")
            pw = pg.PlotWidget()
            pw.setBackground("w")
            pw.showGrid(x=True, y=True, alpha=0.25)
            pw.setLabel("left", "deg")
            pw.setLabel("bottom", "t (s)")
            pw.disableAutoRange()                 # ranges follow the data in steps (see refresh)
            cur = pg.InfiniteLine(angle=90, movable=False, pen=pg.mkPen("#ff7f0e", width=2))
            pw.addItem(cur, ignoreBounds=True)
            pw.scene().sigMouseClicked.connect(lambda ev, p=pw: self._clicked(p, ev))
            if first is None:
                first = pw
            else:
                pw.setXLink(first)
            self.plots[joint] = pw
            self.headers[joint] = head
            self.cursors[joint] = cur
            row.addWidget(head, 0, k)
            row.addWidget(pw, 1, k)
        row.setRowStretch(1, 1)
        self._columns: list[str] = []
        state.trialChanged.connect(lambda _t: self.rebuild())
        state.resultsChanged.connect(self.refresh)
        state.frameSettled.connect(self.set_frame)

    _span = None
    _yrange: dict = {}

    def rebuild(self) -> None:
        self._span = None
        self._yrange: dict[str, tuple] = {}
        for pw in self.plots.values():
            for c in list(pw.plotItem.listDataItems()):
                pw.plotItem.removeItem(c)
        self.curves.clear()
        res = self.state.results
        self._columns = [] if res is None else list(res.columns)
        if res is not None and not len(res.columns):
            # a marker set that defines no joint angles (e.g. two markers on a leg): said once, nothing plotted
            self.convention.setText("This trial's marker set defines no joint angles (they need the arm's seven "
                                    "markers); its 3-D trajectories are in points3d.csv.")
            for joint, head in self.headers.items():
                head.setText(f"<b>{joint}</b> —")
        elif res is not None:
            self.convention.setText("convention: " + CONVENTION_TEXT.get(res.convention, res.convention))
            for joint, cols in joint_columns(res.columns).items():
                parts = [f"<b>{joint}</b>"]
                for k, col in enumerate(cols):
                    colour = CURVE_COLOURS[k % 3]
                    self.curves[col] = self.plots[joint].plot(pen=pg.mkPen(colour, width=1.6), antialias=True)
                    parts.append(f"<span style='color:{colour}'>━ {angle_label(col)}</span>")
                self.headers[joint].setText("<br>".join(parts))
        else:
            self.convention.setText("")
            for joint, head in self.headers.items():
                head.setText(f"<b>{joint}</b>")
        self.refresh()

    def refresh(self) -> None:
        res = self.state.results
        if res is None:
            return
        if list(res.columns) != self._columns:
            self.rebuild()
            return
        t = res.time_s
        lohi: dict[str, list] = {}
        for col, curve in self.curves.items():
            y, _ = res.clinical(col)
            curve.setData(t, y, connect="finite")
            ok = np.isfinite(y)
            if ok.any():
                lohi.setdefault(col.split("_", 1)[0], []).extend([float(y[ok].min()), float(y[ok].max())])
        for joint, v in lohi.items():
            rng = _nice_range(min(v) - 2.0, max(v) + 2.0)
            if self._yrange.get(joint) != rng:
                self._yrange[joint] = rng
                self.plots[joint].setYRange(*rng, padding=0)
        if len(t):
            # the three graphs share x (linked views); set it explicitly, since linking turns off auto-range.
            # Live, the whole expected take is shown at once: a fixed range keeps the axes from re-rendering.
            span = max(float(t[-1]), 1.0 / max(res.fps, 1.0))
            if res.live and res.expected_s:
                span = max(span, res.expected_s)
            if span != self._span:
                self._span = span
                self.plots["shoulder"].setXRange(0.0, span, padding=0.02)
        self.set_frame(self.state.frame)

    def time_of(self, frame: int) -> float | None:
        res = self.state.results
        if res is None or not res.n_samples:
            return None
        return (frame - int(res.frames[0])) / res.fps

    def set_frame(self, f: int) -> None:
        x = self.time_of(f)
        for cur in self.cursors.values():
            if x is None:
                cur.hide()
            else:
                cur.setValue(x)
                cur.show()

    def curve_lengths(self) -> dict[str, int]:
        return {c: len(curve.xData) if curve.xData is not None else 0 for c, curve in self.curves.items()}

    def _clicked(self, pw, ev) -> None:
        res = self.state.results
        if res is None or not res.n_samples:
            return
        vb = pw.plotItem.vb
        if not vb.sceneBoundingRect().contains(ev.scenePos()):
            return
        x = vb.mapSceneToView(ev.scenePos()).x()
        frame = int(round(x * res.fps)) + int(res.frames[0])
        i = int(np.argmin(np.abs(res.frames - frame)))
        self.seek.emit(int(res.frames[i]))
