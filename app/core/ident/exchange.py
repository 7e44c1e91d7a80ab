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

from app.core.calib.triangulate import reconstruct
from app.core.errors import ArmcapError
from app.core.ident.body import (
    body_error,
    history,
    normals,
    predict3d,
    rigid_error,
    triangle_state,
    triangles,
    turn_limit,
)

MAX_GROUP = 5               # markers permuted at once (5! = 120 candidates)
CLEAR_MARGIN = 1.5          # the winner's cost times this must stay below the runner-up's
SEED_RESIDUAL_PX = 2.0      # seeds whose 3-D point reprojects worse than this (or 4 × the calibrations') disagree
REFUSE_FACTOR = 8.0         # median seed residual this many times the calibrations' (and > 3 px): refused


def _jump_cue(st, P, j):
    """Markers whose 3-D point lies much nearer another marker's 3-D prediction than its own."""
    pred, scale = predict3d(st, j)
    ok = np.isfinite(P).all(axis=1)
    okp = np.isfinite(pred).all(axis=1)
    if not (ok & okp).any():
        return set()
    D = np.linalg.norm(P[:, None, :] - pred[None, :, :], axis=-1)      # (M points, M predictions)
    D[:, ~okp] = np.inf
    D[~ok] = np.inf
    own = np.diag(D).copy()
    np.fill_diagonal(D, np.inf)
    k = np.argmin(D, axis=1)
    near = D[np.arange(st.M), k]
    hit = np.flatnonzero(ok & okp & (own > scale) & (near < 0.5 * own))
    out = set()
    for m in hit:
        out |= {int(m), int(k[m])}
    return out


def _cost3d(st, P, j, group) -> float:
    pred, scale = predict3d(st, j)
    d = np.linalg.norm(P[group] - pred[group], axis=1) / np.minimum(scale[group], 1e6)
    return float(np.nansum(d))


def _turns(st, N, j) -> tuple[np.ndarray, np.ndarray]:
    """Angle (deg) each triangle turned since its last trusted normal, and the limit."""
    T = len(N)
    ang, lim = np.full(T, np.nan), np.full(T, np.inf)
    n0, j0 = triangle_state(st)
    for t in range(T):
        if j0[t] < 0 or not np.isfinite(N[t]).all():
            continue
        ang[t] = np.degrees(np.arccos(np.clip(float(N[t] @ n0[t]), -1.0, 1.0)))
        lim[t] = turn_limit(st, j, int(j0[t]))
    return ang, lim


def _violations(st, P, res, j, markers=None):
    """(bad pairs mask, bad triangles mask, cost) of the points P at sample j."""
    pairs, tris = st.rigid_pairs, triangles(st)
    tol = st.mset.rigid_tolerance
    e = rigid_error(P, pairs, st.rigid_ref) if st.rigid_ref is not None else np.full(len(pairs), np.nan)
    bad_p = np.nan_to_num(e, nan=0.0) > tol
    ang, lim = _turns(st, normals(P, tris), j)
    bad_t = np.nan_to_num(ang, nan=0.0) > lim
    cost = float(np.nansum(e / tol)) + float(np.nansum(np.where(np.isfinite(ang), ang / np.minimum(lim, 180.0), 0)))
    r = res if markers is None else res[list(markers)]
    cost += float(np.nansum(r))
    return bad_p, bad_t, cost


def remember(st, j, P=None, res=None) -> None:
    """Trust sample j's triangle normals and consistent 3-D points (after its checks)."""
    if P is None:
        P, res, _ = st.points(j)
    pts, fr, last = history(st)
    from app.core.ident.body import limit_px
    good = np.nan_to_num(res, nan=9.0) < limit_px(st)
    new = good & (last != j)
    if new.any():
        pts[0, new], fr[0, new] = pts[1, new], fr[1, new]
        pts[1, new], fr[1, new] = P[new], float(st.frames[j])
        last[new] = j
    tris = triangles(st)
    if not len(tris):
        return
    N = normals(P, tris)
    n0, j0 = triangle_state(st)
    for t in range(len(tris)):
        if np.isfinite(N[t]).all() and good[tris[t]].all():
            n0[t], j0[t] = N[t], j


def _prediction_cost(st, uvc, j, cams) -> float:
    """Distance of the labelled points from their predictions, in gates."""
    out = 0.0
    for c in cams:
        r = st.results[c]
        d = np.hypot(*(uvc[c] - r.predicted[j]).T)
        g = st.trackers[c].gate() if st.trackers[c] is not None else np.full(len(d), 20.0)
        out += float(np.nansum(d / np.maximum(g, 1.0)))
    return out


def check_refound(st, j, active, P) -> bool:
    """A marker found again after a gap while another marker of its segment is still lost
    could be either: kept only if its rigid distances fit it clearly better than the other
    (two wrist markers differ by their distances to the elbow), else ``ambiguous``.
    Returns True if anything changed."""
    prev = j - getattr(st, "direction", 1)
    if not 0 <= prev < len(st.frames) or st.rigid_ref is None or not len(st.rigid_pairs):
        return False
    # found again = a 3-D point after a sample without one: a marker one camera tracked on through
    # the other's gap may have drifted onto another marker's blob there (5 and 7 in combing)
    held_prev = np.stack([np.isfinite(r.uv[prev]).all(axis=1) for r in st.results]).sum(axis=0) >= 2
    P = np.array(P, float)                      # markers made ambiguous here drop out of it
    refound = np.isfinite(P).all(axis=1) & ~held_prev
    changed = False
    tol = st.mset.rigid_tolerance

    def drop(markers, reason):
        cams = sorted({c for m in markers for c in active if np.isfinite(st.results[c].uv[j, m]).all()})
        st.mark_ambiguous(j, [int(m) for m in markers], cams, reason)
        P[list(markers)] = np.nan

    for m in np.flatnonzero(refound):
        if not np.isfinite(P[m]).all():
            continue
        # a point found again after a gap must keep its distances within half the tolerance: a
        # wrong blob (clutter, another marker) a rigid distance cannot rule out at 12 % is not kept;
        # when the other end was found again at this sample too, either may be the wrong one
        sel = (st.rigid_pairs == m).any(axis=1) & np.isfinite(st.rigid_ref)
        if sel.any():
            a, b = st.rigid_pairs[sel, 0], st.rigid_pairs[sel, 1]
            d = np.linalg.norm(P[a] - P[b], axis=1)
            rel = np.abs(d - st.rigid_ref[sel]) / st.rigid_ref[sel]
            worst = int(np.nanargmax(np.nan_to_num(rel, nan=-1.0)))
            if np.isfinite(rel[worst]) and rel[worst] > 0.5 * tol:
                o = int(b[worst] if a[worst] == m else a[worst])
                blame = [m]
                if refound[o] and np.isfinite(P[o]).all():
                    # both found again here: the one whose other distances hold is kept
                    fm, fo = _worst_other(st, P, m, o), _worst_other(st, P, o, m)
                    if fm <= 0.5 * tol < fo:
                        blame = [o]
                    elif not fo <= 0.5 * tol < fm:
                        blame = [m, o]
                bad = blame[0]
                other = o if bad == m else m
                drop(blame, f"found again after a gap, but its distance to marker {other + 1} is "
                            f"{100 * rel[worst]:.0f} % off the segment's (above half the tolerance)"
                            + (f"; marker {o + 1}, found again too, may be the wrong one" if len(blame) == 2 else ""))
                changed = True
                if m not in blame:
                    refound[o] = False
                continue
        lost_now = ~np.isfinite(P).all(axis=1)
        rivals = [o for o in st.mset.neighbours(m) if lost_now[o] and not held_prev[o]] + \
                 [o for o in st.mset.neighbours(m) if lost_now[o] and held_prev[o]]
        if not rivals:
            continue
        mine = body_error(st, j, m, P[m])
        for o in rivals:
            theirs = body_error(st, j, o, P[m], exclude=m)
            if theirs <= 2.0 * mine + 0.1:
                drop([m], f"found again after a gap while marker {o + 1} of its segment is lost, and its "
                          f"distances fit marker {o + 1} as well")
                changed = True
                break
    return changed


def _worst_other(st, P, m, skip) -> float:
    """Marker m's largest relative change of a rigid distance at the points P, leaving out
    its distance to ``skip`` (inf when no other distance is known)."""
    sel = (st.rigid_pairs == m).any(axis=1) & ~(st.rigid_pairs == skip).any(axis=1) & np.isfinite(st.rigid_ref)
    if not sel.any():
        return np.inf
    a, b = st.rigid_pairs[sel, 0], st.rigid_pairs[sel, 1]
    rel = np.abs(np.linalg.norm(P[a] - P[b], axis=1) - st.rigid_ref[sel]) / st.rigid_ref[sel]
    return float(np.nanmax(rel)) if np.isfinite(rel).any() else np.inf


def _fast_clear(st, j, P, res) -> bool:
    """The usual sample - every marker labelled, consistent, its rigid distances and triangles as
    they were, each point near its own 3-D prediction - checked in one compiled call
    (:mod:`.fastcheck`) and remembered.  False: let :func:`check` look closer."""
    from app.core.ident.fastcheck import clear

    T = len(st.mset.triangles)
    N = np.empty((T, 3))
    if not clear(st, j, P, res, N):
        return False
    pts, fr, last = history(st)
    new = last != j
    if new.all():                               # the usual sample: every marker shifts in
        pts[0], fr[0] = pts[1], fr[1]
        pts[1], fr[1] = P, float(st.frames[j])
        last.fill(j)
    else:
        pts[0, new], fr[0, new] = pts[1, new], fr[1, new]
        pts[1, new], fr[1, new] = P[new], float(st.frames[j])
        last[new] = j
    if T:
        n0, j0 = triangle_state(st)
        n0[:] = N
        j0[:] = j
    return True


def check(st, j, active, P=None, res=None) -> None:
    """Look for a label exchange at sample j among the cameras ``active`` (those that moved).
    ``P``, ``res``: the sample's reconstruction, if already made."""
    if st.rigid_ref is None or not active:
        return
    if P is None:
        P, res, _ = st.points(j)
    if _fast_clear(st, j, P, res):
        return
    if check_refound(st, j, active, P):
        P, res, _ = st.points(j)
    uv = st.uv(j)
    bad_p, bad_t, cost0 = _violations(st, P, res, j)
    jump = _jump_cue(st, P, j)
    if not bad_p.any() and not bad_t.any() and not jump:
        remember(st, j, P, res)
        return
    tris = triangles(st)
    involved = set(jump)
    for k in np.flatnonzero(bad_p):
        involved |= set(st.rigid_pairs[k].tolist())
    for k in np.flatnonzero(bad_t):
        involved |= set(tris[k].tolist())
    group = sorted(involved)[:MAX_GROUP]
    cues = ([f"rigid distance {'/'.join(f'{a + 1}-{b + 1}' for a, b in st.rigid_pairs[bad_p])}"] if bad_p.any() else []) + \
           ([f"triangle {'/'.join('-'.join(str(x + 1) for x in tris[k]) for k in np.flatnonzero(bad_t))} turned "
             "faster than a body segment can"] if bad_t.any() else []) + \
           ([f"3-D points of {', '.join(str(m + 1) for m in sorted(jump))} nearer another marker's prediction "
             "than their own"] if jump else [])
    modes = [tuple(active)] + ([(c,) for c in active] if len(active) > 1 else [])
    scored = []
    hard_ok = not bad_p.any() and not bad_t.any()
    for cams in modes:
        for perm in itertools.permutations(group):
            if perm == tuple(group) and (not hard_ok or cams != modes[0]):
                continue
            trial = uv.copy()
            for c in cams:
                trial[c, group] = uv[c, list(perm)]
            rec = reconstruct(st.cals, trial[:, None])
            Q, rr = rec.xyz[0], rec.residual_px[0]
            bp, bt, cst = _violations(st, Q, rr, j, group)
            if bp.any() or bt.any() or (np.nan_to_num(rr[group], nan=0.0) > 1.0).any() \
                    or not _within_gates(st, trial, j, cams, group):
                continue
            scored.append((cst + 0.2 * _prediction_cost(st, trial, j, cams) + _cost3d(st, Q, j, group), cams, perm))
    scored.sort(key=lambda x: x[0])
    if scored and (len(scored) == 1 or scored[0][0] * CLEAR_MARGIN + 0.5 < scored[1][0]
                   or _same_labels(uv, scored[0], scored[1], group)):
        cst, cams, perm = scored[0]
        if perm == tuple(group):                        # the labels as they are win
            remember(st, j)
            return
        _apply(st, j, cams, group, perm)
        moved = sorted({group[i] + 1 for i, p in enumerate(perm) if p != group[i]})
        st.events.append({"kind": "exchange", "sample": int(j), "frame": int(st.frames[j]),
                          "cameras": [c + 1 for c in cams], "markers": moved, "cue": "; ".join(cues),
                          "cost_before": round(cost0, 3), "cost_after": round(float(cst), 3)})
        remember(st, j)
        return
    joint = [x for x in scored if x[1] == tuple(active)]
    if len(joint) >= 2 and WINDOW > 1 and getattr(st, "pending", None) is None:
        # not clear at this sample: follow the cheapest labelling for a few samples and let the
        # sum over the window decide between the joint candidates (the label sequence with the
        # lowest total cost), rather than deciding greedily here
        _apply(st, j, joint[0][1], group, joint[0][2])
        base = {m: joint[0][2][i] for i, m in enumerate(group)}        # label m <- original label base[m]
        cands = []
        for cst, cams, perm in joint[:6]:
            # relative to the labels now in place: label m takes the point now labelled rel[m]
            want = {m: perm[i] for i, m in enumerate(group)}
            inv = {v: k for k, v in base.items()}
            cands.append(({m: inv[want[m]] for m in group}, float(cst)))
        st.pending = {"j0": int(j), "group": list(group), "cams": list(active), "cands": cands,
                      "cues": "; ".join(cues), "n": 1}
        return
    why = "; ".join(cues) + (" and no relabelling of markers " + ", ".join(str(m + 1) for m in group) +
                             (" settles it" if not scored else " is clearly the best"))
    st.mark_ambiguous(j, group, active, why)


WINDOW = 4                  # samples an unclear exchange is followed before it is decided


def _apply(st, j, cams, group, perm) -> None:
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


def window_step(st, j) -> None:
    """Add sample j (labelled, after its checks) to a pending decision; decide when the window is full."""
    pend = getattr(st, "pending", None)
    if pend is None or j == pend["j0"]:
        return
    P, res, _ = st.points(j)
    tol = st.mset.rigid_tolerance
    for k, (rel, cst) in enumerate(pend["cands"]):
        Q = P.copy()
        for m, src in rel.items():
            Q[m] = P[src]
        e = rigid_error(Q, st.rigid_pairs, st.rigid_ref) if st.rigid_ref is not None else np.zeros(0)
        pend["cands"][k] = (rel, cst + float(np.nansum(np.minimum(e / tol, 3.0))))
    pend.setdefault("samples", []).append(int(j))
    pend["n"] += 1
    if pend["n"] >= WINDOW:
        window_flush(st)


def window_flush(st) -> None:
    """Decide a pending exchange over the samples followed: relabel them all with the cheapest
    candidate if it is clearly the cheapest, else make the markers ambiguous over the window."""
    pend = getattr(st, "pending", None)
    if pend is None:
        return
    st.pending = None
    samples = [pend["j0"], *pend.get("samples", [])]
    order = sorted(range(len(pend["cands"])), key=lambda k: pend["cands"][k][1])
    best, second = pend["cands"][order[0]], pend["cands"][order[1]]
    group, cams = pend["group"], pend["cams"]
    frames = [int(st.frames[x]) for x in samples]
    if best[1] * CLEAR_MARGIN + 0.5 < second[1]:
        rel = best[0]
        if any(src != m for m, src in rel.items()):
            src_idx = [rel[m] for m in group]
            for c in cams:
                r = st.results[c]
                for x in samples:
                    for k in ("uv", "det_index", "confidence", "status"):
                        a = getattr(r, k)
                        a[x, group] = a[x, src_idx].copy()
                new = np.arange(st.M)
                new[group] = src_idx
                if st.trackers[c] is not None:          # the tracker follows the relabelled points
                    st.trackers[c].relabel(new)
                old_to_new = {int(o): m for m, o in enumerate(new)}
                at = set(samples)
                st.followed = {(cc, x, old_to_new[m] if cc == c and x in at else m) for cc, x, m in st.followed}
            pts, fr, last = history(st)
            new = np.arange(st.M)
            new[group] = src_idx
            pts[:] = pts[:, new]
            fr[:] = fr[:, new]
            last[:] = last[new]
            triangle_state(st)[1][:] = -1                   # the triangles' references are re-taken
            remember(st, samples[-1])
            st.events.append({"kind": "exchange", "sample": int(pend["j0"]), "frame": frames[0],
                              "cameras": [c + 1 for c in cams],
                              "markers": sorted(m + 1 for m, src in rel.items() if src != m),
                              "cue": pend["cues"] + f"; decided over camera-1 frames {frames[0]}..{frames[-1]}"})
        return
    for x in samples:
        st.mark_ambiguous(x, group, cams, pend["cues"] + f" and over camera-1 frames {frames[0]}..{frames[-1]} no "
                          "labelling of markers " + ", ".join(str(m + 1) for m in group) + " is clearly the best")


def _within_gates(st, uvc, j, cams, group) -> bool:
    """Every relabelled point lies within its marker's gate around its prediction."""
    for c in cams:
        t = st.trackers[c]
        if t is None:
            continue
        d = np.hypot(*(uvc[c, group] - st.results[c].predicted[j, group]).T)
        if (np.nan_to_num(d, nan=0.0) > t.gate()[group]).any():
            return False
    return True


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
                          "of another set-up or image size, or a wrong --offset" + _offset_hint(st))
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
                              "those markers in each camera" + _offset_hint(st))
        _, c, perm = found[0]
        mapping = {group[i]: perm[i] for i in range(len(group))}
        permute_camera(c, mapping, j)
        st.events.append({"kind": "seed_exchange", "sample": int(j), "frame": fr, "cameras": [c + 1],
                          "markers": sorted(m + 1 for m, p in mapping.items() if m != p),
                          "cue": f"the cameras disagreed (residual up to {np.nanmax(res[group]):.1f} px)"})
        P, res, per = st.points(j)
    st.base_residual_px = float(np.nanmedian(res)) if np.isfinite(res).any() else None
    st.rigid_ref = np.where(np.nan_to_num(res, nan=9e9)[st.rigid_pairs].max(axis=1) < gate,
                            np.linalg.norm(P[st.rigid_pairs[:, 0]] - P[st.rigid_pairs[:, 1]], axis=1), np.nan) \
        if len(st.rigid_pairs) else np.zeros(0)
    remember(st, j)


def _offset_hint(st) -> str:
    """What to say about the camera offset when labels do not meet."""
    sync = getattr(st.spec, "sync", None) or {}
    if sync.get("method") != "auto":
        return ""
    verdict = (sync.get("evidence") or {}).get("verdict", "unknown")
    return (f"; the camera offset {st.spec.offsets[1]} was found automatically ({verdict}): if the motion "
            "does not tell the cameras apart, give it with --offset N")


def _implausibility(st, P) -> float:
    """How implausible the body of points P is: joint angles outside the set's ranges, the ruler."""
    score = 0.0
    if st.mset.has_angles and np.isfinite(P).all():
        from app.core.kinematics.angles import joint_angles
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
