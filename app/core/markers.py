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


def _unit(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        u = v / n
    return np.where(n > 0, u, np.nan), n[..., 0]


def _sin_between(a, b, cross_norm):
    na = np.linalg.norm(a, axis=-1)
    nb = np.linalg.norm(b, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return cross_norm / (na * nb)


@dataclass
class SegmentFrames:
    """T (F, 4, 3, 3): rows = unit x, y, z axes of trunk, upper arm, forearm, hand.

    degenerate (F, 4) bool: the frame's defining cross product is (nearly) zero,
    so its axes are ill-defined (e.g. elbow straight for the upper arm).
    M (F, 3): the wrist point used.
    """
    T: np.ndarray
    degenerate: np.ndarray
    M: np.ndarray


def segment_frames(P: np.ndarray, m_ratio: float = DEFAULT_M_RATIO) -> SegmentFrames:
    """Segment frames from markers P (F, 7, 3) (any units).  NaN markers give
    NaN frames; vectorised over frames."""
    P = np.asarray(P, dtype=float)
    if P.shape[-2:] != (N_MARKERS, 3):
        raise ValueError(f"markers must be (F, 7, 3), got {P.shape}")
    P1, P2, P3, P4, P5, P6, P7 = (P[..., k, :] for k in range(7))
    M = wrist_point(P, m_ratio)
    frames = []
    degen = []

    # trunk
    a, b = P1 - P2, P3 - P2
    y0, _ = _unit(a)
    c = np.cross(a, b)
    x0, n0 = _unit(c)
    z0 = np.cross(x0, y0)
    frames.append((x0, y0, z0))
    degen.append(_sin_between(a, b, n0) < DEGENERATE_SIN)

    # upper arm
    a, b = M - P4, P3 - P4
    y1, _ = _unit(b)
    c = np.cross(a, b)
    z1, n1 = _unit(c)
    x1 = np.cross(y1, z1)
    frames.append((x1, y1, z1))
    degen.append(_sin_between(a, b, n1) < DEGENERATE_SIN)

    # forearm
    a, b = P6 - P4, P5 - P4
    y2, _ = _unit(P4 - M)
    c = np.cross(a, b)
    x2, n2 = _unit(c)
    z2 = np.cross(x2, y2)
    frames.append((x2, y2, z2))
    degen.append(_sin_between(a, b, n2) < DEGENERATE_SIN)

    # hand
    a, b = P5 - P7, P6 - P7
    y3, _ = _unit(M - P7)
    c = np.cross(a, b)
    x3, n3 = _unit(c)
    z3 = np.cross(x3, y3)
    frames.append((x3, y3, z3))
    degen.append(_sin_between(a, b, n3) < DEGENERATE_SIN)

    T = np.stack([np.stack(f, axis=-2) for f in frames], axis=-3)
    return SegmentFrames(T=T, degenerate=np.stack(degen, axis=-1), M=M)


def joint_matrices(T: np.ndarray) -> np.ndarray:
    """Joint matrices R1 = T1 T0ᵀ (shoulder), R2 = T2 T1ᵀ (elbow), R3 = T3 T2ᵀ
    (wrist) from T (F, 4, 3, 3) -> (F, 3, 3, 3)."""
    prox = T[..., :3, :, :]
    dist = T[..., 1:, :, :]
    return np.einsum("...ij,...kj->...ik", dist, prox)


def distance(P: np.ndarray, a: int, b: int) -> np.ndarray:
    """Distance between markers numbered ``a`` and ``b`` (1-based), (F,)."""
    return np.linalg.norm(P[..., a - 1, :] - P[..., b - 1, :], axis=-1)
