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

    calibrations: sequence of C :class:`~app.core.calibration.Calibration`
        (or plain (11,) L arrays); a calibration's distortion model is honoured.
    uv: (C, F, M, 2) observed pixels, NaN where a camera has no point.
    Returns a :class:`Reconstruction`.
    """
    uv = np.asarray(uv, dtype=float)
    if uv.ndim != 4 or uv.shape[-1] != 2:
        raise ValueError(f"uv must be (C, F, M, 2), got {uv.shape}")
    C = uv.shape[0]
    if len(calibrations) != C:
        raise ValueError(f"{len(calibrations)} calibrations for {C} cameras")
    # Distortion correction, camera by camera (vectorised over F, M).
    corr = np.empty_like(uv)
    for c, cal in enumerate(calibrations):
        corr[c] = cal.correct(uv[c]) if hasattr(cal, "correct") else uv[c]
    L = _L_matrix(calibrations)                          # (C, 11)
    u = corr[..., 0]
    v = corr[..., 1]                                     # (C, F, M)
    valid = np.isfinite(u) & np.isfinite(v)
    w = valid.astype(float)
    u0 = np.where(valid, u, 0.0)
    v0 = np.where(valid, v, 0.0)
    Lc = L[:, None, None, :]                             # broadcast over F, M
    # Rows of the design matrix: (C, F, M, 3) for the u and v equations.
    au = np.stack([Lc[..., 0] - Lc[..., 8] * u0, Lc[..., 1] - Lc[..., 9] * u0, Lc[..., 2] - Lc[..., 10] * u0], -1)
    av = np.stack([Lc[..., 4] - Lc[..., 8] * v0, Lc[..., 5] - Lc[..., 9] * v0, Lc[..., 6] - Lc[..., 10] * v0], -1)
    bu = (u0 - Lc[..., 3]) * w
    bv = (v0 - Lc[..., 7]) * w
    au *= w[..., None]
    av *= w[..., None]
    # Normal equations summed over cameras: (F, M, 3, 3) and (F, M, 3).
    AtA = np.einsum("cfmi,cfmj->fmij", au, au) + np.einsum("cfmi,cfmj->fmij", av, av)
    Atb = np.einsum("cfmi,cfm->fmi", au, bu) + np.einsum("cfmi,cfm->fmi", av, bv)
    n_cam = valid.sum(axis=0)
    xyz = _solve3(AtA, Atb)
    reason = np.where(n_cam < 2, REASON_FEW_CAMERAS, REASON_OK)
    bad = ~np.all(np.isfinite(xyz), axis=-1) & (reason == REASON_OK)
    reason = np.where(bad, REASON_SINGULAR, reason)
    xyz[reason != REASON_OK] = np.nan
    # Reprojection residuals in the (distortion-corrected) image of each camera.
    X, Y, Z = xyz[..., 0], xyz[..., 1], xyz[..., 2]
    den = L[:, 8, None, None] * X + L[:, 9, None, None] * Y + L[:, 10, None, None] * Z + 1.0
    pu = (L[:, 0, None, None] * X + L[:, 1, None, None] * Y + L[:, 2, None, None] * Z + L[:, 3, None, None]) / den
    pv = (L[:, 4, None, None] * X + L[:, 5, None, None] * Y + L[:, 6, None, None] * Z + L[:, 7, None, None]) / den
    d2 = (pu - u) ** 2 + (pv - v) ** 2                   # NaN where the camera has no point
    per_cam = np.sqrt(d2)
    with np.errstate(invalid="ignore", divide="ignore"):
        resid = np.sqrt(np.nansum(np.where(valid, d2, 0.0), axis=0) / np.maximum(n_cam, 1))
    resid[reason != REASON_OK] = np.nan
    return Reconstruction(xyz=xyz, residual_px=resid, n_cameras=n_cam.astype(np.int16), reason=reason.astype(np.int8),
                          per_camera_px=per_cam)


def _solve3(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Batched 3 × 3 solve by the adjugate (fast, exact for well-posed rows).

    A (..., 3, 3) symmetric positive semi-definite, b (..., 3).  Rows whose
    determinant is negligible against the matrix scale return NaN.
    """
    a, b_, c = A[..., 0, 0], A[..., 0, 1], A[..., 0, 2]
    e, f = A[..., 1, 1], A[..., 1, 2]
    i = A[..., 2, 2]
    # cofactors of the symmetric matrix [[a b c][b e f][c f i]]
    C00 = e * i - f * f
    C01 = c * f - b_ * i
    C02 = b_ * f - c * e
    C11 = a * i - c * c
    C12 = b_ * c - a * f
    C22 = a * e - b_ * b_
    det = a * C00 + b_ * C01 + c * C02
    scale = (a + e + i) ** 3
    ok = np.abs(det) > 1e-12 * np.abs(scale)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / np.where(ok, det, np.nan)
        x = (C00 * b[..., 0] + C01 * b[..., 1] + C02 * b[..., 2]) * inv
        y = (C01 * b[..., 0] + C11 * b[..., 1] + C12 * b[..., 2]) * inv
        z = (C02 * b[..., 0] + C12 * b[..., 1] + C22 * b[..., 2]) * inv
    return np.stack([x, y, z], axis=-1)
