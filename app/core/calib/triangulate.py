"""3-D reconstruction from N ≥ 2 calibrated cameras (SPEC §3).

Each camera that sees a marker contributes two linear equations::

    (L1 − L9 u) X + (L2 − L10 u) Y + (L3 − L11 u) Z = u − L4
    (L5 − L9 v) X + (L6 − L10 v) Y + (L7 − L11 v) Z = v − L8

(u, v being the camera's pixels after its calibration's distortion
correction).  The 2C × 3 system is solved in the least-squares sense for all
frames and markers at once — no Python loop over points.  A marker seen by
fewer than two cameras in a frame gets NaN and the reason
``REASON_FEW_CAMERAS``; nothing is ever made up.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

REASON_OK = 0
REASON_FEW_CAMERAS = 1       # seen by fewer than two cameras
REASON_SINGULAR = 2          # rays (nearly) parallel: no unique intersection
REASON_NAMES = {REASON_OK: "", REASON_FEW_CAMERAS: "seen by fewer than 2 cameras",
                REASON_SINGULAR: "camera rays nearly parallel"}


@dataclass
class Reconstruction:
    """Result of :func:`reconstruct`.

    xyz          (F, M, 3) object units of the calibrations; NaN where unknown
    residual_px  (F, M) RMS over the cameras used of the reprojection distance
    n_cameras    (F, M) int, cameras that saw the point
    reason       (F, M) int, REASON_* code (0 where a point exists)
    per_camera_px (C, F, M) each camera's reprojection distance (NaN if unused)
    """
    xyz: np.ndarray
    residual_px: np.ndarray
    n_cameras: np.ndarray
    reason: np.ndarray
    per_camera_px: np.ndarray


def _L_matrix(calibrations) -> np.ndarray:
    return np.stack([np.asarray(c.L if hasattr(c, "L") else c, dtype=float) for c in calibrations])


def reconstruct(calibrations, uv: np.ndarray) -> Reconstruction:
    """Least-squares 3-D points from C cameras.

    calibrations: sequence of C :class:`~app.core.calib.calibration.Calibration`
        (or plain (11,) L arrays); a calibration's distortion model is honoured.
    uv: (C, F, M, 2) observed pixels, NaN where a camera has no point.
    Returns a :class:`Reconstruction`.
    """
    uv = np.asarray(uv, dtype=float)
    if uv.ndim != 4 or uv.shape[-1] != 2:
        raise ValueError(f"uv must be (C, F, M, 2), got {uv.shape}")
    C, F, M = uv.shape[:3]
    if len(calibrations) != C:
        raise ValueError(f"{len(calibrations)} calibrations for {C} cameras")
    L = _L_matrix(calibrations)                          # (C, 11)
    N = F * M
    flat = []
    for c, cal in enumerate(calibrations):
        pts = uv[c].reshape(N, 2)
        if hasattr(cal, "correct") and getattr(cal, "distortion", None) is not None:
            pts = cal.correct(pts)
        flat.append((np.ascontiguousarray(pts[:, 0]), np.ascontiguousarray(pts[:, 1])))
    U = np.ascontiguousarray(np.stack([u for u, _ in flat])) if C else np.zeros((0, N))
    V = np.ascontiguousarray(np.stack([v for _, v in flat])) if C else np.zeros((0, N))
    X, Y, Z, resid, n_cam, reason, per_cam = _solve(np.ascontiguousarray(L), U, V)
    xyz = np.stack([X, Y, Z], axis=-1).reshape(F, M, 3)
    return Reconstruction(xyz=xyz, residual_px=resid.reshape(F, M), n_cameras=n_cam.reshape(F, M),
                          reason=reason.reshape(F, M), per_camera_px=per_cam.reshape(C, F, M))


def _solve_py(L, U, V):
    """Every point's least-squares solve: ``U, V (C, N)`` distortion-corrected
    pixels (NaN = not seen).  Per point the 3 × 3 normal equations of the
    seeing cameras are accumulated and solved by the adjugate (a negligible
    determinant: REASON_SINGULAR), then the reprojection distances.  A plain
    loop compiled by numba (a few ns per point; the same code runs for one
    sample in the tracking loop and for a whole study)."""
    C, N = U.shape
    X = np.full(N, np.nan)
    Y = np.full(N, np.nan)
    Z = np.full(N, np.nan)
    resid = np.full(N, np.nan)
    n_cam = np.zeros(N, np.int16)
    reason = np.zeros(N, np.int8)
    per_cam = np.full((C, N), np.nan)
    for i in range(N):
        a00 = a01 = a02 = a11 = a12 = a22 = b0 = b1 = b2 = 0.0
        n = 0
        for c in range(C):
            u, v = U[c, i], V[c, i]
            if not (np.isfinite(u) and np.isfinite(v)):
                continue
            n += 1
            for coord, r0, t in ((u, 0, 3), (v, 4, 7)):
                x = L[c, r0] - L[c, 8] * coord
                y = L[c, r0 + 1] - L[c, 9] * coord
                z = L[c, r0 + 2] - L[c, 10] * coord
                b = coord - L[c, t]
                a00 += x * x
                a01 += x * y
                a02 += x * z
                a11 += y * y
                a12 += y * z
                a22 += z * z
                b0 += x * b
                b1 += y * b
                b2 += z * b
        n_cam[i] = n
        if n < 2:
            reason[i] = REASON_FEW_CAMERAS
            continue
        c00 = a11 * a22 - a12 * a12
        c01 = a02 * a12 - a01 * a22
        c02 = a01 * a12 - a02 * a11
        c11 = a00 * a22 - a02 * a02
        c12 = a01 * a02 - a00 * a12
        c22 = a00 * a11 - a01 * a01
        det = a00 * c00 + a01 * c01 + a02 * c02
        tr = a00 + a11 + a22
        if not abs(det) > 1e-12 * tr * tr * tr:
            reason[i] = REASON_SINGULAR
            continue
        inv = 1.0 / det
        px = (c00 * b0 + c01 * b1 + c02 * b2) * inv
        py = (c01 * b0 + c11 * b1 + c12 * b2) * inv
        pz = (c02 * b0 + c12 * b1 + c22 * b2) * inv
        if not (np.isfinite(px) and np.isfinite(py) and np.isfinite(pz)):
            reason[i] = REASON_SINGULAR
            continue
        X[i], Y[i], Z[i] = px, py, pz
        ssum = 0.0
        for c in range(C):
            w = 1.0 / (L[c, 8] * px + L[c, 9] * py + L[c, 10] * pz + 1.0)
            du = (L[c, 0] * px + L[c, 1] * py + L[c, 2] * pz + L[c, 3]) * w - U[c, i]
            dv = (L[c, 4] * px + L[c, 5] * py + L[c, 6] * pz + L[c, 7]) * w - V[c, i]
            d2 = du * du + dv * dv
            per_cam[c, i] = np.sqrt(d2)
            if np.isfinite(d2):
                ssum += d2
        resid[i] = np.sqrt(ssum / n)
    return X, Y, Z, resid, n_cam, reason, per_cam


try:
    from numba import njit as _njit
    _solve = _njit(cache=True, nogil=True)(_solve_py)
except ImportError:                                  # pragma: no cover - numba is a dependency
    _solve = _solve_py
