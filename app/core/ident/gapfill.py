"""Explicit gap filling of one marker's 2-D (or 3-D) trajectory (SPEC §5, GUIDE "gaps stay gaps").

Gaps stay gaps until the operator asks for a fill, for one marker and a
sample range.  A fill is refused, with the reason, when a gap in the range

* is longer than ``max_gap`` samples (default :data:`DEFAULT_MAX_GAP`), or
* touches either end of the data (no known sample before or after it: that
  would be extrapolation), or
* has too few known samples around it for the method (cubic needs four).

Methods: ``"linear"`` (straight line between the two samples bounding the
gap) and ``"cubic"`` (a not-a-knot cubic spline, :class:`scipy.interpolate.CubicSpline`,
through up to :data:`CUBIC_SUPPORT` known samples on each side - exact on a
cubic trajectory).  The abscissa is the frame number, so unevenly spaced
samples are interpolated correctly.

Arrays: ``frames (F,)`` frame numbers (increasing); ``values (F, D)`` (D = 2
pixels, or 3 mm); ``known (F,)`` bool - the samples that may support a fit
(observed, not themselves filled).  A gap is a maximal run of samples that
are not finite in ``values``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline

from app.core.errors import ArmcapError

METHODS = ("linear", "cubic")
DEFAULT_MAX_GAP = 10
#: Known samples used on each side of a gap by the cubic method.
CUBIC_SUPPORT = 4


class GapFillError(ArmcapError):
    """A requested gap fill was refused; the message says why."""


@dataclass(frozen=True)
class Gap:
    """Samples ``start..stop-1`` (indices, stop exclusive) have no value."""
    start: int
    stop: int

    @property
    def length(self) -> int:
        return self.stop - self.start


def find_gaps(missing) -> list[Gap]:
    """Maximal runs of True in ``missing (F,)`` -> list of :class:`Gap`."""
    m = np.asarray(missing, bool).ravel()
    if not m.size:
        return []
    edges = np.diff(np.concatenate([[0], m.astype(np.int8), [0]]))
    starts = np.flatnonzero(edges == 1)
    stops = np.flatnonzero(edges == -1)
    return [Gap(int(a), int(b)) for a, b in zip(starts, stops)]


def plan_fill(values, known, start: int, stop: int, method: str = "linear",
              max_gap: int = DEFAULT_MAX_GAP, what: str = "marker") -> list[Gap]:
    """The gaps a fill of samples ``start..stop-1`` would fill; raise :class:`GapFillError` if refused.

    A gap that only partly overlaps the range counts with its whole length
    (a gap is judged as it is, not as the range cuts it).
    """
    v = np.asarray(values, float)
    if v.ndim == 1:
        v = v[:, None]
    F = len(v)
    if method not in METHODS:
        raise GapFillError(f"unknown gap-fill method '{method}' (use {' or '.join(METHODS)})")
    if isinstance(max_gap, bool) or int(max_gap) != max_gap or max_gap < 1:
        raise GapFillError(f"maximum gap length must be a whole number >= 1 (got {max_gap!r})")
    start, stop = max(0, int(start)), min(F, int(stop))
    if stop <= start:
        raise GapFillError(f"empty sample range {start}..{stop - 1}")
    missing = ~np.isfinite(v).all(axis=1)
    known = np.asarray(known, bool) & ~missing
    gaps = [g for g in find_gaps(missing) if g.stop > start and g.start < stop]
    if not gaps:
        raise GapFillError(f"{what} has no gap in samples {start}..{stop - 1}")
    for g in gaps:
        where = f"the gap in samples {g.start}..{g.stop - 1} ({g.length} sample{'s' if g.length != 1 else ''})"
        if g.start == 0 or g.stop == F or not known[: g.start].any() or not known[g.stop:].any():
            side = "start" if g.start == 0 or not known[: g.start].any() else "end"
            raise GapFillError(f"{what}: {where} reaches the {side} of the data; filling it would be "
                               "extrapolation, which armcap does not do")
        if g.length > max_gap:
            raise GapFillError(f"{what}: {where} is longer than the maximum of {int(max_gap)} samples "
                               "for gap filling; re-track or label it instead")
        if method == "cubic":
            nb, na = int(known[: g.start].sum()), int(known[g.stop:].sum())
            if nb + na < 4 or nb < 1 or na < 1:
                raise GapFillError(f"{what}: {where} has only {nb + na} known samples around it; the cubic "
                                   "method needs 4 (use linear)")
    return gaps


def fill(frames, values, known, start: int, stop: int, method: str = "linear",
         max_gap: int = DEFAULT_MAX_GAP, what: str = "marker"):
    """Fill the gaps of ``values`` within samples ``start..stop-1``.

    Returns ``(new_values (F, D), filled (F,) bool)``: a copy with the filled
    samples set, and which samples were filled.  Nothing is filled (an error
    is raised) if any gap in the range is refused (see :func:`plan_fill`).
    """
    t = np.asarray(frames, float).ravel()
    v = np.asarray(values, float)
    squeeze = v.ndim == 1
    if squeeze:
        v = v[:, None]
    if len(t) != len(v):
        raise GapFillError(f"{len(t)} frame numbers for {len(v)} samples")
    gaps = plan_fill(v, known, start, stop, method, max_gap, what)
    missing = ~np.isfinite(v).all(axis=1)
    ok = np.asarray(known, bool) & ~missing
    out = v.copy()
    filled = np.zeros(len(v), bool)
    lo_r, hi_r = max(0, int(start)), min(len(v), int(stop))
    for g in gaps:
        before = np.flatnonzero(ok[: g.start])
        after = g.stop + np.flatnonzero(ok[g.stop:])
        if method == "linear":
            sup = np.array([before[-1], after[0]])
        else:
            sup = np.concatenate([before[-CUBIC_SUPPORT:], after[:CUBIC_SUPPORT]])
        idx = np.arange(max(g.start, lo_r), min(g.stop, hi_r))
        if method == "linear":
            t0, t1 = t[sup]
            w = ((t[idx] - t0) / (t1 - t0))[:, None]
            out[idx] = (1 - w) * v[sup[0]] + w * v[sup[1]]
        else:
            out[idx] = CubicSpline(t[sup], v[sup], axis=0, bc_type="not-a-knot")(t[idx])
        filled[idx] = True
    return (out[:, 0] if squeeze else out), filled
