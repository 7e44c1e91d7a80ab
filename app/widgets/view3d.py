"""The 3-D view: a rotatable, zoomable ``pyqtgraph.opengl`` scene of the trial.

What it shows (object frame, mm, Z up): the markers of the cursor's sample
(each in its marker colour), the segments of the marker set and the arm's
stick 3 → 4 → M → 7, a faint trace of the stick over the take, the
calibration frame's control points, a floor grid (100 mm squares) under
everything and three axes from the grid's corner with their ticks in mm.
Drag to rotate, wheel to zoom, middle-drag (or Ctrl-drag) to pan.

The tick numbers never sit over the scene (markers, trace, control points): an axis gets as
many as fit clear of it and of one another (:func:`app.widgets.view3d_labels.axis_labels`), and each axis name goes at or
beside its axis's end where the scene leaves room.

The tick numbers and axis names are ``GLTextItem`` items, which paint with a
QPainter on the GL widget inside its paintGL: on the screen (Mesa's software
GL under Xvfb too) they show, but ``QWidget.grab`` of the window composes the
GL widget's framebuffer without them; :func:`grab_with_gl` (used by
``--screenshot``) draws every visible GL view from its own
``grabFramebuffer()``, which has them.

Where no OpenGL context can be made (Qt's offscreen platform without a
display, a remote session without GLX, ``ARMCAP_NO_GL=1``) the panel draws a
fixed oblique 2-D projection instead and says so in a visible note; it never
fails to open.  :func:`gl_context_available` is the one test of that, made
once per process.
"""
from __future__ import annotations

import functools
import logging
import os

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QEvent, QTimer, Signal
from PySide6.QtGui import QFont, QFontMetricsF
from PySide6.QtWidgets import QHBoxLayout, QLabel, QSizePolicy, QToolButton, QVBoxLayout, QWidget

from app.widgets.view3d_labels import MARKER_PX, axis_ends, axis_labels, frame_view, project, text_box
from app.workbench.overlays import MARKER_COLOURS

log = logging.getLogger(__name__)

BACKGROUND = "#1c1c1c"
GRID_MM = 100.0                 # floor grid square
TICK_FONT_PT = 8                # the tick numbers' and axis names' size
DATA_POINTS_MAX = 20000         # at most this many of the scene's points are kept for the numbers to keep clear of
RELABEL_MS = 120                # after a resize, zoom or turn, the numbers are placed again this much later
STICK_RGBA = (1.0, 1.0, 1.0, 1.0)
SEGMENT_RGBA = (0.62, 0.72, 0.85, 0.9)
TRACE_RGBA = (0.75, 0.75, 0.75, 0.28)
CONTROL_RGBA = (0.85, 0.85, 0.85, 0.9)
AXIS_RGBA = ((0.95, 0.35, 0.35, 1.0), (0.35, 0.85, 0.35, 1.0), (0.40, 0.60, 1.0, 1.0))
#: the title's wordings, longest first: the longest that fits the view's width on one line is shown
GL_TITLES = ("<b>3-D</b> (mm) · drag: rotate · wheel: zoom", "<b>3-D</b> (mm) · drag: rotate", "<b>3-D</b> (mm)")
FLAT_TITLES = ("<b>3-D</b> (a fixed oblique view)", "<b>3-D</b> (oblique)", "<b>3-D</b>")
ELEVATION_DEG, AZIMUTH_DEG = 22.0, -60.0     # the camera's first view of a trial
#: Qt platforms without OpenGL widgets (no RasterGLSurface), even where a GL context can be made
NO_GL_WIDGET_PLATFORMS = ("offscreen", "minimal", "minimalegl", "vnc", "linuxfb", "vkkhrdisplay")


@functools.cache
def gl_context_available() -> tuple[bool, str]:
    """(True, renderer) when an OpenGL context can be made and made current here; else (False, why).

    Needs a QGuiApplication.  Tried once per process."""
    if os.environ.get("ARMCAP_NO_GL"):
        return False, "ARMCAP_NO_GL is set"
    try:
        import pyqtgraph.opengl  # noqa: F401
        from OpenGL import GL
    except Exception as err:  # noqa: BLE001 - any import failure means no GL
        return False, f"PyOpenGL cannot be loaded ({err.__class__.__name__}: {err})"
    from PySide6.QtGui import QGuiApplication, QOffscreenSurface, QOpenGLContext
    platform = QGuiApplication.platformName()
    if platform in NO_GL_WIDGET_PLATFORMS:
        return False, f"Qt's '{platform}' platform cannot show an OpenGL widget"
    ctx = QOpenGLContext()
    if not ctx.create():
        return False, f"no OpenGL context can be made on Qt's '{platform}' platform"
    surface = QOffscreenSurface()
    surface.create()
    if not surface.isValid() or not ctx.makeCurrent(surface):
        return False, f"an OpenGL context cannot be made current on Qt's '{platform}' platform"
    try:
        renderer = GL.glGetString(GL.GL_RENDERER)
        renderer = renderer.decode() if isinstance(renderer, bytes) else str(renderer)
    except Exception as err:  # noqa: BLE001 - a context without a working GL library
        return False, f"OpenGL calls fail ({err.__class__.__name__})"
    finally:
        ctx.doneCurrent()
    return True, renderer


def grab_with_gl(widget: QWidget):
    """``widget.grab()`` with every visible OpenGL view in it drawn from its own framebuffer, text
    items included (see the module docstring)."""
    from PySide6.QtCore import QPointF, QRectF, QSizeF
    from PySide6.QtGui import QPainter
    from PySide6.QtOpenGLWidgets import QOpenGLWidget
    for v3 in widget.findChildren(View3D) + ([widget] if isinstance(widget, View3D) else []):
        v3.flush_labels()                             # a resize just now: its numbers for the size it has
    pm = widget.grab()
    views = [v for v in widget.findChildren(QOpenGLWidget) if v.isVisible() and v.width() > 0]
    if views:
        painter = QPainter(pm)
        for v in views:
            shown = v.visibleRegion().boundingRect()      # a view scrolled partly out of its column
            if shown.isEmpty():
                continue
            img = v.grabFramebuffer()
            dpr = img.devicePixelRatio()
            source = QRectF(shown.x() * dpr, shown.y() * dpr, shown.width() * dpr, shown.height() * dpr)
            painter.drawImage(QRectF(QPointF(v.mapTo(widget, shown.topLeft())), QSizeF(shown.size())), img, source)
        painter.end()
    return pm


def oblique(p: np.ndarray) -> np.ndarray:
    """(..., 3) mm -> (..., 2): the fallback's fixed view (azimuth −50°, elevation 25°)."""
    az, el = np.radians(-50.0), np.radians(25.0)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    u = np.cos(az) * x - np.sin(az) * y
    w = np.sin(az) * x + np.cos(az) * y
    v = np.cos(el) * z - np.sin(el) * w
    return np.stack([u, v], axis=-1)


def polyline_pairs(points: np.ndarray) -> np.ndarray:
    """(N, 3) with NaN rows as breaks -> (2K, 3) segment end points of the finite neighbours (GL 'lines')."""
    p = np.asarray(points, float).reshape(-1, 3)
    if len(p) < 2:
        return np.zeros((0, 3))
    ok = np.isfinite(p).all(axis=1)
    both = ok[:-1] & ok[1:]
    out = np.empty((2 * int(both.sum()), 3))
    out[0::2], out[1::2] = p[:-1][both], p[1:][both]
    return out


def segment_pairs(P: np.ndarray, segments) -> np.ndarray:
    """Marker positions P (M, 3) and segments (tuples of 1-based markers) -> (2K, 3) end points,
    each segment drawn as the closed polygon of its markers (a line for two)."""
    out = []
    for seg in segments:
        idx = [m - 1 for m in seg if 0 < m <= len(P)]
        ring = idx + [idx[0]] if len(idx) > 2 else idx
        for a, b in zip(ring[:-1], ring[1:]):
            if np.isfinite(P[a]).all() and np.isfinite(P[b]).all():
                out += [P[a], P[b]]
    return np.array(out).reshape(-1, 3)


def scene_box(*arrays) -> tuple[np.ndarray, np.ndarray] | None:
    """The (lo, hi) mm corners of every finite point in the arrays, None when there is none."""
    pts = [np.asarray(a, float).reshape(-1, 3) for a in arrays if a is not None and np.size(a)]
    pts = [p[np.isfinite(p).all(axis=1)] for p in pts]
    pts = [p for p in pts if len(p)]
    if not pts:
        return None
    allp = np.concatenate(pts)
    return allp.min(axis=0), allp.max(axis=0)


def scene_points(*arrays, most: int = DATA_POINTS_MAX) -> np.ndarray:
    """The finite points (mm) of the arrays as one (N, 3) array, every k-th kept so N ≤ ``most``."""
    pts = [np.asarray(a, float).reshape(-1, 3) for a in arrays if a is not None and np.size(a)]
    allp = np.concatenate(pts) if pts else np.zeros((0, 3))
    allp = allp[np.isfinite(allp).all(axis=1)]
    step = max(1, int(np.ceil(len(allp) / most)))
    return allp[::step]


def grid_extent(box) -> np.ndarray:
    """(x0, y0, z0, x1, y1, z1) mm of the floor grid and axes around a scene box (lo, hi) or None: whole
    GRID_MM squares, one square beyond the scene in X and Y, Z from the floor up at least one square."""
    if box is None:
        lo, hi = np.array([-500.0, -500.0, 0.0]), np.array([500.0, 500.0, 500.0])
    else:
        lo, hi = box
    g = GRID_MM
    x0, y0 = np.floor(np.asarray(lo[:2], float) / g) * g - g
    x1, y1 = np.ceil(np.asarray(hi[:2], float) / g) * g + g
    z0 = float(np.floor(lo[2] / g) * g)
    z1 = max(float(np.ceil(hi[2] / g) * g), z0 + g)
    return np.array([x0, y0, z0, x1, y1, z1], float)


def plain_text(html: str) -> str:
    """The text of a label's simple rich text (its tags left out)."""
    import re
    return re.sub(r"<[^>]+>", "", html)


def _rgba(hexcol: str, alpha: float = 1.0) -> tuple[float, float, float, float]:
    h = hexcol.lstrip("#")
    return tuple(int(h[i:i + 2], 16) / 255.0 for i in (0, 2, 4)) + (alpha,)


class View3D(QWidget):
    """The 3-D panel.  ``set_scene(trace, control, segments)`` once per trial/results,
    ``set_current(P, stick)`` per cursor frame.  ``gl`` is the GLViewWidget (None in the fallback).
    ``enlarge`` (a check button in its title row) asks for a large pane: ``enlargeToggled(on)``."""

    enlargeToggled = Signal(bool)

    def __init__(self, parent=None):
        super().__init__(parent)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.setSpacing(0)
        self.titles = GL_TITLES
        self.title = QLabel(self.titles[0])
        self.title.setToolTip("drag: rotate · wheel: zoom · Ctrl-drag or middle-drag: pan")
        self.title.setStyleSheet("font-size: 8pt; color: #444;")
        self.title.setMinimumWidth(1)                 # one line, as long as fits (fit_title): never cut
        self.title.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Preferred)
        self.enlarge = QToolButton()
        self.enlarge.setObjectName("enlarge3d")
        self.enlarge.setText("⤢ large")
        self.enlarge.setCheckable(True)
        self.enlarge.setToolTip("give the 3-D view a large pane (View ▸ Large 3-D view); again: back")
        self.enlarge.setStyleSheet("font-size: 8pt;")
        self.enlarge.toggled.connect(self.enlargeToggled)
        head = QHBoxLayout()
        head.setContentsMargins(0, 0, 0, 0)
        head.addWidget(self.title, 1)
        head.addWidget(self.enlarge)
        lay.addLayout(head)
        self.gl = None
        self.note = None
        self._segments: tuple = ()
        self._box = None
        self.data_points = np.zeros((0, 3))  # what the tick numbers keep clear of (see scene_points)
        self._framed = None                 # the grid extent the camera was last framed on
        ok, why = gl_context_available()
        if ok:
            try:
                self._make_gl()
            except Exception:  # noqa: BLE001 - the fallback below is always there
                log.exception("3-D view unavailable; using the 2-D projection")
                self.gl, why = None, "the OpenGL view could not be made (see the log)"
        if self.gl is None:
            self._make_fallback(why)
        body = self.gl if self.gl is not None else self.flat
        # it fills the panel, and the panel's own policy alone decides its share of a column (a layout
        # counts a panel holding an Expanding child as expanding, and gives it all the spare room)
        body.setSizePolicy(QSizePolicy.Policy.Ignored, QSizePolicy.Policy.Ignored)
        lay.addWidget(body, 1)
        self.setMinimumSize(120, 120)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)

    # -- building ------------------------------------------------------------------
    def _make_gl(self) -> None:
        import pyqtgraph.opengl as gl
        v = gl.GLViewWidget()
        v.setBackgroundColor(BACKGROUND)
        v.setCameraPosition(distance=2000, elevation=ELEVATION_DEG, azimuth=AZIMUTH_DEG)
        self.grid = gl.GLGridItem(color=(255, 255, 255, 40))
        self.grid.setSpacing(GRID_MM, GRID_MM)
        v.addItem(self.grid)
        self.axes = [gl.GLLinePlotItem(color=c, width=2, mode="lines", antialias=True) for c in AXIS_RGBA]
        self.ticks: list = []
        self.trace = gl.GLLinePlotItem(color=TRACE_RGBA, width=1, mode="lines", antialias=True)
        self.segments_item = gl.GLLinePlotItem(color=SEGMENT_RGBA, width=1.5, mode="lines", antialias=True)
        self.stick = gl.GLLinePlotItem(color=STICK_RGBA, width=3, mode="lines", antialias=True)
        self.control = gl.GLScatterPlotItem(color=CONTROL_RGBA, size=6, pxMode=True)
        self.markers = gl.GLScatterPlotItem(size=MARKER_PX, pxMode=True)
        for it in (*self.axes, self.trace, self.control, self.segments_item, self.stick, self.markers):
            v.addItem(it)
        self.markers.setGLOptions("translucent")
        self.gl = v
        self._relabel = QTimer(self)
        self._relabel.setSingleShot(True)
        self._relabel.setInterval(RELABEL_MS)
        self._relabel.timeout.connect(self.place_labels)
        v.installEventFilter(self)

    def _make_fallback(self, why: str) -> None:
        pw = pg.PlotWidget()
        pw.setBackground("w")
        pw.setAspectLocked(True)
        pw.hideAxis("left")
        pw.hideAxis("bottom")
        self.flat = pw
        self.trace2d = pw.plot(pen=pg.mkPen((90, 90, 90, 70), width=1), connect="finite")
        self.current2d = pg.PlotDataItem(pen=pg.mkPen("#d62728", width=3), symbol="o", symbolSize=6,
                                         symbolBrush="#d62728", symbolPen=None, antialias=True)
        pw.plotItem.vb.addItem(self.current2d, ignoreBounds=True)
        self.axes2d = pw.plot(pen=pg.mkPen("#888888", width=1), connect="pairs")
        self.note = QLabel(f"fixed oblique drawing: {why}, so no rotatable 3-D view")
        self.note.setWordWrap(True)
        self.note.setStyleSheet("color: #9a5a00; font-size: 8pt;")
        self.layout().addWidget(self.note)
        self.titles = FLAT_TITLES
        self.title.setText(self.titles[0])

    def resizeEvent(self, ev):  # noqa: N802 - Qt name
        super().resizeEvent(ev)
        self.fit_title()

    def fit_title(self) -> None:
        """The longest of the title's wordings that fits its row on one line (the last, shortest, else)."""
        width = self.title.width()
        self.title.ensurePolished()
        font = QFont(self.title.font())
        font.setBold(True)                            # measured bold throughout: never narrower than drawn
        fm = QFontMetricsF(font)
        for text in self.titles:
            if fm.horizontalAdvance(plain_text(text)) + 2 <= width:
                break
        if self.title.text() != text:
            self.title.setText(text)

    # -- data ----------------------------------------------------------------------
    def set_scene(self, trace: np.ndarray | None, control: np.ndarray | None = None, segments=(),
                  markers: np.ndarray | None = None) -> None:
        """``trace`` (N, 3) mm polyline with NaN breaks (the stick over the take), ``control`` (K, 3) mm
        control points of the calibration frame, ``segments`` tuples of 1-based markers,
        ``markers`` (S, M, 3) mm all samples (only their extent is used: the grid and axes cover them)."""
        self._segments = tuple(tuple(s) for s in segments)
        box = scene_box(trace, control, markers)
        self._box = box
        self.data_points = scene_points(trace, control, markers)
        if self.gl is None:
            q = oblique(np.asarray(trace, float).reshape(-1, 3)) if trace is not None else np.zeros((0, 2))
            self.trace2d.setData(q[:, 0], q[:, 1], connect="finite")
            self._fallback_axes(box)
            return
        self.trace.setData(pos=polyline_pairs(trace) if trace is not None else np.zeros((0, 3)))
        c = np.zeros((0, 3)) if control is None else np.asarray(control, float).reshape(-1, 3)
        self.control.setData(pos=c[np.isfinite(c).all(axis=1)])
        self._floor_and_axes(box)

    def _floor_and_axes(self, box) -> None:
        """The floor grid under the scene (100 mm squares, one square beyond it), the X/Y/Z axes from
        its corner and their names and numbers (:meth:`place_labels`); the camera framed on a new extent
        only (an unchanged one keeps the operator's zoom and pan: results refresh often while processing)."""
        extent = grid_extent(box)
        if self._framed is not None and np.allclose(self._framed, extent):
            return
        self._framed = extent
        x0, y0, z0, x1, y1, _z1 = extent
        self.grid.resetTransform()
        self.grid.setSize(x1 - x0, y1 - y0)
        self.grid.translate((x0 + x1) / 2, (y0 + y1) / 2, z0)
        for item, end in zip(self.axes, axis_ends(extent)):
            item.setData(pos=np.array([(x0, y0, z0), end]))
        frame_view(self.gl, extent)
        self.place_labels()

    def place_labels(self) -> None:
        """The axis names and tick numbers for the view's size and camera now (:func:`axis_labels`: as many
        numbers an axis as fit apart); again after every resize, zoom and turn (RELABEL_MS later)."""
        import pyqtgraph.opengl as gl
        if self.gl is None or self._framed is None:
            return
        for t in self.ticks:
            self.gl.removeItem(t)
        self.ticks = []
        font = QFont()
        font.setPointSize(TICK_FONT_PT)
        for k, text, xyz in axis_labels(self.gl, self._framed, text_box(font), data=self.data_points):
            name = text.endswith("(mm)")
            colour = _hexish(k) if name else (200, 200, 200, 255)
            self.ticks.append(gl.GLTextItem(pos=np.array(xyz, float), text=text, color=colour, font=font))
        for t in self.ticks:
            self.gl.addItem(t)

    def flush_labels(self) -> None:
        """Place the numbers now when a resize, zoom or turn waits for them (see :meth:`place_labels`)."""
        if self.gl is not None and self._relabel.isActive():
            self._relabel.stop()
            self.place_labels()

    def eventFilter(self, obj, event) -> bool:
        """The GL view resized, zoomed or turned: its numbers are placed again a moment later."""
        if obj is self.gl and event.type() in (QEvent.Type.Resize, QEvent.Type.Wheel,
                                               QEvent.Type.MouseButtonRelease):
            self._relabel.start()
        return False

    def _fallback_axes(self, box) -> None:
        if box is None:
            self.axes2d.setData([], [])
            return
        o = box[0]
        L = 150.0
        ends = np.array([o, o + [L, 0, 0], o, o + [0, L, 0], o, o + [0, 0, L]])
        q = oblique(ends)
        self.axes2d.setData(q[:, 0], q[:, 1], connect="pairs")

    def set_current(self, P: np.ndarray | None, stick: np.ndarray | None) -> None:
        """The cursor's sample: markers ``P`` (M, 3) mm (NaN: absent), ``stick`` (4, 3) mm or None."""
        P = np.zeros((0, 3)) if P is None else np.asarray(P, float).reshape(-1, 3)
        s = np.zeros((0, 3)) if stick is None else np.asarray(stick, float).reshape(-1, 3)
        if self.gl is None:
            q = oblique(s if len(s) else P)
            self.current2d.setData(q[:, 0], q[:, 1], connect="finite")
            return
        ok = np.isfinite(P).all(axis=1)
        colours = np.array([_rgba(MARKER_COLOURS[m % len(MARKER_COLOURS)]) for m in np.flatnonzero(ok)])
        self.markers.setData(pos=P[ok], color=colours.reshape(-1, 4) if len(colours) else (1, 1, 1, 1))
        self.stick.setData(pos=polyline_pairs(s))
        self.segments_item.setData(pos=segment_pairs(P, self._segments) if len(P) else np.zeros((0, 3)))

    # -- tests and screenshots ------------------------------------------------------
    def screen_position(self, xyz) -> tuple[float, float] | None:
        """Where object point ``xyz`` (mm) is drawn in the GL widget (device-independent px, y down)."""
        return None if self.gl is None else project(self.gl, xyz)


def _hexish(k: int):
    r, g, b, _a = AXIS_RGBA[k]
    return (int(r * 255), int(g * 255), int(b * 255), 255)
