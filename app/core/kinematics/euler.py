"""Euler angles of joint matrices, with atan2 and gimbal-lock flags (SPEC §6).

The thesis's sequence is intrinsic z-x-y: φ about z, then θ about the new x,
then ψ about the newest y, with the joint matrix (rows = distal axes in
proximal coordinates)::

    R = [ cφcψ − sφsθsψ   sφcψ + cφsθsψ   −cθsψ ]
        [ −sφcθ           cφcθ             sθ   ]
        [ cφsψ + sφsθcψ   sφsψ − cφsθcψ    cθcψ ]

so θ = asin(R23), φ = atan2(−R21, R22), ψ = atan2(−R13, R33).  This R is the
transpose of the active rotation Rz(φ)·Rx(θ)·Ry(ψ), i.e. scipy's
``Rotation.from_matrix(R.T).as_euler('ZXY')`` gives the same angles.
"""
from __future__ import annotations

import numpy as np

#: θ within this many degrees of ±90° is flagged as gimbal lock.
GIMBAL_DEG = 10.0


def zxy_matrix(phi, theta, psi) -> np.ndarray:
    """The thesis joint matrix for angles in degrees (arrays broadcast) -> (..., 3, 3)."""
    f, t, s = (np.radians(np.asarray(a, dtype=float)) for a in (phi, theta, psi))
    cf, sf, ct, st, cs, ss = np.cos(f), np.sin(f), np.cos(t), np.sin(t), np.cos(s), np.sin(s)
    R = np.empty(np.broadcast(f, t, s).shape + (3, 3))
    R[..., 0, 0] = cf * cs - sf * st * ss
    R[..., 0, 1] = sf * cs + cf * st * ss
    R[..., 0, 2] = -ct * ss
    R[..., 1, 0] = -sf * ct
    R[..., 1, 1] = cf * ct
    R[..., 1, 2] = st
    R[..., 2, 0] = cf * ss + sf * st * cs
    R[..., 2, 1] = sf * ss - cf * st * cs
    R[..., 2, 2] = ct * cs
    return R


def zxy_angles(R: np.ndarray, gimbal_deg: float = GIMBAL_DEG):
    """(φ, θ, ψ) in degrees and a gimbal flag from joint matrices (..., 3, 3).

    Returns (angles (..., 3), gimbal (...,) bool).  NaN matrices give NaN.
    """
    R = np.asarray(R, dtype=float)
    s = np.clip(R[..., 1, 2], -1.0, 1.0)
    theta = np.degrees(np.arcsin(s))
    phi = np.degrees(np.arctan2(-R[..., 1, 0], R[..., 1, 1]))
    psi = np.degrees(np.arctan2(-R[..., 0, 2], R[..., 2, 2]))
    gimbal = np.abs(theta) > (90.0 - gimbal_deg)
    return np.stack([phi, theta, psi], axis=-1), gimbal


def zxy_from_entries(r12, r10, r11, r02, r22, gimbal_deg: float = GIMBAL_DEG):
    """As :func:`zxy_angles` from the five matrix entries it needs (0-based
    R[1,2], R[1,0], R[1,1], R[0,2], R[2,2]); arrays of any shape."""
    theta = np.degrees(np.arcsin(np.clip(r12, -1.0, 1.0)))
    phi = np.degrees(np.arctan2(-r10, r11))
    psi = np.degrees(np.arctan2(-r02, r22))
    return phi, theta, psi, np.abs(theta) > (90.0 - gimbal_deg)


def active_euler(R_active: np.ndarray, seq: str, gimbal_deg: float = GIMBAL_DEG):
    """Intrinsic Euler angles (degrees) of *active* rotation matrices for an
    ISB-style sequence ('YXY', 'ZXY', ...) via scipy; returns (angles, gimbal).

    Gimbal flag: for a proper sequence (first = last axis) the middle angle
    near 0 or 180°; for a Tait–Bryan sequence the middle angle near ±90°.
    """
    from scipy.spatial.transform import Rotation

    R_active = np.asarray(R_active, dtype=float)
    shape = R_active.shape[:-2]
    flat = R_active.reshape(-1, 3, 3)
    ok = np.all(np.isfinite(flat), axis=(1, 2))
    out = np.full((flat.shape[0], 3), np.nan)
    if ok.any():
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # scipy's own gimbal warning: we flag instead
            out[ok] = Rotation.from_matrix(flat[ok]).as_euler(seq, degrees=True)
    mid = out[:, 1]
    if seq[0] == seq[2]:
        gimbal = (np.abs(mid) < gimbal_deg) | (np.abs(np.abs(mid) - 180.0) < gimbal_deg)
    else:
        gimbal = np.abs(mid) > (90.0 - gimbal_deg)
    return out.reshape(shape + (3,)), gimbal.reshape(shape)


def unwrap_deg(a: np.ndarray) -> np.ndarray:
    """Continuity unwrap of angles (degrees) along axis 0 of (F,) or (F, K),
    skipping NaN gaps; the first valid sample keeps its value in (−180, 180].
    Columns with no jump over 180° between neighbours are left as they are
    (the common case, and the fast one)."""
    out = np.array(a, dtype=float, copy=True)
    cols = out.reshape(out.shape[0], -1) if out.ndim > 1 else out[:, None]
    if cols.shape[0] < 2:
        return out
    with np.errstate(invalid="ignore"):
        jumps = np.abs(np.diff(cols, axis=0)) > 180.0
    gappy = ~np.all(np.isfinite(cols), axis=0)
    for j in np.flatnonzero(jumps.any(axis=0) | gappy):
        ok = np.isfinite(cols[:, j])
        if ok.sum() > 1:
            cols[ok, j] = np.degrees(np.unwrap(np.radians(cols[ok, j])))
    return cols.reshape(out.shape)
