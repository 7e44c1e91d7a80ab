"""The 3-D view: OpenGL under Xvfb with Mesa's software renderer draws the markers where the
camera projects them and follows the cursor; without a GL context the oblique drawing says so."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _run_child() -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("ARMCAP_NO_GL", "QT_QPA_PLATFORM")}
    env.update(QT_QPA_PLATFORM="xcb", LIBGL_ALWAYS_SOFTWARE="1", PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "tests.gui.view3d_child"]
    if shutil.which("xvfb-run"):
        cmd = ["xvfb-run", "-a", "-s", "-screen 0 1024x768x24"] + cmd
    elif not os.environ.get("DISPLAY"):
        pytest.skip("no X server: neither xvfb-run nor a DISPLAY to make an OpenGL context on")
    p = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    if p.returncode != 0:
        if "platform plugin" in p.stderr:
            line = next((s for s in p.stderr.splitlines() if "needed" in s or "Could not load" in s), "")
            pytest.skip(f"Qt's xcb platform cannot load under Xvfb, so no OpenGL context: {line.strip()}")
        raise AssertionError(f"the 3-D child failed ({p.returncode}):\n{p.stderr[-3000:]}")
    got = json.loads(p.stdout.strip().splitlines()[-1])
    if "skip" in got:
        pytest.skip(f"no OpenGL context can be made under Xvfb: {got['skip']}")
    return got


@pytest.mark.slow
def test_gl_view_draws_markers_where_projected_and_follows_the_frame():
    got = _run_child()
    first, moved = got["frames"]
    w, h = first["size"]
    for frame in (first, moved):
        for row in frame["markers"]:
            x, y = row["xy"]
            assert 0 <= x < w and 0 <= y < h, row
            assert row["seen"], f"marker {row['marker']} not drawn at its projection {row['xy']} ({got['renderer']})"
    # 120 mm up moves every marker on screen, and marker 4's old place is empty
    assert all(abs(a["xy"][1] - b["xy"][1]) > 10 for a, b in zip(first["markers"], moved["markers"]))
    assert first["old4_seen"] and not moved["old4_seen"]
    assert got["zoom_kept"] and got["reframed"]          # refreshed results keep the operator's zoom
    # every tick number and axis name is in the view and in the screenshot (--screenshot draws the GL view from
    # its framebuffer; QWidget.grab alone loses the text)
    assert len(got["ticks"]) >= 6 and {"X (mm)", "Y (mm)", "Z (mm)"} <= {t["text"] for t in got["ticks"]}
    assert all(t["gl"] for t in got["ticks"]), [t["text"] for t in got["ticks"] if not t["gl"]]


def test_without_gl_the_oblique_drawing_says_why(qtbot):
    # the GUI tests run with ARMCAP_NO_GL=1 (conftest): the fallback, with its note
    from app.widgets.view3d import View3D, gl_context_available
    ok, why = gl_context_available()
    assert not ok and why
    v = View3D()
    qtbot.addWidget(v)
    v.show()
    assert v.gl is None and v.note is not None and v.note.isVisible()
    assert why in v.note.text()
    P = np.array([[0, 0, 0], [100, 0, 0], [100, 100, 0], [100, 100, 100]], float)
    v.set_scene(P, None, (), P[None])
    v.set_current(P, P)
    assert len(v.current2d.xData) == 4


def test_stick_planes_span_the_data_with_equal_aspect(qtbot, window, study_src):
    from app.widgets.plots import PLANES
    from tests.gui.conftest import open_and_wait
    win = open_and_wait(qtbot, window, study_src, frame=30)
    tr = win.sticks.traces[0]
    qtbot.waitUntil(lambda: tr.xData is not None and len(tr.xData) > 0, timeout=5000)
    xyz = win.state.results.xyz.reshape(-1, 3)
    for (title, a, b, *_), pw in zip(PLANES, win.sticks.plots):
        (x0, x1), (y0, y1) = pw.plotItem.vb.viewRange()
        for lo, hi, k in ((x0, x1, a), (y0, y1, b)):
            d = xyz[:, k][np.isfinite(xyz[:, k])]
            span = d.max() - d.min()
            assert lo <= d.min() and hi >= d.max(), title
            assert (hi - lo) < span + 0.5 * max(span, 100.0) + 100.0, (title, lo, hi, d.min(), d.max())
        vb = pw.plotItem.vb
        mm_per_px_x = (x1 - x0) / vb.width()
        mm_per_px_y = (y1 - y0) / vb.height()
        assert mm_per_px_x == pytest.approx(mm_per_px_y, rel=0.02), title


def test_axis_ticks_are_few_enough_to_stay_apart():
    """At most MAX_TICKS numbers an axis whatever its length (the 200 mm ticks of a 1.2 m axis ran
    together as "200600"), none at the corner for Y and Z, none beside the axis name at the far end."""
    from app.widgets.view3d_labels import MAX_TICKS, axis_ticks, tick_step
    for span in (150.0, 480.0, 1200.0, 2600.0, 9000.0, 60000.0):
        for start in (-700.0, 0.0, 300.0):
            ticks = axis_ticks(start, start + span, skip_start=True)
            step = tick_step(span)
            assert 1 <= len(ticks) <= MAX_TICKS, (span, start, ticks)
            assert all(b - a == step for a, b in zip(ticks, ticks[1:]))
            assert all(t >= start + 0.5 * step - 1e-9 and t <= start + span - 0.5 * step + 1e-9 for t in ticks)
    assert tick_step(1200.0) == 500.0 and axis_ticks(-100.0, 1100.0, False) == [0.0, 500.0]


def _scene_boxes():
    """The demo's calibration frame with the arm of generalisation takes drawn with their seeds, and the arm alone."""
    from app.core.synthetic.arm import markers_from_angles
    from app.core.synthetic.demo import control_points
    from app.core.synthetic.generalisation import draw_params, make_motion, make_subject
    from app.widgets.view3d import scene_box
    _names, frame = control_points()
    boxes = []
    from app.core.synthetic.generalisation import FIXED_SEEDS
    for variant in ("baseline", "small_subject", "large_subject", "combing", "wide_up"):
        rng = np.random.default_rng(FIXED_SEEDS[variant])
        p = draw_params(variant, rng)
        subject = make_subject(p)
        P = markers_from_angles(subject, make_motion(p, subject, 0, rng))
        boxes += [scene_box(P, frame), scene_box(P)]
    return boxes


@pytest.mark.qt_log_ignore("QOpenGLWidget is not supported on this platform", extend=True)
@pytest.mark.parametrize("size", [(150, 300), (185, 370), (230, 370), (320, 420), (700, 640), (1000, 800)])
def test_tick_numbers_never_overlap_at_any_width(qtbot, size):
    """The numbers an axis gets follow the view's pixel size: in the narrow column beside the videos (about
    185 px; "200" used to sit over "0" at the corner) as in the large pane, and after the operator turns the
    view, every number is drawn inside the view and clear of every other number and axis name, as
    GLTextItem paints it (left end of the base line at the projected point).  The camera is the real
    pyqtgraph GLViewWidget's (its matrices need no GL context)."""
    import pyqtgraph.opengl as gl
    from PySide6.QtGui import QFont, QFontMetricsF
    from app.widgets.view3d import AZIMUTH_DEG, ELEVATION_DEG, TICK_FONT_PT, grid_extent
    from app.widgets.view3d_labels import axis_labels, axis_ticks, frame_view, project, text_box
    w, h = size
    font = QFont()
    font.setPointSize(TICK_FONT_PT)
    fm = QFontMetricsF(font)
    for box in _scene_boxes():
        extent = grid_extent(box)
        for elevation, azimuth in ((ELEVATION_DEG, AZIMUTH_DEG), (ELEVATION_DEG, -20.0), (45.0, -110.0), (12.0, 30.0)):
            view = gl.GLViewWidget()
            view.resize(w, h)
            view.setCameraPosition(distance=2000, elevation=elevation, azimuth=azimuth)
            frame_view(view, extent)
            labels = axis_labels(view, extent, text_box(font))
            rects = []
            for k, text, xyz in labels:
                x, y = project(view, xyz)
                r = fm.tightBoundingRect(text).translated(x, y)
                rects.append((k, text, r))
            numbers = [(k, t, r) for k, t, r in rects if not t.endswith("(mm)")]
            where = (size, elevation, azimuth, [round(float(v)) for v in extent])
            for k, t, r in numbers:
                assert r.left() >= 0 and r.top() >= 0 and r.right() <= w and r.bottom() <= h, (where, t)
                for k2, t2, r2 in rects:
                    if r2 is not r:
                        assert not r.intersects(r2), (where, f"{'XYZ'[k]} {t}", f"{'XYZ'[k2]} {t2}")
            per_axis = [[float(t) for k, t, _r in numbers if k == a] for a in range(3)]
            if (elevation, azimuth) == (ELEVATION_DEG, AZIMUTH_DEG):   # as a trial opens, from 150 px up:
                assert per_axis[0] and per_axis[2], where     # X and Z numbered at least
            for a, vals in enumerate(per_axis):                # numbers of an axis are one step apart, on its span
                start, stop = extent[a], extent[a + 3]
                assert all(start - 1e-6 <= v <= stop for v in vals), (where, a, vals)
                if len(vals) > 1:
                    assert len(set(np.round(np.diff(vals), 6))) == 1, (where, a, vals)
            if (w, elevation, azimuth) == (1000, ELEVATION_DEG, AZIMUTH_DEG):   # the large pane: X and Y in full
                for a in (0, 1):
                    assert per_axis[a] == axis_ticks(extent[a], extent[a + 3], skip_start=a > 0), (where, a)
