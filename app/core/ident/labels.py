"""Operator label editing on one camera's tracked markers (SPEC §5) - pure functions, no Qt.

A camera's labels are a :class:`LabelState`: the :class:`~app.core.ident.track.TrackResult`
(``uv (F, M, 2)`` pixels, NaN in gaps; ``status (F, M)``; ``confidence``;
``predicted``; ``det_index``; ``frames (F,)``) plus ``hidden (F, M)`` bool -
the points the operator marked as hidden (occluded) in that sample, which a
re-track leaves missing.  Samples are indexed ``i`` (0..F-1), markers ``m``
(0..M-1; marker number = m + 1).

Every operation returns a *new* state and leaves its input untouched, so
the undo commands keep both and the operations are testable without Qt:

* :func:`place_marker` (label a blob / move a marker), :func:`delete_marker`,
  :func:`swap_labels`, :func:`hide_marker`, :func:`fill_gap`,
  :func:`retrack_labels`;
* :func:`make_patch` / :func:`apply_patch`: the rows two states differ in,
  so a command stores only what it changed.

Labels placed in the first :data:`SEED_SAMPLES` samples are the tracking
seeds (status SEEDED); elsewhere an operator label is EDITED.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.core.errors import ArmcapError
from app.core.ident import gapfill
from app.core.ident.track import retrack
from app.core.ident.track_types import PointStatus, TrackResult, TrackSettings
from app.core.kinematics.markers import MARKER_NAMES, N_MARKERS

SEED_SAMPLES = 2
#: Another marker this close (px) to a newly placed one at the same sample loses its label.
SAME_BLOB_PX = 1.0
_ROW_ARRAYS = ("uv", "status", "confidence", "predicted", "det_index")
KNOWN_STATUSES = (PointStatus.SEEDED, PointStatus.TRACKED, PointStatus.EDITED)


@dataclass(frozen=True)
class LabelState:
    """One camera's labels: ``track`` and ``hidden (F, M)`` bool (see module doc)."""
    track: TrackResult
    hidden: np.ndarray

    @classmethod
    def of(cls, track: TrackResult, hidden=None) -> "LabelState":
        h = np.zeros(track.status.shape, bool) if hidden is None else np.asarray(hidden, bool).copy()
        if h.shape != track.status.shape:
            raise ArmcapError(f"hidden mask {h.shape} does not match the track {track.status.shape}")
        return cls(track, h)

    @property
    def n_samples(self) -> int:
        return self.track.n_samples

    @property
    def n_markers(self) -> int:
        return self.track.n_markers

    def copy(self) -> "LabelState":
        return LabelState(self.track.copy(), self.hidden.copy())

    def sample_of(self, frame: int) -> int | None:
        """Sample index of frame number ``frame``, or None when that frame is not a sample."""
        f = self.track.frames
        i = int(np.searchsorted(f, frame))
        if i < len(f) and f[i] == frame:
            return i
        hit = np.flatnonzero(f == frame)            # frames need not be sorted (backward runs)
        return int(hit[0]) if hit.size else None

    def equals(self, other: "LabelState") -> bool:
        """Exact equality of every array (NaN equal to NaN) - for tests and no-op detection."""
        a, b = self.track, other.track
        return (all(np.array_equal(getattr(a, k), getattr(b, k), equal_nan=getattr(a, k).dtype.kind == "f")
                    for k in _ROW_ARRAYS + ("frames",))
                and np.array_equal(self.hidden, other.hidden) and a.settings == b.settings)


def empty_labels(frames, n_markers: int = N_MARKERS, settings: TrackSettings | None = None) -> LabelState:
    """No labels yet over samples with frame numbers ``frames (F,)``."""
    frames = np.asarray(frames, dtype=np.int64).reshape(-1)
    F, M = len(frames), int(n_markers)
    tr = TrackResult(np.full((F, M, 2), np.nan), np.zeros((F, M), np.int8), np.zeros((F, M)),
                     np.full((F, M, 2), np.nan), np.full((F, M), -1, np.int64), frames.copy(),
                     settings or TrackSettings())
    return LabelState.of(tr)


def marker_label(m: int) -> str:
    """'3 (shoulder)' for marker index ``m`` (0-based)."""
    name = MARKER_NAMES.get(m + 1)
    return f"{m + 1} ({name})" if name else f"{m + 1}"


# --------------------------------------------------------------------------- checks
def _check(state: LabelState, i: int, *markers: int) -> None:
    if not 0 <= i < state.n_samples:
        raise ArmcapError(f"sample {i} is outside 0..{state.n_samples - 1}")
    for m in markers:
        if not 0 <= m < state.n_markers:
            raise ArmcapError(f"marker {m + 1} is outside 1..{state.n_markers}")


def _operator_status(i: int) -> PointStatus:
    return PointStatus.SEEDED if i < SEED_SAMPLES else PointStatus.EDITED


# --------------------------------------------------------------------------- single-point edits
def place_marker(state: LabelState, i: int, m: int, uv, det_index: int = -1) -> LabelState:
    """Marker ``m`` at sample ``i`` placed at ``uv = (u, v)`` px by the operator (label or move).

    Status SEEDED in the seed samples, EDITED elsewhere; confidence 1; the
    hidden mark is cleared.  Another marker already at the same spot
    (within :data:`SAME_BLOB_PX`) in that sample loses its label: a blob has
    one number.
    """
    _check(state, i, m)
    p = np.asarray(uv, float).reshape(2)
    if not np.isfinite(p).all():
        raise ArmcapError("a marker position must be two finite pixel coordinates")
    tr = state.track.copy()
    hidden = state.hidden.copy()
    others = [k for k in range(state.n_markers) if k != m and np.isfinite(tr.uv[i, k]).all()
              and np.hypot(*(tr.uv[i, k] - p)) <= SAME_BLOB_PX]
    for k in others:
        _clear(tr, i, k)
    tr.uv[i, m] = p
    tr.status[i, m] = _operator_status(i)
    tr.confidence[i, m] = 1.0
    tr.det_index[i, m] = int(det_index)
    hidden[i, m] = False
    return LabelState(tr, hidden)


move_marker = place_marker


def _clear(tr: TrackResult, i: int, m: int) -> None:
    tr.uv[i, m] = np.nan
    tr.status[i, m] = PointStatus.MISSING
    tr.confidence[i, m] = 0.0
    tr.det_index[i, m] = -1


def delete_marker(state: LabelState, i: int, m: int) -> LabelState:
    """Marker ``m`` has no position at sample ``i`` (MISSING); the hidden mark is cleared."""
    _check(state, i, m)
    tr = state.track.copy()
    hidden = state.hidden.copy()
    _clear(tr, i, m)
    hidden[i, m] = False
    return LabelState(tr, hidden)


def hide_marker(state: LabelState, i: int, m: int, hidden: bool = True) -> LabelState:
    """Mark marker ``m`` hidden (occluded) at sample ``i``: no position, and a
    re-track leaves it missing there.  ``hidden=False`` only clears the mark."""
    _check(state, i, m)
    tr = state.track.copy()
    h = state.hidden.copy()
    if hidden:
        _clear(tr, i, m)
    h[i, m] = bool(hidden)
    return LabelState(tr, h)


def swap_labels(state: LabelState, i: int, a: int, b: int) -> LabelState:
    """Exchange the labels of markers ``a`` and ``b`` at sample ``i`` (both become operator labels).

    A missing side swaps too: if ``b`` had no position, ``a`` becomes missing
    and ``b`` takes ``a``'s position.  Hidden marks are exchanged.
    """
    _check(state, i, a, b)
    if a == b:
        return state.copy()
    tr = state.track.copy()
    h = state.hidden.copy()
    pa, pb = tr.uv[i, a].copy(), tr.uv[i, b].copy()
    da, db = tr.det_index[i, a], tr.det_index[i, b]
    for m, p, d in ((a, pb, db), (b, pa, da)):
        if np.isfinite(p).all():
            tr.uv[i, m] = p
            tr.status[i, m] = _operator_status(i)
            tr.confidence[i, m] = 1.0
            tr.det_index[i, m] = d
        else:
            _clear(tr, i, m)
    h[i, a], h[i, b] = state.hidden[i, b], state.hidden[i, a]
    return LabelState(tr, h)


# --------------------------------------------------------------------------- range edits
def fill_gap(state: LabelState, m: int, start: int, stop: int, method: str = "linear",
             max_gap: int = gapfill.DEFAULT_MAX_GAP) -> LabelState:
    """Interpolate marker ``m``'s gaps within samples ``start..stop-1`` (stop exclusive).

    Supported by the observed samples (seeded, tracked, edited - not earlier
    fills); filled points get status FILLED, confidence 0, and lose any
    hidden mark.  Refused with :class:`~app.core.ident.gapfill.GapFillError` (gap
    longer than ``max_gap``, at either end, too little support).
    """
    _check(state, 0, m)
    tr = state.track
    known = np.isin(tr.status[:, m], [int(s) for s in KNOWN_STATUSES])
    new_uv, filled = gapfill.fill(tr.frames, tr.uv[:, m], known, start, stop, method, max_gap,
                                  what=f"marker {marker_label(m)}")
    out = tr.copy()
    h = state.hidden.copy()
    out.uv[filled, m] = new_uv[filled]
    out.status[filled, m] = PointStatus.FILLED
    out.confidence[filled, m] = 0.0
    out.det_index[filled, m] = -1
    h[filled, m] = False
    return LabelState(out, h)


def retrack_labels(state: LabelState, detections, from_index: int, direction: int = +1,
                   settings: TrackSettings | None = None) -> LabelState:
    """Re-track from sample ``from_index`` forward (+1) or backward (-1) with :func:`app.core.ident.track.retrack`.

    Operator labels in the re-tracked part stay (EDITED and SEEDED points
    are held fixed), hidden points stay missing.  ``detections``: the ``F``
    per-sample ``(N_i, 2)`` pixel arrays.
    """
    _check(state, from_index)
    tr = state.track.copy()
    seeded = tr.status == PointStatus.SEEDED
    tr.status[seeded] = PointStatus.EDITED          # held fixed by keep_edits
    out = retrack(tr, detections, from_index, direction, settings=settings, keep_edits=True)
    keep_seed = seeded & (out.status == PointStatus.EDITED)
    out.status[keep_seed] = PointStatus.SEEDED
    h = state.hidden
    out.uv[h] = np.nan
    out.status[h] = PointStatus.MISSING
    out.confidence[h] = 0.0
    out.det_index[h] = -1
    return LabelState(out, h.copy())


# --------------------------------------------------------------------------- helpers for the views
def snap(uv, detections, radius_px: float):
    """Nearest detection ``(N, 2)`` to ``uv`` within ``radius_px`` -> ``(index, (u, v))``, or ``(None, None)``."""
    d = np.asarray(detections, float).reshape(-1, 2)
    if not len(d):
        return None, None
    dist = np.hypot(d[:, 0] - uv[0], d[:, 1] - uv[1])
    j = int(np.nanargmin(dist)) if np.isfinite(dist).any() else -1
    if j < 0 or dist[j] > radius_px:
        return None, None
    return j, d[j].copy()


def marker_at(state: LabelState, i: int, uv, radius_px: float) -> int | None:
    """The labelled marker nearest ``uv`` at sample ``i`` within ``radius_px``, or None."""
    p = state.track.uv[i]
    dist = np.hypot(p[:, 0] - uv[0], p[:, 1] - uv[1])
    if not np.isfinite(dist).any():
        return None
    m = int(np.nanargmin(dist))
    return m if dist[m] <= radius_px else None


def next_to_label(state: LabelState, samples: int = SEED_SAMPLES) -> tuple[int, int] | None:
    """Guided first labelling: the first ``(sample, marker)`` of the seed samples
    that has neither a position nor a hidden mark, or None when the seeds are complete."""
    for i in range(min(samples, state.n_samples)):
        for m in range(state.n_markers):
            if not np.isfinite(state.track.uv[i, m]).all() and not state.hidden[i, m]:
                return i, m
    return None


def seeds(state: LabelState, samples: int = SEED_SAMPLES) -> np.ndarray:
    """``(S, M, 2)`` seed positions (NaN where not labelled) for :func:`app.core.ident.track.track`."""
    return state.track.uv[: min(samples, state.n_samples)].copy()


# --------------------------------------------------------------------------- patches (what a command stores)
@dataclass(frozen=True)
class LabelPatch:
    """The rows (samples) two states differ in: ``rows (K,)`` and, per array, ``old``/``new`` values there."""
    rows: np.ndarray
    old: dict
    new: dict
    old_settings: TrackSettings
    new_settings: TrackSettings

    @property
    def empty(self) -> bool:
        return self.rows.size == 0 and self.old_settings == self.new_settings


def _rows_of(state: LabelState, rows) -> dict:
    t = state.track
    d = {k: getattr(t, k)[rows].copy() for k in _ROW_ARRAYS}
    d["hidden"] = state.hidden[rows].copy()
    return d


def make_patch(old: LabelState, new: LabelState) -> LabelPatch:
    """Rows where ``old`` and ``new`` differ in any array (NaN = NaN)."""
    if old.track.uv.shape != new.track.uv.shape or not np.array_equal(old.track.frames, new.track.frames):
        raise ArmcapError("a label patch needs two states over the same samples and markers")
    F = old.n_samples
    diff = np.zeros(F, bool)
    for k in _ROW_ARRAYS:
        a, b = getattr(old.track, k), getattr(new.track, k)
        same = (a == b) | (np.isnan(a) & np.isnan(b)) if a.dtype.kind == "f" else (a == b)
        diff |= ~same.reshape(F, -1).all(axis=1)
    diff |= (old.hidden != new.hidden).any(axis=1)
    rows = np.flatnonzero(diff)
    return LabelPatch(rows, _rows_of(old, rows), _rows_of(new, rows), old.track.settings, new.track.settings)


def apply_patch(state: LabelState, patch: LabelPatch, forward: bool = True) -> LabelState:
    """``state`` with the patch's new (``forward``) or old values written into its rows."""
    vals = patch.new if forward else patch.old
    tr = state.track.copy()
    tr.settings = patch.new_settings if forward else patch.old_settings
    h = state.hidden.copy()
    for k in _ROW_ARRAYS:
        getattr(tr, k)[patch.rows] = vals[k]
    h[patch.rows] = vals["hidden"]
    return LabelState(tr, h)


def compose_patches(first: LabelPatch, second: LabelPatch) -> LabelPatch:
    """One patch doing ``first`` then ``second`` (e.g. the steps of one drag merged into one undo step)."""
    rows = np.union1d(first.rows, second.rows).astype(np.int64)

    def pick(primary: LabelPatch, pv: dict, fallback: LabelPatch, fv: dict) -> dict:
        out = {}
        ip = {int(r): k for k, r in enumerate(primary.rows)}
        jf = {int(r): k for k, r in enumerate(fallback.rows)}
        for key in pv:
            vals = [pv[key][ip[r]] if r in ip else fv[key][jf[r]] for r in rows.tolist()]
            shape = pv[key].shape[1:]
            out[key] = np.array(vals, dtype=pv[key].dtype).reshape((len(rows),) + shape)
        return out

    return LabelPatch(rows, pick(first, first.old, second, second.old), pick(second, second.new, first, first.new),
                      first.old_settings, second.new_settings)


__all__ = ["LabelState", "LabelPatch", "empty_labels", "place_marker", "move_marker", "delete_marker",
           "hide_marker", "swap_labels", "fill_gap", "retrack_labels", "snap", "marker_at", "next_to_label",
           "seeds", "make_patch", "apply_patch", "compose_patches", "marker_label", "SEED_SAMPLES"]

