"""Run by tests/gui/test_view3d.py in a child process under Xvfb (Qt's xcb platform, Mesa's
software renderer): draws a known scene in the 3-D view, grabs the GL frame buffer and prints
one JSON line — where each marker was expected on screen and whether its colour is there, and
whether each tick number and axis name is in the window's screenshot."""
from __future__ import annotations

import json
import sys

import numpy as np


def marker_seen(img, xy, colour, radius: int = 5, tol: float = 70.0) -> bool:
    """True when a pixel within ``radius`` of ``xy`` has (about) the marker's colour."""
    want = np.array([int(colour[i:i + 2], 16) for i in (1, 3, 5)], float)
    x0, y0 = int(round(xy[0])), int(round(xy[1]))
    for y in range(y0 - radius, y0 + radius + 1):
        for x in range(x0 - radius, x0 + radius + 1):
            if 0 <= x < img.width() and 0 <= y < img.height():
                c = img.pixelColor(x, y)
                if np.linalg.norm(np.array([c.red(), c.green(), c.blue()], float) - want) < tol:
                    return True
    return False


def text_seen(img, view, item, at, tol: float = 60.0) -> bool:
    """True when at least 3 pixels of the text item's colour lie in the box its text is drawn in
    (left-bottom aligned at its projected position; ``at``: the GL widget's corner in ``img``)."""
    from PySide6.QtGui import QFontMetrics
    want = np.array([item.color.red(), item.color.green(), item.color.blue()], float)
    x0, y0 = view.screen_position(item.pos)
    r = QFontMetrics(item.font).tightBoundingRect(item.text)
    dpr = img.devicePixelRatio()
    n = 0
    for y in range(int((at.y() + y0 - r.height() - 2) * dpr), int((at.y() + y0 + 3) * dpr)):
        for x in range(int((at.x() + x0 - 2) * dpr), int((at.x() + x0 + r.width() + 3) * dpr)):
            if 0 <= x < img.width() and 0 <= y < img.height():
                c = img.pixelColor(x, y)
                n += np.linalg.norm(np.array([c.red(), c.green(), c.blue()], float) - want) < tol
    return bool(n >= 3)


def main() -> int:
    from PySide6.QtWidgets import QApplication
    app = QApplication(sys.argv)
    from app.widgets.view3d import View3D, gl_context_available
    from app.workbench.overlays import MARKER_COLOURS
    ok, why = gl_context_available()
    if not ok:
        print(json.dumps({"skip": why}))
        return 0
    # the arm's seven markers (mm) well apart, and the demo's calibration frame
    P = np.array([[0, 0, 450], [0, 150, 450], [100, 300, 400], [250, 300, 150], [420, 250, 200],
                  [420, 350, 200], [560, 300, 180]], float)
    v = View3D()
    v.resize(480, 480)
    v.show()
    frame = np.array([[0, 0, 0], [600, 0, 0], [0, 600, 0], [600, 600, 0]], float)
    v.set_scene(P, frame, [(1, 2, 3), (3, 4), (4, 5, 6), (5, 6, 7)], P[None])
    out = {"renderer": why, "frames": []}
    for shift in (0.0, 120.0):
        Q = P + [0, 0, shift]
        v.set_current(Q, Q[[2, 3, 4, 6]])
        for _ in range(10):
            app.processEvents()
        img = v.gl.grabFramebuffer()
        dpr = img.devicePixelRatio()
        rows = []
        for m in range(7):
            xy = np.array(v.screen_position(Q[m])) * dpr
            rows.append({"marker": m + 1, "xy": xy.tolist(), "seen": marker_seen(img, xy, MARKER_COLOURS[m])})
        # the old place of marker 4 (the shift moves it off) must not keep its colour
        old = np.array(v.screen_position(P[3])) * dpr
        out["frames"].append({"shift": shift, "markers": rows, "size": [img.width(), img.height()],
                              "old4_seen": marker_seen(img, old, MARKER_COLOURS[3])})
    # the tick numbers and axis names: in the window's screenshot (grab_with_gl), where QWidget.grab loses them
    from app.widgets.view3d import grab_with_gl
    for _ in range(10):
        app.processEvents()
    shots = {"gl": grab_with_gl(v).toImage(), "plain": v.grab().toImage()}
    if len(sys.argv) > 1:                          # a place to look at the screenshot
        shots["gl"].save(sys.argv[1])
    at = v.gl.mapTo(v, v.gl.rect().topLeft())
    out["ticks"] = [{"text": t.text, **{k: text_seen(img, v, t, at) for k, img in shots.items()}} for t in v.ticks]
    # the operator zooms; new results over the same extent keep that zoom (only a new extent re-frames)
    v.gl.setCameraPosition(distance=777.0)
    v.set_scene(P + 1.0, frame, [(1, 2, 3)], P[None] + 1.0)
    out["zoom_kept"] = abs(v.gl.opts["distance"] - 777.0) < 1e-6
    v.set_scene(P * 3.0, frame, [], P[None] * 3.0)
    out["reframed"] = abs(v.gl.opts["distance"] - 777.0) > 1.0
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
