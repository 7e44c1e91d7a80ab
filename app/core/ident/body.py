"""What the body says about a take, read by every identification check.

In: the take state (:class:`~app.core.ident.take.TakeState`: the marker set,
the calibrations, each camera's 2-D tracks, the rigid distances measured at
the first sample both cameras label).  Out: the trusted 3-D history and its
constant-velocity prediction (mm), the segment triangles' normals, the
relative change of each rigid distance, how far a triangle may turn between
two samples (degrees), the residual above which the cameras disagree (px),
and how badly a 3-D point fits a marker's segments (in tolerances).
"""
from __future__ import annotations

import numpy as np

from app.core.calib.triangulate import reconstruct

NOISE_TURN_DEG = 12.0       # turn allowed on top of the angular speed (noise of a small triangle)
MAX_TURN_DEG = 120.0        # never allow more than this between samples: a flip is 180°
SWAP_RESIDUAL_PX = 1.0      # residual above which a point is inconsistent between cameras (noise: ~0.05 px)


def normals(P, tris) -> np.ndarray:
    """(T, 3) unit normals of the triangles (0-based marker triples) of the points P (M, 3); NaN if unknown."""
    if not len(tris):
        return np.zeros((0, 3))
    a, b, c = P[tris[:, 0]], P[tris[:, 1]], P[tris[:, 2]]
    n = np.cross(b - a, c - a)
    norm = np.linalg.norm(n, axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(norm > 1e-9, n / norm, np.nan)


def rigid_error(P, pairs, ref) -> np.ndarray:
    """Relative change of each rigid distance from ``ref`` (NaN where unknown)."""
    if not len(pairs):
        return np.zeros(0)
    d = np.linalg.norm(P[pairs[:, 0]] - P[pairs[:, 1]], axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.abs(d - ref) / ref


def triangles(st) -> np.ndarray:
    return np.array([[a - 1, b - 1, c - 1] for a, b, c in st.mset.triangles], int).reshape(-1, 3)


def turn_limit(st, j, j_ref) -> float:
    dt = abs(float(st.frames[j] - st.frames[j_ref])) / st.fps
    return min(MAX_TURN_DEG, st.mset.max_turn_deg_per_s * dt + NOISE_TURN_DEG)


def sample_step(st) -> int:
    """Camera-1 frames between tracked samples."""
    f = getattr(st.spec, "track_step", None)
    return max(1, int(f() if f else st.spec.every))


def history(st):
    """The trusted 3-D history: (points (2, M, 3), frames (2, M)) oldest first, NaN = none."""
    h = st.normals.get("points")
    if h is None:
        h = st.normals["points"] = (np.full((2, st.M, 3), np.nan), np.full((2, st.M), np.nan), np.full(st.M, -1))
    return h


def predict3d(st, j) -> tuple[np.ndarray, np.ndarray]:
    """(M, 3) constant-velocity 3-D prediction at sample j from each marker's last two trusted
    points, and (M,) its scale (mm): 10 mm plus half the motion over the step."""
    pts, fr, _ = history(st)
    f = float(st.frames[j])
    with np.errstate(invalid="ignore", divide="ignore"):
        dt = fr[1] - fr[0]
        v = np.where(np.isfinite(dt)[:, None] & (dt != 0)[:, None], (pts[1] - pts[0]) / dt[:, None], 0.0)
        v = np.nan_to_num(v, nan=0.0)
        step = f - fr[1]
        pred = pts[1] + v * step[:, None]
        move = np.linalg.norm(v * step[:, None], axis=1)
        scale = 10.0 + 0.5 * move + 5.0 * np.abs(step) / sample_step(st)
    old = ~(np.abs(step) <= 4 * sample_step(st))                        # too old to predict from (NaN: never seen)
    pred[old] = np.nan
    scale[old] = np.inf
    return pred, scale


def triangle_state(st):
    """The trusted triangle normals: (normals (T, 3), sample (T,), -1 = none)."""
    s = st.normals.get("tri")
    if s is None:
        T = len(st.mset.triangles)
        s = st.normals["tri"] = (np.full((T, 3), np.nan), np.full(T, -1, np.int64))
    return s


def limit_px(st) -> float:
    """The residual above which a point is inconsistent between the cameras: eight times the
    take's own residual at the first jointly labelled sample, within 0.4 .. SWAP_RESIDUAL_PX
    (a merged blob's centre sits ~1 px off on clean footage, where the noise is ~0.05 px)."""
    base = getattr(st, "base_residual_px", None)
    if base is None or not np.isfinite(base):
        return SWAP_RESIDUAL_PX
    return float(min(SWAP_RESIDUAL_PX, max(0.4, 8.0 * base)))


def body_error(st, j, m, p, exclude=None) -> float:
    """How badly a 3-D point p fits marker m's segments: the sum of the relative changes of its
    rigid distances in units of the tolerance (inf when one is beyond it; 0 without a model)."""
    if st.rigid_ref is None or not len(st.rigid_pairs):
        return 0.0
    P = reconstruct(st.cals, st.uv(j)[:, None]).xyz[0]
    if exclude is not None:
        P[exclude] = np.nan                     # the point is tried as another marker than its label
    P[m] = p
    sel = (st.rigid_pairs == m).any(axis=1)
    if not sel.any():
        return 0.0
    a, b = st.rigid_pairs[sel, 0], st.rigid_pairs[sel, 1]
    d = np.linalg.norm(P[a] - P[b], axis=1)
    with np.errstate(invalid="ignore"):
        e = np.abs(d - st.rigid_ref[sel]) / st.rigid_ref[sel] / st.mset.rigid_tolerance
    if (np.nan_to_num(e, nan=0.0) > 1.0).any():
        return np.inf
    return float(np.nansum(e))


def body_fit(st, j, m, Q) -> tuple[np.ndarray, int]:
    """For candidate 3-D points Q (K, 3) of marker m: the summed relative change of m's rigid
    distances to its neighbours held at sample j, in tolerances ((K,), inf where one is beyond
    the tolerance), and how many neighbours were known."""
    K = len(Q)
    if st.rigid_ref is None or not len(st.rigid_pairs):
        return np.full(K, np.inf), 0
    P = reconstruct(st.cals, st.uv(j)[:, None]).xyz[0]
    err = np.zeros(K)
    n = 0
    for (a, b), ref in zip(st.rigid_pairs, st.rigid_ref):
        if m not in (a, b) or not np.isfinite(ref):
            continue
        o = b if a == m else a
        if not np.isfinite(P[o]).all():
            continue
        e = np.abs(np.linalg.norm(Q - P[o], axis=1) - ref) / ref / st.mset.rigid_tolerance
        err = err + np.where(e > 1.0, np.inf, e)
        n += 1
    return (err if n else np.full(K, np.inf)), n
