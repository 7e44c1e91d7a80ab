"""Merged blobs, and markers seen through the other camera.

Two markers whose blobs touch in one camera make one blob there, whose
centre is neither marker's (:func:`check_merges`).  Where one camera has
lost a marker another holds, the marker's 3-D prediction moved onto that
camera's ray and projected says where the lost view should see it
(:func:`project_lost`): the cross-checks look for it there, and a merge with
a marker the view has lost is still seen.
"""
from __future__ import annotations

import numpy as np

from app.core.ident.body import predict3d
from app.core.ident.track_types import PointStatus


def ray_constraints(cal, uv):
    """The two linear equations (A (2, 3), b (2,)) of the 3-D points that camera ``cal`` sees at ``uv`` (SPEC §3)."""
    L = np.asarray(cal.L, float)
    if getattr(cal, "distortion", None) is not None:
        uv = np.asarray(cal.correct(np.asarray(uv, float)[None]), float).reshape(-1)
    u, v = float(uv[0]), float(uv[1])
    A = np.array([[L[0] - L[8] * u, L[1] - L[9] * u, L[2] - L[10] * u],
                  [L[4] - L[8] * v, L[5] - L[9] * v, L[6] - L[10] * v]])
    return A, np.array([u - L[3], v - L[7]])


def project_lost(st, j, c) -> np.ndarray:
    """(M, 2) where camera c should see each marker it has lost at sample j but another camera
    holds: the point of that camera's ray nearest the marker's 3-D prediction, projected into c
    (NaN where unknown).  Predicting in 3-D, the other camera's view keeps the estimate on the marker."""
    out = np.full((st.M, 2), np.nan)
    lost = ~np.isfinite(st.results[c].uv[j]).all(axis=1)
    if not lost.any():
        return out
    pred, _ = predict3d(st, j)
    for m in np.flatnonzero(lost & np.isfinite(pred).all(axis=1)):
        for o in range(st.C):
            if o == c or not np.isfinite(st.results[o].uv[j, m]).all():
                continue
            try:
                A, b = ray_constraints(st.cals[o], st.results[o].uv[j, m])
                X = pred[m] + A.T @ np.linalg.solve(A @ A.T, b - A @ pred[m])
                out[m] = np.asarray(st.cals[c].project(X[None]), float).reshape(-1)[:2]
            except (np.linalg.LinAlgError, AttributeError, ValueError):
                continue
            break
    return out


def check_merges(st, j, active) -> None:
    """Two markers whose blobs touch in a camera make one blob there, whose centre is
    neither marker's: a labelled point that close to another marker (labelled, or
    predicted where it is lost) is made ``ambiguous`` in that camera."""
    for c in active:
        r = st.results[c]
        rad = st.radius_px[c] if c < len(st.radius_px) else 0.0
        if not rad > 0:
            continue
        touch = 2.0 * rad + 1.0
        from app.core.ident.fastcheck import apart
        if apart(r.uv[j], touch):                       # the usual case: all labelled, none touching
            continue
        lab = np.isfinite(r.uv[j]).all(axis=1)
        pos = np.where(lab[:, None], r.uv[j], r.predicted[j])
        est = project_lost(st, j, c)                    # lost here, seen elsewhere: from the 3-D prediction
        use = ~lab & np.isfinite(est).all(axis=1)
        pos[use] = est[use]
        ok = np.isfinite(pos).all(axis=1)
        idx = np.flatnonzero(ok)
        if len(idx) < 2:
            continue
        D = np.hypot(pos[idx, None, 0] - pos[None, idx, 0], pos[idx, None, 1] - pos[None, idx, 1])
        np.fill_diagonal(D, np.inf)
        ia, ib = np.nonzero((D < touch) & lab[idx][:, None])
        if not len(ia):
            continue
        bad = [(int(idx[a]), int(idx[b])) for a, b in zip(ia, ib)]
        for ma in sorted({a for a, _ in bad}):
            mb = min((b for a, b in bad if a == ma), key=lambda b: D[list(idx).index(ma), list(idx).index(b)])
            st.set_point(c, j, ma, None, PointStatus.AMBIGUOUS)
            st.events.append({"kind": "ambiguous", "sample": int(j), "frame": int(st.frames[j]), "cameras": [c + 1],
                              "markers": [ma + 1], "reason": f"its blob touches marker {mb + 1}'s in camera {c + 1} "
                              f"(centres {np.hypot(*(pos[ma] - pos[mb])):.1f} px apart, blobs ~{2 * rad:.0f} px "
                              "wide): merged, the centre is neither marker's"})
