"""The camera offset from the tracks' geometry, drawn: the residual curve over the candidate offsets.

:class:`GeometryCurve` reads the ``geometry`` block of a processed trial's
``sync.json`` (docs/FORMATS.md; written by :mod:`app.core.sync.geometry`) and
draws the median triangulation residual of the moving markers per candidate
camera-2 offset, the chosen offset (green) and the runner-up (amber), any
rival minima of periodic motion (open circles), and says the method, the
offset with its fraction, the confidence and the evidence in a few lines
(:func:`geometry_lines`).  Offsets counted in fields (interlaced footage paired
at field rate) are drawn and said in fields.
"""
from __future__ import annotations

import math

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt

CURVE_PEN = "#4363d8"
CHOSEN = "#1a7f37"
RUNNER_UP = "#9a6700"


def geometry_block(sync: dict) -> dict:
    """The ``geometry`` block of a ``sync.json`` that holds a curve ({} when there is none)."""
    g = (sync or {}).get("geometry") or {}
    return g if g.get("curve_px") and len(g.get("lag_range") or []) == 2 else {}


def geometry_curve(g: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(lags, residual_px)`` of a geometry block's curve; lags not scored (None) left out."""
    lo, hi = (int(x) for x in g["lag_range"])
    lags = np.arange(lo, hi + 1)
    res = np.array([math.nan if x is None else float(x) for x in g["curve_px"]], float)
    n = min(len(lags), len(res))
    lags, res = lags[:n], res[:n]
    ok = np.isfinite(res)
    return lags[ok], res[ok]


def unit(g: dict) -> str:
    """What the block's lags count: ``fields`` or ``frames``."""
    return "fields" if g.get("unit") == "fields" else "frames"


def geometry_lines(sync: dict) -> list[str]:
    """The offset from the geometry in a few lines of rich text (empty when ``sync`` has none)."""
    g = (sync or {}).get("geometry") or {}
    if not g:
        return []
    u = unit(g)
    if g.get("offset") is None:
        return [f"track geometry ({g.get('tracks', 'tracks')}): no offset - " + "; ".join(g.get("reasons") or [])]
    decided = sync.get("decided_by") == "track-geometry"
    out = [f"method: <b>{g.get('method', 'track-geometry')}</b> ({g.get('tracks', 'tracks')})"
           + ("" if decided else " - not used: the motion score decided the offset")]
    exact = sync.get("offset_exact", g.get("offset_exact"))
    sub = sync.get("subframe") or {}
    frac = sub.get("value", g.get("subframe"))
    text = f"offset <b>{g['offset']}</b> {u}"
    if frac is not None:
        spread = sub.get("spread", g.get("subframe_spread"))
        text += f", fraction {float(frac):+.2f}" + ("" if spread is None else f" ± {float(spread):.2f}")
        if exact is not None:
            text += f" → {float(exact):+.2f} {u}" + ("" if sub.get("used", True) else " (fraction not used)")
    text += f" · confidence: <b>{g.get('verdict', '?')}</b>"
    if g.get("chosen_by") and g["chosen_by"] != "geometry":
        text += f" (chosen by the {g['chosen_by']})"
    out.append(text)
    ru = g.get("runner_up") or {}
    if ru.get("lag") is not None and g.get("residual_px") is not None:
        out.append(f"median residual {g['residual_px']:.2f} px; runner-up {ru['lag']} at "
                   f"{ru['residual_px']:.2f} px (×{g.get('ratio') or float('nan'):.1f})")
    if g.get("periodic"):
        out.append("periodic motion: minima at " + ", ".join(str(m["lag"]) for m in g.get("minima") or [])
                   + (f" (about {g['period']:g} {u} apart)" if g.get("period") else ""))
    if sub.get("why"):
        out.append(f"fraction of a frame: {sub['why']}")
    fields = sync.get("fields") or {}
    if fields.get("offset_fields") is not None:
        out.append(f"fields: camera 2 is {fields['offset_fields']} fields from camera 1"
                   + (" (odd: the 3-D pairs each field with the other camera's field of the same instant)"
                      if fields.get("odd") else ""))
    out += [f"· {r}" for r in g.get("reasons") or []]
    return out


class GeometryCurve(pg.PlotWidget):
    """The residual curve of the offset from the geometry, its chosen offset and runner-up."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self.setObjectName("geometryCurve")
        self.setMinimumHeight(180)
        self.setLabel("left", "median residual (px)")
        self.setLabel("bottom", "camera-2 offset (frames)")
        self.setTitle("track geometry: the moving markers' triangulation residual per offset")
        self.showGrid(x=True, y=True, alpha=0.3)
        self.getAxis("left").enableAutoSIPrefix(False)
        self.getAxis("bottom").enableAutoSIPrefix(False)
        self.addLegend(offset=(-10, 10))
        self.curve = None
        self.chosen = None
        self.runner_up = None
        self.setVisible(False)

    def show_sync(self, sync: dict) -> bool:
        """Draw the geometry curve of ``sync`` (a ``sync.json`` dict); hidden when it has none."""
        self.clear()
        self.curve = self.chosen = self.runner_up = None
        g = geometry_block(sync)
        lags, res = geometry_curve(g) if g else (np.zeros(0), np.zeros(0))
        self.setVisible(bool(len(lags)))
        if not len(lags):
            return False
        u = unit(g)
        self.setLabel("bottom", f"camera-2 offset ({u})")
        self.curve = self.plot(lags, res, pen=pg.mkPen(CURVE_PEN, width=2), name="residual per offset")
        at = dict(zip(lags.tolist(), res.tolist()))
        rivals = [m["lag"] for m in g.get("minima") or [] if m["lag"] not in (g.get("offset"),) and m["lag"] in at]
        if rivals:
            self.plot(rivals, [at[m] for m in rivals], pen=None, symbol="o", symbolSize=9, symbolBrush=None,
                      symbolPen=pg.mkPen(RUNNER_UP, width=1.5), name="other minima")
        ru = (g.get("runner_up") or {}).get("lag")
        if ru is not None and ru in at:
            self.runner_up = self.plot([ru], [at[ru]], pen=None, symbol="t", symbolSize=12, symbolBrush=RUNNER_UP,
                                       name=f"runner-up {ru}")
        off = g.get("offset")
        if off is not None and off in at:
            self.chosen = self.plot([off], [at[off]], pen=None, symbol="o", symbolSize=12, symbolBrush=CHOSEN,
                                    name=f"chosen {off} ({g.get('verdict', '?')})")
            self.addItem(pg.InfiniteLine(pos=off, angle=90, pen=pg.mkPen(CHOSEN, width=1, style=Qt.PenStyle.DashLine)))
        return True


__all__ = ["GeometryCurve", "geometry_block", "geometry_curve", "geometry_lines"]
