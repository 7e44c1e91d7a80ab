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

from app.core.ident.exchange import _hist, predict3d


def fresh_prediction(st, j) -> np.ndarray:
    """(M, 3) mm: the constant-velocity 3-D prediction at sample j of the markers whose last two
    trusted points are the two samples before j in the sweep's direction (NaN for the others).
    The same extrapolation as :func:`.exchange.predict3d`, for the markers it is fresh for."""
    out = np.full((st.M, 3), np.nan)
    prev = j - st.direction
    if not 0 <= prev < len(st.frames):
        return out
    pts, fr, _ = _hist(st)
    fresh = (fr[1] == float(st.frames[prev])) & (fr[0] != fr[1]) & np.isfinite(fr[0])
    if fresh.any():
        f1 = fr[1, fresh, None]
        p1 = pts[1, fresh]
        out[fresh] = p1 + (p1 - pts[0, fresh]) * ((float(st.frames[j]) - f1) / (f1 - fr[0, fresh, None]))
    return out


def _projector(cal):
    """xyz (K, 3) -> observed pixels (K, 2) of a calibration: the DLT as one (4, 3) matrix
    product when it has no distortion, else its own :meth:`project`."""
    if getattr(cal, "distortion", None) is not None:
        return cal.project
    L = np.asarray(cal.L, float)
    A = np.array([[L[0], L[4], L[8]], [L[1], L[5], L[9]], [L[2], L[6], L[10]], [L[3], L[7], 1.0]])

    def project(xyz):
        h = xyz @ A[:3] + A[3]
        return h[:, :2] / h[:, 2:]
    return project


def view_prior(st, j, c, pred3=None) -> np.ndarray:
    """(M, 2) pixels: where camera c should see each marker at sample j, from the fresh 3-D
    prediction (NaN where there is none)."""
    if pred3 is None:
        pred3 = fresh_prediction(st, j)
    out = np.full((st.M, 2), np.nan)
    ok = np.isfinite(pred3[:, 0])
    if ok.any():
        proj = st.normals.get("projectors")
        if proj is None:
            proj = st.normals["projectors"] = [_projector(cal) for cal in st.cals]
        out[ok] = proj[c](pred3[ok])
    return out


def hand_priors(st, j, cameras) -> None:
    """Give each of the ``cameras`` stepping at sample j its projected 3-D prediction."""
    if st.spec.track.method == "thesis" or st.rigid_ref is None:
        return
    pred3 = fresh_prediction(st, j)
    if not np.isfinite(pred3[:, 0]).any():
        return
    for c in cameras:
        tr = st.trackers[c]
        if tr is not None:
            tr.set_prior(st.results[c].frames[j], view_prior(st, j, c, pred3))
