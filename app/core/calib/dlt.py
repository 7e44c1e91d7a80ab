"""Camera calibration by the direct linear transformation (SPEC §2).

The 11-parameter DLT maps an object point (X, Y, Z) to image (u, v)::

    u = (L1 X + L2 Y + L3 Z + L4) / (L9 X + L10 Y + L11 Z + 1)
    v = (L5 X + L6 Y + L7 Z + L8) / (L9 X + L10 Y + L11 Z + 1)

It is solved here from n ≥ 6 non-coplanar control points with Hartley
normalisation (object and image points centred and scaled) and an SVD of the
stacked 2n × 12 homogeneous system — numerically sound where the thesis's
normal equations and Gauss–Jordan inverse were not.  The optional extended
model adds lens distortion (radial k1..k3, tangential p1, p2) as corrections
of the *observed* pixel coordinates, solved iteratively from the DLT-11 start
(:mod:`app.core.calib.distortion`).

Shapes and units: ``xyz`` (n, 3) object units (mm inside armcap), ``uv``
(n, 2) pixels, ``L`` (11,).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from app.core.errors import CalibrationError

MIN_POINTS = 6
#: Relative spread (smallest / largest principal axis) below which a control
#: set is called coplanar (or collinear for the second axis).
PLANARITY_TOL = 1e-3


# --------------------------------------------------------------------------
# projection with plain L1..L11
# --------------------------------------------------------------------------
def L_to_P(L: np.ndarray) -> np.ndarray:
    """(11,) DLT parameters -> (3, 4) projection matrix with P[2, 3] = 1."""
    L = np.asarray(L, dtype=float)
    return np.append(L, 1.0).reshape(3, 4)


def P_to_L(P: np.ndarray) -> np.ndarray:
    """(3, 4) projection matrix -> (11,) DLT parameters (scaled so L12 = 1)."""
    P = np.asarray(P, dtype=float)
    if abs(P[2, 3]) < 1e-12 * np.abs(P).max():
        raise CalibrationError(
            "the object origin lies in the camera's focal plane (L12 = 0); "
            "move the origin of the control frame or re-measure it")
    return (P / P[2, 3]).ravel()[:11]


def project_ideal(L: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    """Project object points with L1..L11 (no distortion).

    ``xyz`` (..., 3) -> (..., 2) pixels.  NaN in, NaN out.
    """
    L = np.asarray(L, dtype=float)
    xyz = np.asarray(xyz, dtype=float)
    X, Y, Z = xyz[..., 0], xyz[..., 1], xyz[..., 2]
    w = L[8] * X + L[9] * Y + L[10] * Z + 1.0
    u = (L[0] * X + L[1] * Y + L[2] * Z + L[3]) / w
    v = (L[4] * X + L[5] * Y + L[6] * Z + L[7]) / w
    return np.stack([u, v], axis=-1)


# --------------------------------------------------------------------------
# validation of a control set
# --------------------------------------------------------------------------
def validate_control_set(names, xyz: np.ndarray, uv: np.ndarray, min_points: int = MIN_POINTS) -> None:
    """Refuse, with the reason, a control set that cannot give a DLT.

    Checks: equal lengths, duplicate names, NaN/inf rows (named), at least
    ``min_points`` points, and non-coplanar / non-collinear object points.
    """
    xyz = np.asarray(xyz, dtype=float)
    uv = np.asarray(uv, dtype=float)
    names = list(names)
    if xyz.ndim != 2 or xyz.shape[1] != 3:
        raise CalibrationError(f"object points must be n × 3, got shape {xyz.shape}")
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise CalibrationError(f"image points must be n × 2, got shape {uv.shape}")
    if not (len(names) == len(xyz) == len(uv)):
        raise CalibrationError(
            f"{len(names)} names, {len(xyz)} object points and {len(uv)} image points: they must match")
    seen = {}
    for i, n in enumerate(names):
        if n in seen:
            raise CalibrationError(f"control point name '{n}' appears twice (rows {seen[n] + 1} and {i + 1})")
        seen[n] = i
    bad = [names[i] for i in range(len(names))
           if not (np.all(np.isfinite(xyz[i])) and np.all(np.isfinite(uv[i])))]
    if bad:
        raise CalibrationError(f"control point(s) {', '.join(bad)} have missing (NaN) coordinates")
    n = len(names)
    if n < min_points:
        raise CalibrationError(
            f"{n} control points given; the {'11-parameter DLT' if min_points == MIN_POINTS else 'model'} "
            f"needs at least {min_points} non-coplanar points (the thesis used 8)")
    centred = xyz - xyz.mean(axis=0)
    s = np.linalg.svd(centred, compute_uv=False)
    if s[0] <= 0:
        raise CalibrationError("all control points are at the same position")
    if s[1] / s[0] < PLANARITY_TOL:
        raise CalibrationError(
            "the control points are collinear; the DLT needs points spread in 3-D (not on one line)")
    if s[2] / s[0] < PLANARITY_TOL:
        raise CalibrationError(
            "the control points are coplanar; the 11-parameter DLT needs points off that plane "
            "(a calibration frame with depth)")
    su = np.linalg.svd(uv - uv.mean(axis=0), compute_uv=False)
    if su[0] <= 0 or su[1] / su[0] < PLANARITY_TOL:
        raise CalibrationError("the image points are (nearly) collinear or identical; check the pixel file")


# --------------------------------------------------------------------------
# the linear solve
# --------------------------------------------------------------------------
def _normaliser(points: np.ndarray) -> np.ndarray:
    """Similarity transform (d+1, d+1) centring points and scaling their mean
    distance to sqrt(d) (Hartley)."""
    d = points.shape[1]
    c = points.mean(axis=0)
    dist = np.sqrt(((points - c) ** 2).sum(axis=1)).mean()
    s = math.sqrt(d) / dist if dist > 0 else 1.0
    T = np.eye(d + 1)
    T[:d, :d] *= s
    T[:d, d] = -s * c
    return T


@dataclass
class LinearSolve:
    L: np.ndarray               # (11,)
    condition: float            # σ1 / σ11 of the normalised system
    singular_values: np.ndarray  # (12,)


def solve_dlt11(xyz: np.ndarray, uv: np.ndarray) -> LinearSolve:
    """Least-squares DLT-11 from (n, 3) object and (n, 2) image points.

    Hartley-normalised homogeneous system solved by SVD; the condition number
    reported is σ1/σ11 of the normalised 2n × 12 matrix (σ12 ≈ 0 is the
    solution's own direction).  Raises :class:`CalibrationError` when the
    system has no unique solution.
    """
    xyz = np.asarray(xyz, dtype=float)
    uv = np.asarray(uv, dtype=float)
    T3 = _normaliser(xyz)
    T2 = _normaliser(uv)
    Xn = (np.c_[xyz, np.ones(len(xyz))] @ T3.T)
    un = (np.c_[uv, np.ones(len(uv))] @ T2.T)[:, :2]
    n = len(xyz)
    A = np.zeros((2 * n, 12))
    A[0::2, 0:4] = Xn
    A[0::2, 8:12] = -un[:, :1] * Xn
    A[1::2, 4:8] = Xn
    A[1::2, 8:12] = -un[:, 1:2] * Xn
    _, s, Vt = np.linalg.svd(A, full_matrices=False)
    if len(s) < 12:
        s = np.r_[s, np.zeros(12 - len(s))]
    if s[10] <= 1e-10 * s[0]:
        raise CalibrationError(
            "the control points do not determine the camera (the DLT system is singular); "
            "use more points spread through the volume")
    Pn = Vt[-1].reshape(3, 4)
    P = np.linalg.solve(T2, Pn @ T3)
    L = P_to_L(P)
    return LinearSolve(L=L, condition=float(s[0] / s[10]), singular_values=s)


# --------------------------------------------------------------------------
# camera parameters from L
# --------------------------------------------------------------------------
@dataclass
class CameraPose:
    """What the 11 parameters say about the camera (object units, pixels)."""
    position: np.ndarray        # (3,) projection centre in object units
    rotation: np.ndarray        # (3, 3) rows = camera x (image u), y (image v), z (optical axis, forward)
    principal_distance_px: tuple[float, float]  # (fu, fv): focal length in pixels along u and v
    principal_point_px: tuple[float, float]     # (u0, v0)
    skew: float                 # K[0, 1], ~0 for a real camera

    def to_dict(self) -> dict:
        return {
            "position": self.position.tolist(),
            "rotation": self.rotation.tolist(),
            "principal_distance_px": list(self.principal_distance_px),
            "principal_point_px": list(self.principal_point_px),
            "skew": self.skew,
            "optical_axis": self.rotation[2].tolist(),
        }


def camera_pose(L: np.ndarray) -> CameraPose:
    """Decompose L1..L11 into position, orientation and intrinsics.

    P = K [R | −R C]; K upper-triangular with positive diagonal (RQ
    decomposition), R a proper rotation whose third row is the optical axis
    pointing from the camera into the scene.
    """
    P = L_to_P(L)
    M = P[:, :3]
    C = -np.linalg.solve(M, P[:, 3])
    # Scale so that det(M) > 0: then points in front of the camera have w > 0.
    if np.linalg.det(M) < 0:
        M = -M
    # RQ decomposition via QR of the flipped transpose.
    flip = np.eye(3)[::-1]
    Q, R = np.linalg.qr((flip @ M).T)
    K = flip @ R.T @ flip
    Rot = flip @ Q.T
    D = np.diag(np.sign(np.diag(K)))
    K = K @ D
    Rot = D @ Rot
    if np.linalg.det(Rot) < 0:  # cannot happen when det(M) > 0, kept as a guard
        Rot = -Rot
        K = -K
    K = K / K[2, 2]
    return CameraPose(
        position=C,
        rotation=Rot,
        principal_distance_px=(float(K[0, 0]), float(K[1, 1])),
        principal_point_px=(float(K[0, 2]), float(K[1, 2])),
        skew=float(K[0, 1]),
    )


def L_from_camera(position, rotation, f_px: float, principal_point, aspect: float = 1.0) -> np.ndarray:
    """Build L1..L11 for an ideal pinhole camera (synthetic scenes, tests).

    ``rotation`` rows are the camera axes in object coordinates: x along image
    u, y along image v (down), z the optical axis into the scene.
    """
    R = np.asarray(rotation, dtype=float)
    C = np.asarray(position, dtype=float)
    K = np.array([[f_px, 0.0, principal_point[0]],
                  [0.0, f_px * aspect, principal_point[1]],
                  [0.0, 0.0, 1.0]])
    P = K @ np.c_[R, -R @ C]
    return P_to_L(P)


@dataclass
class PointResidual:
    name: str
    du: float
    dv: float

    @property
    def px(self) -> float:
        return math.hypot(self.du, self.dv)


def rms(residuals_uv: np.ndarray) -> float:
    """RMS of point distances: sqrt(mean(du² + dv²)) over the points, pixels."""
    r = np.asarray(residuals_uv, dtype=float)
    return float(np.sqrt(np.mean(np.sum(r ** 2, axis=-1)))) if len(r) else float("nan")


@dataclass
class LeaveOneOut:
    """Each point's residual when it is left out of the fit (pixels)."""
    names: list[str]
    residual_px: np.ndarray         # (n,) prediction error of the left-out point
    rms_without_px: np.ndarray      # (n,) RMS of the fit to the other n−1 points
    reason: str = ""                # why it could not be computed, if so
    extra: dict = field(default_factory=dict)

    @property
    def best_removal(self) -> str | None:
        """The point whose removal lowers the RMS most (None when none does)."""
        if not len(self.rms_without_px) or not np.any(np.isfinite(self.rms_without_px)):
            return None
        return self.names[int(np.nanargmin(self.rms_without_px))]

    def to_dict(self) -> dict:
        return {
            "names": self.names,
            "residual_px": [None if not np.isfinite(x) else float(x) for x in self.residual_px],
            "rms_without_px": [None if not np.isfinite(x) else float(x) for x in self.rms_without_px],
            "best_removal": self.best_removal,
            "reason": self.reason,
        }
