"""The seven-marker arm model: wrist point M and the four segment frames (SPEC §1, §6).

Markers (right arm), numbered as in the thesis and indexed ``number − 1``:
1, 2 trunk / shoulder girdle; 3 shoulder (upper end of the humerus); 4 elbow;
5, 6 either side of the wrist (a fixed distance apart, the built-in ruler);
7 hand.  Body axes ("a→b" = b − a), unit vectors, right-handed::

    trunk     y0 = P1 − P2;  x0 = (P1 − P2) × (P3 − P2);  z0 = x0 × y0
    upper arm y1 = P3 − P4;  z1 = (M − P4) × (P3 − P4);  x1 = y1 × z1
    forearm   y2 = P4 − M;   x2 = (P6 − P4) × (P5 − P4);  z2 = x2 × y2
    hand      y3 = M − P7;   x3 = (P5 − P7) × (P6 − P7);  z3 = x3 × y3

``T[i]`` is the 3 × 3 matrix whose *rows* are segment i's x, y, z axes in the
fixed frame.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

N_MARKERS = 7
MARKER_NAMES = {
    1: "trunk 1", 2: "trunk 2", 3: "shoulder", 4: "elbow",
    5: "wrist 5", 6: "wrist 6", 7: "hand",
}
SEGMENTS = ("trunk", "upper_arm", "forearm", "hand")
#: Default position of M between markers 5 and 6: M = (1 − r) P5 + r P6, r = 1/3.
DEFAULT_M_RATIO = 1.0 / 3.0
#: A cross product whose sine falls below this marks a degenerate frame
#: (e.g. the elbow straight: M, P4, P3 collinear, so z1 is undefined).
DEGENERATE_SIN = np.sin(np.radians(2.0))
#: Marker pairs whose distance is rigid in the model (for swap checks).
RIGID_PAIRS = ((5, 6),)
#: The stick figure drawn in the thesis's diagrams: 3 → 4 → wrist → 7.
STICK = ("3", "4", "M", "7")


def wrist_point(P: np.ndarray, m_ratio: float = DEFAULT_M_RATIO) -> np.ndarray:
    """M = (1 − r)·P5 + r·P6 for markers P (..., 7, 3) -> (..., 3)."""
    if not 0.0 <= m_ratio <= 1.0:
        from app.core.errors import ArmcapError
        raise ArmcapError(f"wrist ratio must lie in [0, 1] (fraction of the way from marker 5 to 6), got {m_ratio}")
    return (1.0 - m_ratio) * P[..., 4, :] + m_ratio * P[..., 5, :]


def _cross(a, b):
    """Cross product of component-first vectors (3, N)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _norm(a):
    return np.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


def _unit(a):
    n = _norm(a)
    with np.errstate(invalid="ignore", divide="ignore"):
        inv = np.where(n > 0, 1.0 / n, np.nan)
    return a * inv, n


@dataclass
class SegmentFrames:
    """Segment axes of trunk, upper arm, forearm, hand.

    axes (4, 3, 3, F): segment, axis (x, y, z), component (X, Y, Z), frame —
    component-first for speed; ``T`` is the (F, 4, 3, 3) view whose rows are
    the unit axes in the fixed frame.
    degenerate (F, 4) bool: the frame's defining cross product is (nearly)
    zero, so its axes are ill-defined (e.g. elbow straight for the upper arm).
    M (F, 3): the wrist point used.
    """
    axes: np.ndarray
    degenerate: np.ndarray
    M: np.ndarray

    @property
    def T(self) -> np.ndarray:
        return self.axes.transpose(3, 0, 1, 2)


def segment_frames(P: np.ndarray, m_ratio: float = DEFAULT_M_RATIO) -> SegmentFrames:
    """Segment frames from markers P (F, 7, 3) (any units).  NaN markers give
    NaN frames; vectorised over frames."""
    P = np.asarray(P, dtype=float)
    if P.ndim != 3 or P.shape[-2:] != (N_MARKERS, 3):
        raise ValueError(f"markers must be (F, 7, 3), got {P.shape}")
    M = wrist_point(P, m_ratio)
    Q = np.ascontiguousarray(P.transpose(1, 2, 0))        # (7, 3, F)
    P1, P2, P3, P4, P5, P6, P7 = Q
    Mc = np.ascontiguousarray(M.T)
    F = P.shape[0]
    axes = np.empty((4, 3, 3, F))
    degen = np.empty((F, 4), bool)

    def put(k, a, b, along, normal_slot):
        # along = the segment's y axis direction; the normal (a × b) is axis
        # ``normal_slot`` (0 = x, 2 = z); the third axis completes the frame.
        y, _ = _unit(along)
        c = _cross(a, b)
        nrm, nc = _unit(c)
        with np.errstate(invalid="ignore", divide="ignore"):
            degen[:, k] = nc / (_norm(a) * _norm(b)) < DEGENERATE_SIN
        axes[k, 1] = y
        if normal_slot == 0:
            axes[k, 0] = nrm
            axes[k, 2] = _cross(nrm, y)          # z = x × y
        else:
            axes[k, 2] = nrm
            axes[k, 0] = _cross(y, nrm)          # x = y × z

    put(0, P1 - P2, P3 - P2, P1 - P2, 0)         # trunk
    put(1, Mc - P4, P3 - P4, P3 - P4, 2)         # upper arm
    put(2, P6 - P4, P5 - P4, P4 - Mc, 0)         # forearm
    put(3, P5 - P7, P6 - P7, Mc - P7, 0)         # hand
    return SegmentFrames(axes=axes, degenerate=degen, M=M)


def joint_matrices(T: np.ndarray) -> np.ndarray:
    """Joint matrices R1 = T1 T0ᵀ (shoulder), R2 = T2 T1ᵀ (elbow), R3 = T3 T2ᵀ
    (wrist) from T (F, 4, 3, 3) -> (F, 3, 3, 3)."""
    return T[..., 1:, :, :] @ np.swapaxes(T[..., :3, :, :], -1, -2)


def joint_entries(axes: np.ndarray, entries) -> np.ndarray:
    """Selected entries R[i, j] of the three joint matrices straight from the
    component-first axes (4, 3, 3, F): R_k[i, j] = T_{k+1}[i] · T_k[j].
    Returns (len(entries), 3, F)."""
    out = np.empty((len(entries), 3, axes.shape[-1]))
    for n, (i, j) in enumerate(entries):
        d, p = axes[1:, i], axes[:3, j]                  # (3 joints, 3 comps, F)
        out[n] = d[:, 0] * p[:, 0] + d[:, 1] * p[:, 1] + d[:, 2] * p[:, 2]
    return out


def distance(P: np.ndarray, a: int, b: int) -> np.ndarray:
    """Distance between markers numbered ``a`` and ``b`` (1-based), (F,)."""
    return np.linalg.norm(P[..., a - 1, :] - P[..., b - 1, :], axis=-1)
