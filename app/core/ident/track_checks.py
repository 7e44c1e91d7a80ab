"""Checks a 3-D pipeline runs after 2-D tracking (:mod:`app.core.ident.track`) to find the samples
to fix and :func:`~app.core.ident.track.retrack`: rigid distances that change, and the marker pairs
whose exchange would explain a large reprojection residual."""
from __future__ import annotations

import numpy as np

from app.core.errors import ArmcapError


def segment_length_outliers(points3d, pairs, tol_frac: float = 0.1) -> np.ndarray:
    """Frames where a distance that should be rigid departs from its median.

    ``points3d (F, M, 3)`` (any length unit); ``pairs``: sequence of
    ``(i, j)`` 0-based marker indices whose distance should stay constant
    (e.g. ``(4, 5)``, the wrist markers 5-6).  Returns bool ``(F, len(pairs))``:
    True where ``|d - median(d)| > tol_frac * median(d)``; False where a
    point is missing.  Such frames point at a swapped or misplaced marker.
    """
    P = np.asarray(points3d, float)
    if P.ndim != 3 or P.shape[2] != 3:
        raise ArmcapError(f"points3d must be (F, M, 3), got shape {P.shape}")
    pairs = np.asarray(pairs, int).reshape(-1, 2)
    if pairs.size and (pairs.min() < 0 or pairs.max() >= P.shape[1]):
        raise ArmcapError(f"marker pair index outside 0..{P.shape[1] - 1}")
    d = np.linalg.norm(P[:, pairs[:, 0]] - P[:, pairs[:, 1]], axis=2)    # (F, npairs)
    out = np.zeros(d.shape, bool)
    for k in range(d.shape[1]):
        ok = np.isfinite(d[:, k])
        if ok.any():
            med = np.median(d[ok, k])
            out[ok, k] = np.abs(d[ok, k] - med) > tol_frac * med
    return out


def swap_candidates(residual_px, threshold: float) -> list[tuple[int, tuple[int, int]]]:
    """Samples where a label swap between two markers probably starts.

    ``residual_px (F, M)``: a per-point 2-D consistency residual in pixels,
    e.g. the reprojection error of the 3-D point reconstructed from all
    cameras (NaN = no point).  A swap in one camera makes *two* markers
    inconsistent at once, and it persists until fixed.  Returned: a list of
    ``(sample_index, (m1, m2))`` - each sample where two or more markers
    exceed ``threshold`` and at least one of them did not in the previous
    sample; ``m1, m2`` are the two largest residuals there.  These are the
    places to fix a label and :func:`retrack`.
    """
    R = np.asarray(residual_px, float)
    if R.ndim != 2:
        raise ArmcapError(f"residual_px must be (F, M), got shape {R.shape}")
    over = np.where(np.isfinite(R), R, -np.inf) > threshold
    out = []
    for f in range(R.shape[0]):
        if over[f].sum() < 2:
            continue
        if f > 0 and not (over[f] & ~over[f - 1]).any():
            continue
        idx = np.flatnonzero(over[f])
        top = idx[np.argsort(-R[f, idx])[:2]]
        out.append((f, (int(min(top)), int(max(top)))))
    return out
