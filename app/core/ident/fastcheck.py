"""The per-sample checks' usual case in one compiled call (numba).

Most samples need nothing: every marker labelled and consistent, its rigid
distances and triangles as they were, each point near its own 3-D
prediction, no two markers' blobs touching.  :func:`clear` says so in a few
microseconds; anything else goes to the full checks of :mod:`.exchange`.
The Python source (``_clear_py``) is the reference the tests compare with.
"""
from __future__ import annotations

import math

import numpy as np

from app.core.ident.body import MAX_TURN_DEG, NOISE_TURN_DEG, history, limit_px, sample_step, triangle_state, triangles

try:
    from numba import njit as _njit
except ImportError:                                  # pragma: no cover - numba is a dependency
    def _njit(**_):
        return lambda f: f


def _clear_py(P, res, pairs, ref, tol, tris, n0, j0, frames, j, fps, turn_speed, noise_deg, max_deg,
              hp, hf, k, N_out, limit=1.0):
    """True when sample j needs no closer look; ``N_out (T, 3)`` gets its triangle normals."""
    M = P.shape[0]
    for m in range(M):
        if not (res[m] < limit):
            return False
        for a in range(3):
            if not math.isfinite(P[m, a]):
                return False
    for q in range(pairs.shape[0]):
        r = ref[q]
        if not math.isfinite(r):
            continue
        a, b = pairs[q, 0], pairs[q, 1]
        dx, dy, dz = P[a, 0] - P[b, 0], P[a, 1] - P[b, 1], P[a, 2] - P[b, 2]
        if abs(math.sqrt(dx * dx + dy * dy + dz * dz) - r) > tol * r:
            return False
    f = frames[j]
    for t in range(tris.shape[0]):
        a, b, c = tris[t, 0], tris[t, 1], tris[t, 2]
        ux, uy, uz = P[b, 0] - P[a, 0], P[b, 1] - P[a, 1], P[b, 2] - P[a, 2]
        vx, vy, vz = P[c, 0] - P[a, 0], P[c, 1] - P[a, 1], P[c, 2] - P[a, 2]
        nx, ny, nz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
        norm = math.sqrt(nx * nx + ny * ny + nz * nz)
        if not norm > 1e-9:
            return False
        nx, ny, nz = nx / norm, ny / norm, nz / norm
        N_out[t, 0], N_out[t, 1], N_out[t, 2] = nx, ny, nz
        if j0[t] >= 0:
            dt = abs(f - frames[j0[t]]) / fps
            lim = min(max_deg, turn_speed * dt + noise_deg)
            cos = nx * n0[t, 0] + ny * n0[t, 1] + nz * n0[t, 2]
            if not cos >= math.cos(math.radians(lim)):
                return False
    for m in range(M):
        f1 = hf[1, m]
        if not math.isfinite(f1):
            continue
        step = f - f1
        if abs(step) > 4 * k:
            continue
        f0 = hf[0, m]
        vx = vy = vz = 0.0
        if math.isfinite(f0) and f1 != f0:
            vx = (hp[1, m, 0] - hp[0, m, 0]) / (f1 - f0)
            vy = (hp[1, m, 1] - hp[0, m, 1]) / (f1 - f0)
            vz = (hp[1, m, 2] - hp[0, m, 2]) / (f1 - f0)
        px, py, pz = hp[1, m, 0] + vx * step, hp[1, m, 1] + vy * step, hp[1, m, 2] + vz * step
        move = math.sqrt((vx * step) ** 2 + (vy * step) ** 2 + (vz * step) ** 2)
        scale = 10.0 + 0.5 * move + 5.0 * abs(step) / k
        dx, dy, dz = P[m, 0] - px, P[m, 1] - py, P[m, 2] - pz
        if math.sqrt(dx * dx + dy * dy + dz * dz) > scale:
            return False
    return True


def _apart_py(uv, touch):
    """True when every two labelled points of one camera lie at least ``touch`` px apart
    and none is missing."""
    M = uv.shape[0]
    for a in range(M):
        if not (math.isfinite(uv[a, 0]) and math.isfinite(uv[a, 1])):
            return False
        for b in range(a + 1, M):
            dx, dy = uv[a, 0] - uv[b, 0], uv[a, 1] - uv[b, 1]
            if dx * dx + dy * dy < touch * touch:
                return False
    return True


_clear = _njit(cache=True, nogil=True)(_clear_py)
_apart = _njit(cache=True, nogil=True)(_apart_py)


def clear(st, j, P, res, N_out) -> bool:
    n0, j0 = triangle_state(st)
    hp, hf, _ = history(st)
    key = (id(st.rigid_ref), id(st.rigid_pairs), id(st.frames))
    const = st.normals.get("fastcheck")
    if const is None or const[0] != key:        # the take's constant arrays, converted once
        tris = triangles(st)
        ref = st.rigid_ref if st.rigid_ref is not None and len(st.rigid_ref) else np.zeros(0)
        pairs = st.rigid_pairs if len(st.rigid_pairs) else np.zeros((0, 2), np.int64)
        const = st.normals["fastcheck"] = (key, np.ascontiguousarray(pairs, np.int64),
                                           np.ascontiguousarray(ref, np.float64), np.ascontiguousarray(tris, np.int64),
                                           np.ascontiguousarray(st.frames, np.float64))
    _, pairs, ref, tris, frames = const
    return bool(_clear(np.ascontiguousarray(P, np.float64), np.ascontiguousarray(res, np.float64),
                       pairs, ref, float(st.mset.rigid_tolerance),
                       tris, n0, j0, frames, int(j), float(st.fps),
                       float(st.mset.max_turn_deg_per_s), NOISE_TURN_DEG, MAX_TURN_DEG, hp, hf,
                       float(sample_step(st)), N_out, limit_px(st)))


def apart(uv, touch) -> bool:
    return bool(_apart(np.ascontiguousarray(uv, np.float64), float(touch)))
