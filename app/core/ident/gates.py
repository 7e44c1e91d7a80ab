"""Residual gates: a 3-D point the cameras do not agree on is never used for angles.

Two gates, both settable (``TrialSpec.gate_px``, ``gate_mm``; CLI
``--gate-px``, ``--gate-mm``):

* ``residual_px`` — the RMS reprojection distance over the cameras used;
* ``residual_mm`` — the same distance carried to the point: each camera's
  reprojection distance times the size of a pixel at the point's distance
  from that camera (distance / principal distance), RMS over the cameras.
  It is how far the cameras' rays miss one another there, in the object's
  units, like QTM's 3-D residual (3 mm by default).

Points over a gate stay in ``points3d.csv`` (flagged ``over_gate``) and are
left out of the angles.
"""
from __future__ import annotations

import numpy as np

from app.core.errors import ArmcapError


def residual_mm(cals, rec) -> np.ndarray:
    """(F, M) the residual at each point, in the calibrations' units (NaN where unknown)."""
    F, M = rec.xyz.shape[:2]
    acc = np.zeros((F, M))
    n = np.zeros((F, M))
    for c, cal in enumerate(cals):
        try:
            pose = cal.pose
            centre = np.asarray(pose.position, float)
            f = float(np.mean(pose.principal_distance_px))
        except (ArmcapError, ValueError, np.linalg.LinAlgError, AttributeError):
            continue                           # a calibration without a recoverable pose: no mm gate from it
        if not (np.isfinite(centre).all() and f > 0):
            continue
        dist = np.linalg.norm(rec.xyz - centre, axis=-1)
        d = rec.per_camera_px[c] * dist / f
        ok = np.isfinite(d)
        acc[ok] += d[ok] ** 2
        n[ok] += 1
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.sqrt(acc / n)
    out[n == 0] = np.nan
    return out


def apply_gates(spec, cals, rec) -> dict:
    """``over (F, M)`` bool: points over either gate; ``residual_mm (F, M)``; the gates."""
    mm = residual_mm(cals, rec)
    units = {getattr(c, "units", "mm") for c in cals}
    scale = {"mm": 1.0, "cm": 10.0, "m": 1000.0}.get(units.pop() if len(units) == 1 else "mm", 1.0)
    mm = mm * scale
    gate_px, gate_mm = float(spec.gate_px), float(spec.gate_mm)
    over = (np.nan_to_num(rec.residual_px, nan=0.0) > gate_px) | (np.nan_to_num(mm, nan=0.0) > gate_mm)
    over &= np.isfinite(rec.xyz).all(axis=-1)
    return {"over": over, "residual_mm": mm, "gate_px": gate_px, "gate_mm": gate_mm}
