"""Residual gates: a 3-D point the cameras do not agree on is never used for angles.

Two gates, both settable (``TrialSpec.gate_px``, ``gate_mm``; CLI
``--gate-px``, ``--gate-mm``):

* ``residual_px`` — the RMS reprojection distance over the cameras used;
* ``residual_mm`` — the same distance carried to the point: each camera's
  reprojection distance times the size of a pixel at the point's distance
  from that camera (distance / principal distance), RMS over the cameras.
  It is how far the cameras' rays miss one another there, in the object's
  units, like QTM's 3-D residual.

The default ``residual_mm`` gate follows what the calibration can do
(:func:`calibration_gate_mm`): :data:`GATE_MULTIPLE` (3) times the
calibration's own control-point error in 3-D, never below
:data:`GATE_FLOOR_MM` (3 mm, QTM's default).  Three times: a point where the
cameras agree as well as they do on the calibration frame misses by about that
error, and more than three times it happens for well under 1 % of such points,
while a mislabelled or mismatched point misses by a marker spacing (tens of
mm).  The floor keeps a lab calibration of a tenth of a millimetre from
flagging points whose error is the detector's, not the calibration's.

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


GATE_MULTIPLE = 3.0       # the default mm gate: this many times the calibration's control-point error in 3-D ...
GATE_FLOOR_MM = 3.0       # ... and never below this


def _unit_scale(cals) -> float:
    units = {getattr(c, "units", "mm") for c in cals}
    return {"mm": 1.0, "cm": 10.0, "m": 1000.0}.get(units.pop() if len(units) == 1 else "mm", 1.0)


def control_point_error_mm(cals) -> tuple[float, str]:
    """(RMS error in mm, how it was measured) of the calibrations on their own control points.

    When the calibrations share their control points (the same names and
    3-D positions, one frame seen by every camera): those points triangulated
    from the cameras' calibration pixels against their known positions, RMS over
    the points (3-D distance).  Otherwise each camera's control-point RMS
    reprojection residual carried to the points (× distance / principal
    distance), RMS over the cameras.  NaN when neither is known."""
    from app.core.calib.triangulate import reconstruct

    scale = _unit_scale(cals)
    names = [list(getattr(c, "point_names", []) or []) for c in cals]
    common = sorted(set(names[0]).intersection(*names[1:])) if names and all(names) else []
    if len(common) >= 4:
        idx = [[n.index(k) for k in common] for n in names]
        xyz = [np.asarray(c.xyz, float)[i] for c, i in zip(cals, idx)]
        if all(np.allclose(x, xyz[0], atol=1e-6) for x in xyz[1:]):
            uv = np.stack([np.asarray(c.uv, float)[i] for c, i in zip(cals, idx)])[:, None]
            rec = reconstruct(list(cals), uv)
            d = np.linalg.norm(rec.xyz[0] - xyz[0], axis=-1)
            d = d[np.isfinite(d)]
            if len(d):
                return float(np.sqrt(np.mean(d ** 2)) * scale), \
                    f"{len(d)} shared control points triangulated from the calibration pixels"
    errs = []
    for c in cals:
        try:
            pose = c.pose
            f = float(np.mean(pose.principal_distance_px))
            dist = np.linalg.norm(np.asarray(c.xyz, float) - np.asarray(pose.position, float), axis=-1)
        except (ArmcapError, ValueError, np.linalg.LinAlgError, AttributeError):
            continue
        if len(dist) and f > 0 and np.isfinite(c.rms_px):
            errs.append(float(c.rms_px) * float(np.median(dist)) / f * scale)
    if errs:
        return float(np.sqrt(np.mean(np.square(errs)))), "each camera's control-point residual carried to the points"
    return float("nan"), "no control points in the calibrations"


def calibration_gate_mm(cals) -> tuple[float, str]:
    """(the default ``residual_mm`` gate, the sentence saying where it came from)."""
    err, how = control_point_error_mm(cals)
    if not np.isfinite(err):
        return GATE_FLOOR_MM, f"{GATE_FLOOR_MM:g} mm (the floor: the calibrations hold no control points)"
    gate = max(GATE_FLOOR_MM, GATE_MULTIPLE * err)
    which = "the floor" if gate == GATE_FLOOR_MM else f"{GATE_MULTIPLE:g} × the calibration's error"
    return round(gate, 3), (f"{gate:.2f} mm ({which}; the calibration's control-point error in 3-D is "
                            f"{err:.2f} mm: {how}; the gate is {GATE_MULTIPLE:g} × it, at least "
                            f"{GATE_FLOOR_MM:g} mm)")


def apply_gates(spec, cals, rec) -> dict:
    """``over (F, M)`` bool: points over either gate; ``residual_mm (F, M)``; the gates."""
    mm = residual_mm(cals, rec) * _unit_scale(cals)
    gate_px, gate_mm = float(spec.gate_px), float(spec.gate_mm)
    over = (np.nan_to_num(rec.residual_px, nan=0.0) > gate_px) | (np.nan_to_num(mm, nan=0.0) > gate_mm)
    over &= np.isfinite(rec.xyz).all(axis=-1)
    return {"over": over, "residual_mm": mm, "gate_px": gate_px, "gate_mm": gate_mm,
            "gate_mm_source": getattr(spec, "gate_source", "") or "given"}
