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


CHUNK = 8192   # points per block: keeps the temporaries in cache (≈3× faster than one pass)


def reconstruct(calibrations, uv: np.ndarray) -> Reconstruction:
    """Least-squares 3-D points from C cameras.

    calibrations: sequence of C :class:`~app.core.calibration.Calibration`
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
    X = np.empty(N); Y = np.empty(N); Z = np.empty(N)
    resid = np.empty(N); n_cam = np.empty(N, np.int16); reason = np.empty(N, np.int8)
    per_cam = np.empty((C, N))
    for s0 in range(0, N, CHUNK):
        sl = slice(s0, min(N, s0 + CHUNK))
        X[sl], Y[sl], Z[sl], resid[sl], n_cam[sl], reason[sl], per_cam[:, sl] = _block(
            L, [(u[sl], v[sl]) for u, v in flat])
    xyz = np.stack([X, Y, Z], axis=-1).reshape(F, M, 3)
    return Reconstruction(xyz=xyz, residual_px=resid.reshape(F, M), n_cameras=n_cam.reshape(F, M),
                          reason=reason.reshape(F, M), per_camera_px=per_cam.reshape(C, F, M))


def _block(L, pix):
    """Reconstruct one block of points: ``pix`` = per camera (u (n,), v (n,))
    already distortion-corrected.  Component-first arrays throughout."""
    C = len(pix)
    N = len(pix[0][0])
    a00 = np.zeros(N); a01 = np.zeros(N); a02 = np.zeros(N)
    a11 = np.zeros(N); a12 = np.zeros(N); a22 = np.zeros(N)
    b0 = np.zeros(N); b1 = np.zeros(N); b2 = np.zeros(N)
    n_cam = np.zeros(N, np.int16)
    us, vs, oks = [], [], []
    for c in range(C):
        u, v = pix[c]
        ok = np.isfinite(u) & np.isfinite(v)
        u0 = np.where(ok, u, 0.0)
        v0 = np.where(ok, v, 0.0)
        l = L[c]
        for coord, row0, t in ((u0, 0, 3), (v0, 4, 7)):
            x = np.where(ok, l[row0] - l[8] * coord, 0.0)
            y = np.where(ok, l[row0 + 1] - l[9] * coord, 0.0)
            z = np.where(ok, l[row0 + 2] - l[10] * coord, 0.0)
            b = np.where(ok, coord - l[t], 0.0)
            a00 += x * x; a01 += x * y; a02 += x * z
            a11 += y * y; a12 += y * z; a22 += z * z
            b0 += x * b; b1 += y * b; b2 += z * b
        n_cam += ok
        us.append(u); vs.append(v); oks.append(ok)
    X, Y, Z = _solve_sym3(a00, a01, a02, a11, a12, a22, b0, b1, b2)
    reason = np.where(n_cam < 2, REASON_FEW_CAMERAS, REASON_OK)
    bad = ~(np.isfinite(X) & np.isfinite(Y) & np.isfinite(Z)) & (reason == REASON_OK)
    reason = np.where(bad, REASON_SINGULAR, reason)
    gone = reason != REASON_OK
    X[gone] = np.nan; Y[gone] = np.nan; Z[gone] = np.nan
    # Reprojection residuals in each camera's (distortion-corrected) image.
    per_cam = np.empty((C, N))
    ssum = np.zeros(N)
    for c in range(C):
        l = L[c]
        with np.errstate(invalid="ignore", divide="ignore"):
            inv = 1.0 / (l[8] * X + l[9] * Y + l[10] * Z + 1.0)
            du = (l[0] * X + l[1] * Y + l[2] * Z + l[3]) * inv - us[c]
            dv = (l[4] * X + l[5] * Y + l[6] * Z + l[7]) * inv - vs[c]
        d2 = du * du + dv * dv
        per_cam[c] = np.sqrt(d2)
        ssum += np.where(oks[c], d2, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        resid = np.sqrt(ssum / np.maximum(n_cam, 1))
    resid[gone] = np.nan
    return X, Y, Z, resid, n_cam, reason, per_cam


def _solve_sym3(a, b_, c, e, f, i, r0, r1, r2):
    """Batched solve of the symmetric 3 × 3 systems [[a b c][b e f][c f i]] x = r
    by the adjugate (flat arrays).  Rows with a negligible determinant give NaN."""
    C00 = e * i - f * f
    C01 = c * f - b_ * i
    C02 = b_ * f - c * e
    C11 = a * i - c * c
    C12 = b_ * c - a * f
    C22 = a * e - b_ * b_
    det = a * C00 + b_ * C01 + c * C02
    tr = a + e + i
    ok = np.abs(det) > 1e-12 * tr * tr * tr
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(ok, 1.0 / det, np.nan)
    x = (C00 * r0 + C01 * r1 + C02 * r2) * inv
    y = (C01 * r0 + C11 * r1 + C12 * r2) * inv
    z = (C02 * r0 + C12 * r1 + C22 * r2) * inv
    return x, y, z
