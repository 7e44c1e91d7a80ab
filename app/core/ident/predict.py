"""Predictions in 3-D, projected into each view.

Before a camera steps to sample j its tracker is handed where the markers
should appear: each marker's constant-velocity 3-D prediction from the take's
trusted 3-D history (points both cameras agreed on, :func:`.exchange.remember`)
projected through the camera's calibration, distortion included.  Both
cameras' history shapes it, and the motion is extrapolated where it happens
(in the room, not on the image plane, where perspective bends a straight
path).  A marker without a fresh trusted 3-D history (the last trusted point
not the previous sample, or only one trusted point) keeps the camera's own
2-D line: that track is then at least as fresh as the 3-D one.

The thesis tracker (``method="thesis"``) predicts from its 2-D track alone,
as in the thesis (SPEC §5).
"""
from __future__ import annotations

import numpy as np


def fresh_prediction(st, j) -> np.ndarray:
    """(M, 3) mm: the constant-velocity 3-D prediction at sample j of the markers whose last two
    trusted points are the two samples before j in the sweep's direction (NaN for the others:
    a velocity over a gap is no prediction).  The extrapolation of :func:`.exchange.predict3d`."""
    h = st.normals.get("points")
    prev = j - st.direction
    if h is None or not 0 <= prev < len(st.frames):
        return np.full((st.M, 3), np.nan)
    prev2 = prev - st.direction
    if not 0 <= prev2 < len(st.frames):
        return np.full((st.M, 3), np.nan)
    pts, fr, _ = h
    fp, fp2 = float(st.frames[prev]), float(st.frames[prev2])
    fresh = (fr[1] == fp) & (fr[0] == fp2)
    if not fresh.any():
        return np.full((st.M, 3), np.nan)
    w = (float(st.frames[j]) - fp) / (fp - fp2)
    out = pts[1] + (pts[1] - pts[0]) * w
    if not fresh.all():
        out[~fresh] = np.nan
    return out


def _projector(cal):
    """xyz (K, 3) -> observed pixels (K, 2) of a calibration: the DLT as one (4, 3) matrix
    product when it has no distortion (NaN in, NaN out), else its own :meth:`project`."""
    if getattr(cal, "distortion", None) is not None:
        return cal.project
    L = np.asarray(cal.L, float)
    A3 = np.array([[L[0], L[4], L[8]], [L[1], L[5], L[9]], [L[2], L[6], L[10]]])
    a = np.array([L[3], L[7], 1.0])

    def project(xyz):
        h = xyz @ A3 + a
        return h[:, :2] / h[:, 2:]
    return project


def _projectors(st) -> list:
    proj = st.normals.get("projectors")
    if proj is None:
        proj = st.normals["projectors"] = [_projector(cal) for cal in st.cals]
    return proj


def view_prior(st, j, c, pred3=None) -> np.ndarray:
    """(M, 2) pixels: where camera c should see each marker at sample j, from the fresh 3-D
    prediction (NaN where there is none)."""
    if pred3 is None:
        pred3 = fresh_prediction(st, j)
    return np.asarray(_projectors(st)[c](pred3), float).reshape(st.M, 2)


#: How far back (samples) a lost marker's last position beside a segment-mate is looked for.
NEIGHBOUR_LOOKBACK = 30


def neighbour_prior(st, j, c, pred) -> np.ndarray:
    """(M, 2) pixels: where camera c should see each marker it has lost (missed at the last step)
    at sample j, from a marker of the same segment that it still tracks: that marker's prediction
    ``pred (M, 2)`` plus the offset between the two where both were last seen together (the
    segment carried along, not turned).  NaN where there is none.  Kept while the lost marker's
    own line runs away with the speed it had when it was lost (a jerk's reversal): the hand is
    where the wrist and the hand's other markers are."""
    tr = st.trackers[c]
    out = np.full((st.M, 2), np.nan)
    lost = np.flatnonzero((tr._missed >= 1) & (tr._n_obs > 0))
    if not len(lost) or not st.mset.segments:
        return out
    held = (tr._missed == 0) & np.isfinite(pred).all(axis=1)
    uv = st.results[c].uv
    S = len(st.frames)
    for m in lost:
        mates = [n for n in sorted(st.mset.neighbours(int(m))) if held[n]]
        if not mates:
            continue
        k = j - st.direction
        for _ in range(NEIGHBOUR_LOOKBACK):
            if not 0 <= k < S:
                break
            if np.isfinite(uv[k, m]).all():
                both = [n for n in mates if np.isfinite(uv[k, n]).all()]
                if both:
                    out[m] = np.mean([pred[n] + (uv[k, m] - uv[k, n]) for n in both], axis=0)
                break
            k -= st.direction
    return out


def hand_priors(st, j, cameras) -> None:
    """Give each of the ``cameras`` stepping at sample j its projected 3-D prediction, and for
    the markers it has lost the prediction from their segment (:func:`neighbour_prior`)."""
    if st.rigid_ref is None or st.spec.track.method == "thesis":
        return
    pred3 = fresh_prediction(st, j)
    any3 = not np.isnan(pred3[:, 0]).all()
    proj = _projectors(st)
    for c in cameras:
        tr = st.trackers[c]
        if tr is None:
            continue
        f = float(st.results[c].frames[j])
        prior = proj[c](pred3) if any3 else None
        if prior is not None:
            tr._prior, tr._revive = (f, prior), None      # Tracker.set_prior, unchecked
            tr._pred_key = None
        if (tr._missed >= 1).any():
            near = neighbour_prior(st, j, c, tr.predict(f))
            use = np.isfinite(near).all(axis=1)
            if prior is not None:
                use &= ~np.isfinite(prior).all(axis=1)
            if use.any():
                prior = np.where(use[:, None], near, prior if prior is not None else np.nan)
                tr._prior, tr._revive = (f, prior), use
                tr._pred_key = None
