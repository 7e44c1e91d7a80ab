"""Label exchanges: caught by any cue that sees them, decided by total cost.

The cues, per sample, over the markers of the marker set:

* **a mirrored triangle** — the normal of a marker triangle of one segment
  (forearm 4-5-6, hand 5-6-7, trunk 1-2-3) may turn only as fast as a body
  segment turns (``max_turn_deg_per_s`` of the set); two of its markers
  exchanged flip it (5 ↔ 6 flips the forearm's x axis);
* **a rigid distance** — two markers of one segment keep the distance
  measured at the first samples both cameras label (``rigid_tolerance``);
* **the reprojection residual** — the cameras must agree (one camera's
  exchange; :mod:`.crosscheck` handles single points).

When a cue fires, every relabelling of the markers involved (the same in all
cameras that moved, or in one of them) is scored: the cues it still
violates rule it out; among the rest the lowest total cost (cue errors plus
each point's distance from its prediction) wins, if clearly.  Nothing wins:
the markers become ``ambiguous`` gaps with the cue named.

:func:`check_seeds` does the same for the operator's labels when two cameras
first meet, and refuses a take whose cameras do not meet at all.
"""
from __future__ import annotations

import itertools

import numpy as np

from app.core import track as trk
from app.core.errors import ArmcapError
from app.core.triangulate import reconstruct

MAX_GROUP = 5               # markers permuted at once (5! = 120 candidates)
NOISE_TURN_DEG = 12.0       # turn allowed on top of the angular speed (noise of a small triangle)
MAX_TURN_DEG = 120.0        # never allow more than this between samples: a flip is 180°
CLEAR_MARGIN = 1.5          # the winner's cost times this must stay below the runner-up's
SEED_RESIDUAL_PX = 2.0      # seeds whose 3-D point reprojects worse than this (or 4 × the calibrations') disagree
REFUSE_FACTOR = 8.0         # median seed residual this many times the calibrations' (and > 3 px): refused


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


def _tris(st) -> np.ndarray:
    return np.array([[a - 1, b - 1, c - 1] for a, b, c in st.mset.triangles], int).reshape(-1, 3)


def turn_limit(st, j, j_ref) -> float:
    dt = abs(float(st.frames[j] - st.frames[j_ref])) / st.fps
    return min(MAX_TURN_DEG, st.mset.max_turn_deg_per_s * dt + NOISE_TURN_DEG)


def _turns(st, N, j) -> tuple[np.ndarray, np.ndarray]:
    """Angle (deg) each triangle turned since its last trusted normal, and the limit."""
    T = len(N)
    ang, lim = np.full(T, np.nan), np.full(T, np.inf)
    for t in range(T):
        ref = st.normals.get(t)
        if ref is None or not np.isfinite(N[t]).all():
            continue
        jr, n0 = ref
        ang[t] = np.degrees(np.arccos(np.clip(float(N[t] @ n0), -1.0, 1.0)))
        lim[t] = turn_limit(st, j, jr)
    return ang, lim


def _violations(st, P, res, j, markers=None):
    """(bad pairs mask, bad triangles mask, cost) of the points P at sample j."""
    pairs, tris = st.rigid_pairs, _tris(st)
    tol = st.mset.rigid_tolerance
    e = rigid_error(P, pairs, st.rigid_ref) if st.rigid_ref is not None else np.full(len(pairs), np.nan)
    bad_p = np.nan_to_num(e, nan=0.0) > tol
    ang, lim = _turns(st, normals(P, tris), j)
    bad_t = np.nan_to_num(ang, nan=0.0) > lim
    cost = float(np.nansum(e / tol)) + float(np.nansum(np.where(np.isfinite(ang), ang / np.minimum(lim, 180.0), 0)))
    r = res if markers is None else res[list(markers)]
    cost += float(np.nansum(r))
    return bad_p, bad_t, cost


def remember(st, j) -> None:
    """Trust sample j's triangle normals (after its checks)."""
    tris = _tris(st)
    if not len(tris):
        return
    P, res, _ = st.points(j)
    N = normals(P, tris)
    for t in range(len(tris)):
        if np.isfinite(N[t]).all() and (np.nan_to_num(res[tris[t]], nan=9.0) < 1.0).all():
            st.normals[t] = (j, N[t])


def _prediction_cost(st, uvc, j, cams) -> float:
    """Distance of the labelled points from their predictions, in gates."""
    out = 0.0
    for c in cams:
        r = st.results[c]
        d = np.hypot(*(uvc[c] - r.predicted[j]).T)
        g = st.trackers[c].gate() if st.trackers[c] is not None else np.full(len(d), 20.0)
        out += float(np.nansum(d / np.maximum(g, 1.0)))
    return out


def check(st, j, active) -> None:
    """Look for a label exchange at sample j among the cameras ``active`` (those that moved)."""
    if st.rigid_ref is None or not active:
        return
    uv = st.uv(j)
    P, res, _ = st.points(j)
    bad_p, bad_t, cost0 = _violations(st, P, res, j)
    if not bad_p.any() and not bad_t.any():
        remember(st, j)
        return
    tris = _tris(st)
    involved = set()
    for k in np.flatnonzero(bad_p):
        involved |= set(st.rigid_pairs[k].tolist())
    for k in np.flatnonzero(bad_t):
        involved |= set(tris[k].tolist())
    group = sorted(involved)[:MAX_GROUP]
    cues = ([f"rigid distance {'/'.join(f'{a + 1}-{b + 1}' for a, b in st.rigid_pairs[bad_p])}"] if bad_p.any() else []) + \
           ([f"triangle {'/'.join('-'.join(str(x + 1) for x in tris[k]) for k in np.flatnonzero(bad_t))} turned "
             "faster than a body segment can"] if bad_t.any() else [])
    modes = [tuple(active)] + ([(c,) for c in active] if len(active) > 1 else [])
    scored = []
    for cams in modes:
        for perm in itertools.permutations(group):
            if perm == tuple(group):
                continue
            trial = uv.copy()
            for c in cams:
                trial[c, group] = uv[c, list(perm)]
            rec = reconstruct(st.cals, trial[:, None])
            Q, rr = rec.xyz[0], rec.residual_px[0]
            bp, bt, cst = _violations(st, Q, rr, j, group)
            if bp.any() or bt.any() or (np.nan_to_num(rr[group], nan=0.0) > 1.0).any():
                continue
            scored.append((cst + 0.2 * _prediction_cost(st, trial, j, cams), cams, perm))
    scored.sort(key=lambda x: x[0])
    if scored and (len(scored) == 1 or scored[0][0] * CLEAR_MARGIN + 0.5 < scored[1][0]
                   or _same_labels(uv, scored[0], scored[1], group)):
        cst, cams, perm = scored[0]
        for c in cams:
            r = st.results[c]
            old_uv, old_di = r.uv[j].copy(), r.det_index[j].copy()
            r.uv[j, group] = old_uv[list(perm)]
            r.det_index[j, group] = old_di[list(perm)]
            for m in group:
                if np.isfinite(r.uv[j, m]).all():
                    r.confidence[j, m] = min(r.confidence[j, m], 0.5)
                    if st.trackers[c] is not None:
                        st.trackers[c].recover(m, r.frames[j], r.uv[j, m])
        moved = sorted({group[i] + 1 for i, p in enumerate(perm) if p != group[i]})
        st.events.append({"kind": "exchange", "sample": int(j), "frame": int(st.frames[j]),
                          "cameras": [c + 1 for c in cams], "markers": moved, "cue": "; ".join(cues),
                          "cost_before": round(cost0, 3), "cost_after": round(float(cst), 3)})
        remember(st, j)
        return
    why = "; ".join(cues) + (" and no relabelling of markers " + ", ".join(str(m + 1) for m in group) +
                             (" settles it" if not scored else " is clearly the best"))
    st.mark_ambiguous(j, group, active, why)


def _same_labels(uv, a, b, group) -> bool:
    """Two candidates that give every camera the same labels (a joint and a one-camera mode)."""
    def labels(cand):
        _, cams, perm = cand
        out = uv.copy()
        for c in cams:
            out[:, group] = out[:, group]
            out[c, group] = uv[c, list(perm)]
        return out
    return bool(np.array_equal(labels(a), labels(b), equal_nan=True))


# --------------------------------------------------------------------------- the seeds
def check_seeds(st, j, permute_camera) -> None:
    """The first sample where two cameras label every marker: do their labels meet in 3-D?

    A take whose residuals are far above the calibrations' is refused (cameras
    given in the wrong order, a calibration of another set-up or image size).
    Markers exchanged in one camera's seeds are put right when exactly one
    relabelling of one camera makes the cameras agree and gives a plausible
    body (joint ranges, the 5-6 ruler); otherwise refused with the markers named.
    Then the rigid distances are measured here."""
    uv = st.uv(j)
    P, res, per = st.points(j)
    cal_rms = max([float(getattr(c, "rms_px", 0.0) or 0.0) for c in st.cals] + [0.05])
    gate = max(SEED_RESIDUAL_PX, 4 * cal_rms)
    fr = int(st.frames[j])
    med = float(np.nanmedian(res)) if np.isfinite(res).any() else np.nan
    bad = np.flatnonzero(np.nan_to_num(res, nan=0.0) > gate)
    if np.isfinite(med) and med > max(3.0, REFUSE_FACTOR * cal_rms) and len(bad) > max(2, st.M // 2):
        raise ArmcapError(f"the cameras' labels do not meet in 3-D at camera-1 frame {fr}: median reprojection "
                          f"residual {med:.1f} px against the calibrations' {cal_rms:.2f} px. Cameras given in "
                          "the wrong order (--video and --calibration in the same camera order?), a calibration "
                          "of another set-up or image size, or a wrong --offset")
    if len(bad):
        group = bad.tolist()[:MAX_GROUP]
        found = []
        for c in range(st.C):
            for perm in itertools.permutations(group):
                if perm == tuple(group):
                    continue
                trial = uv.copy()
                trial[c, group] = uv[c, list(perm)]
                rec = reconstruct(st.cals, trial[:, None])
                if (np.nan_to_num(rec.residual_px[0], nan=0.0) > gate).any():
                    continue
                found.append((_implausibility(st, rec.xyz[0]), c, perm))
        found.sort(key=lambda x: x[0])
        names = ", ".join(str(m + 1) for m in group)
        if not found or (len(found) > 1 and found[1][0] <= found[0][0]):
            hint = ("relabelling them in either camera makes the cameras agree, and the body does not say which is "
                    "right" if found else "no relabelling makes them agree")
            raise ArmcapError(f"camera labels of marker(s) {names} disagree at camera-1 frame {fr} (residual "
                              f"{', '.join(f'{res[m]:.1f}' for m in group)} px): {hint}; check the seeds of "
                              "those markers in each camera")
        _, c, perm = found[0]
        mapping = {group[i]: perm[i] for i in range(len(group))}
        permute_camera(c, mapping, j)
        st.events.append({"kind": "seed_exchange", "sample": int(j), "frame": fr, "cameras": [c + 1],
                          "markers": sorted(m + 1 for m, p in mapping.items() if m != p),
                          "cue": f"the cameras disagreed (residual up to {np.nanmax(res[group]):.1f} px)"})
        P, res, per = st.points(j)
    st.rigid_ref = np.where(np.nan_to_num(res, nan=9e9)[st.rigid_pairs].max(axis=1) < gate,
                            np.linalg.norm(P[st.rigid_pairs[:, 0]] - P[st.rigid_pairs[:, 1]], axis=1), np.nan) \
        if len(st.rigid_pairs) else np.zeros(0)
    remember(st, j)


def _implausibility(st, P) -> float:
    """How implausible the body of points P is: joint angles outside the set's ranges, the ruler."""
    score = 0.0
    if st.mset.has_angles and np.isfinite(P).all():
        from app.core.angles import joint_angles
        a = joint_angles(P[None], st.spec.m_ratio, "thesis")
        for name, (lo, hi) in st.mset.joint_ranges_deg.items():
            if name in a.columns:
                v = float(a[name][0])
                if np.isfinite(v) and not lo <= v <= hi:
                    score += 1.0
    ruler = getattr(st.spec, "ruler_mm", None)
    if ruler and st.mset.has_angles:
        d = float(np.linalg.norm(P[4] - P[5]))
        score += abs(d - ruler) / ruler * 10
    return score
