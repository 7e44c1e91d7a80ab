"""The camera offset from the tracks' geometry: calibrated cameras tell their own offset.

Each camera's markers are tracked in 2-D on its own (from its own seeds, no
pairing needed): ``uv (F, M, 2)`` px on that camera's own frame numbers.  For
every candidate offset ``L`` in the whole range the two tracks allow (camera-1
frame ``n`` meets camera-2 frame ``n + L``, overlaps of at least
``min_overlap`` frames), the markers are triangulated over all the frames that
pair (:func:`app.core.calib.triangulate.reconstruct`) and the lag is scored by
the median reprojection residual (px) of the markers that move: at the true
offset the rays meet, a frame away they miss by about how far the markers moved
across their epipolar lines (a still marker meets at every lag and says
nothing).  The offset is the curve's minimum; its confidence is the ratio and
the difference to the runner-up minimum and the curve's shape: one sharp
minimum, or several (periodic motion: the minima and their spacing are named,
and the motion score is used as the prior to choose among them, or nobody
chooses).

The sub-frame part: around the best whole lag, camera 2's tracks are
interpolated in time (cubic through four consecutive frames) to
``n + L + d`` for ``d`` in −1..1 and the mean squared residual of a fixed set
of moving points is fitted by a parabola; its vertex is the fraction.  The
same fit on the first and on the second half of the moving frames gives two
estimates; their spread is the fraction's uncertainty (``confident`` - and used for the 3-D -
when below :data:`SUBFRAME_CONFIDENT` and the fraction itself at least
:data:`SUBFRAME_MIN`, beyond the estimate's precision).

Interlaced footage is searched at field rate: the tracks are then on field
numbers (``2 n + parity``: each field its own instant, ``unit="fields"``), the
offset is in fields and may be odd (:func:`field_offset_block`), and
:func:`field_pairs` gives the two cameras' points at camera 1's top-field
instants for the 3-D.

In: the two cameras' tracks and frame numbers, the two calibrations, an
optional motion-score prior (offset and verdict).  Out: :class:`GeometryResult`
(the curve, the chosen offset, its fraction, the runner-up, the verdict and its
reasons) and its ``sync.json`` form.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from app.core.calib.triangulate import reconstruct
from app.core.errors import ArmcapError

METHOD = "track-geometry"
MIN_SPEED_PX = 1.0        # px per frame, in both cameras: slower markers meet at every lag
MIN_POINTS = 20           # moving (frame, marker) points a lag needs to be scored
MIN_COVER = 0.4           # ... and at least this share of the best-covered lag's moving points
RIVAL_COVER = 0.5         # a rival minimum holds at least this share of the best lag's moving points
CONFIDENT_RATIO = 2.0     # the runner-up minimum's residual is at least this many times the best's ...
CONFIDENT_DIFF_PX = 0.3   # ... and this many pixels above it
RIVAL_RATIO = 1.6         # a local minimum within this ratio of the best is a rival explanation
SUBFRAME_CONFIDENT = 0.1  # frames: the largest spread of the two half-set fractions to use the fraction
SUBFRAME_STEP = 0.05      # frames between the fractions tried
SUBFRAME_MIN = 0.1        # frames: a smaller fraction is within the estimate's precision and not used
SUBFRAME_REACH = 1.5      # frames either side of the best whole lag the continuous minimum is looked for
SUBFRAME_TRUST_PX = 2.0   # px: a point whose residual is above this at every instant tried is off its marker
SUBFRAME_TRIM_FLOOR_PX = 1.0   # px: points within this at the vertex are never trimmed


def tracks_at(uv, frames, query, max_gap: float = 1.0, cubic: bool = True) -> np.ndarray:
    """Track ``uv`` (F, M, 2) on frame numbers ``frames`` (F,) at frame positions ``query`` (Q,).

    Exactly on a tracked frame: that point.  Between two tracked frames at
    most ``max_gap`` apart: interpolated, by the cubic through the four
    frames around the position where they are equally spaced and all tracked
    (``cubic``), else linearly.  NaN elsewhere (a gap stays a gap)."""
    frames = np.asarray(frames, float)
    order = np.argsort(frames)
    frames, uv = frames[order], np.asarray(uv, float)[order]
    q = np.asarray(query, float)
    out = np.full((len(q),) + uv.shape[1:], np.nan)
    n = len(frames)
    if n == 0:
        return out
    k = np.searchsorted(frames, q)                        # frames[k-1] < q <= frames[k]
    kc = np.minimum(k, n - 1)
    exact = (k < n) & (np.abs(frames[kc] - q) < 1e-9)
    out[exact] = uv[kc[exact]]
    mid = ~exact & (k > 0) & (k < n)
    if not (max_gap and mid.any()):
        return out
    a, b = k[mid] - 1, k[mid]
    gap = frames[b] - frames[a]
    t = (q[mid] - frames[a]) / gap
    w = t[:, None, None]
    val = uv[a] * (1 - w) + uv[b] * w
    if cubic:
        a0, b1 = np.maximum(a - 1, 0), np.minimum(b + 1, n - 1)
        even = (a - 1 >= 0) & (b + 1 < n) & (np.abs(frames[a] - frames[a0] - gap) < 1e-9) & \
            (np.abs(frames[b1] - frames[b] - gap) < 1e-9)
        # the Lagrange cubic through the four points (nodes -1, 0, 1, 2: exact for a cubic in time)
        p0, p1, p2, p3 = uv[a0], uv[a], uv[b], uv[b1]
        cub = (-w * (w - 1) * (w - 2) / 6 * p0 + (w + 1) * (w - 1) * (w - 2) / 2 * p1
               - (w + 1) * w * (w - 2) / 2 * p2 + (w + 1) * w * (w - 1) / 6 * p3)
        use = even[:, None, None] & np.isfinite(cub)
        val = np.where(use, cub, val)
    val[gap > max_gap] = np.nan
    out[mid] = val
    return out


def _speeds(uv, f) -> np.ndarray:
    """Speed (px per frame) of each (row, marker) of a track by central differences (NaN at the ends)."""
    order = np.argsort(f)
    out = np.full(uv.shape[:2], np.nan)
    if len(f) >= 3:
        fo, uo = np.asarray(f, float)[order], uv[order]
        sp = np.full(uo.shape[:2], np.nan)
        sp[1:-1] = np.linalg.norm(uo[2:] - uo[:-2], axis=-1) / (fo[2:] - fo[:-2])[:, None]
        out[order] = sp
    return out


@dataclass
class GeometryResult:
    """The offset from the tracks' geometry and its evidence.

    ``lags``/``residual_px``: the curve (median residual of the moving markers
    per candidate offset, NaN where not scored) and ``points`` (moving points
    per lag); ``offset``: the chosen whole lag; ``subframe``: the fraction
    (camera-2 position = camera-1 frame + ``offset`` + ``subframe``) or None,
    ``subframe_spread`` its uncertainty and ``subframe_confident``;
    ``runner_up``: the best local minimum outside the chosen one's (lag,
    residual); ``minima``: every rival minimum within :data:`RIVAL_RATIO`;
    ``periodic``: several rival minima (their spacing in ``period``);
    ``verdict``: ``confident`` | ``weak`` | ``ambiguous`` (periodic, nobody
    can choose) | ``none`` (nothing to score), with ``reasons``."""
    lags: np.ndarray
    residual_px: np.ndarray
    points: np.ndarray
    offset: int | None = None
    best_residual_px: float = math.nan
    runner_up_lag: int | None = None
    runner_up_px: float = math.nan
    minima: list = field(default_factory=list)
    periodic: bool = False
    period: float | None = None
    subframe: float | None = None
    subframe_spread: float | None = None
    subframe_confident: bool = False
    subframe_curve: dict = field(default_factory=dict)
    verdict: str = "none"
    reasons: list = field(default_factory=list)
    chosen_by: str = "geometry"
    min_overlap: int = 0
    unit: str = "frames"          # what the lags count: frames, or fields (interlaced footage at field rate)

    @property
    def ratio(self) -> float:
        """Runner-up residual / best residual (NaN when either is missing)."""
        if not (math.isfinite(self.best_residual_px) and math.isfinite(self.runner_up_px)):
            return math.nan
        return self.runner_up_px / max(self.best_residual_px, 1e-9)

    @property
    def confident(self) -> bool:
        return self.verdict == "confident"

    @property
    def offset_exact(self) -> float | None:
        """The whole lag plus the fraction when it is confident (else the whole lag)."""
        if self.offset is None:
            return None
        return float(self.offset) + (float(self.subframe) if self.subframe_confident else 0.0)

    def explain(self) -> str:
        """One sentence: offset with its fraction, verdict, evidence."""
        if self.offset is None:
            return f"camera offset from the tracks' geometry: none ({'; '.join(self.reasons)})"
        frac = ""
        if self.subframe is not None:
            pm = "" if self.subframe_spread is None else f" ± {self.subframe_spread:.2f}"
            frac = (f", fraction {self.subframe:+.2f}{pm} frame"
                    + ("" if self.subframe_confident else " (not used)"))
        ru = "" if self.runner_up_lag is None else (f", runner-up {self.runner_up_lag} at "
                                                   f"{self.runner_up_px:.2f} px (×{self.ratio:.1f})")
        why = "; ".join(self.reasons)
        u = "" if self.unit == "frames" else f" {self.unit}"
        return (f"camera offset {self.offset}{u} from the tracks' geometry ({self.verdict}): median residual "
                f"{self.best_residual_px:.2f} px{ru}{frac}" + (f" - {why}" if why else ""))

    def to_dict(self) -> dict:
        """The ``sync.json`` ``geometry`` block (docs/FORMATS.md)."""
        def num(x, nd=4):
            return round(float(x), nd) if x is not None and math.isfinite(float(x)) else None

        return {"method": METHOD, "offset": self.offset, "subframe": num(self.subframe, 3),
                "offset_exact": num(self.offset_exact, 3), "subframe_spread": num(self.subframe_spread, 3),
                "subframe_confident": bool(self.subframe_confident), "verdict": self.verdict,
                "reasons": list(self.reasons), "chosen_by": self.chosen_by,
                "residual_px": num(self.best_residual_px),
                "runner_up": {"lag": self.runner_up_lag, "residual_px": num(self.runner_up_px)},
                "ratio": num(self.ratio, 3), "periodic": bool(self.periodic), "period": num(self.period, 2),
                "minima": [{"lag": int(m), "residual_px": num(r)} for m, r in self.minima],
                "lag_range": [int(self.lags[0]), int(self.lags[-1])] if len(self.lags) else [],
                "curve_px": [num(x, 3) for x in self.residual_px], "points": [int(x) for x in self.points],
                "min_overlap": int(self.min_overlap),
                "subframe_curve": {k: [num(x, 4) for x in v] for k, v in self.subframe_curve.items()},
                "unit": self.unit,
                "gate_note": "residual = RMS reprojection distance over both cameras, px"}


def _row_medians(vals, mask) -> np.ndarray:
    """The median of each row of ``vals (K, N)`` over its entries where ``mask``, NaN for an empty
    row (one sort for all rows, rather than a median per row)."""
    vals = np.where(mask, vals, np.inf).reshape(len(vals), -1)
    n = np.asarray(mask).reshape(len(vals), -1).sum(axis=1)
    srt = np.sort(vals, axis=1)
    rows = np.arange(len(vals))
    lo, hi = np.maximum((n - 1) // 2, 0), np.maximum(n // 2, 0)
    out = (srt[rows, lo] + srt[rows, hi]) / 2 if srt.shape[1] else np.full(len(vals), np.nan)
    return np.where(n > 0, out, np.nan)


def _check(uv, f, name):
    uv = np.asarray(uv, float)
    f = np.asarray(f).astype(np.int64)
    if uv.ndim != 3 or uv.shape[-1] != 2:
        raise ArmcapError(f"{name}: tracks must be (frames, markers, 2) arrays, got {uv.shape}")
    if len(f) != len(uv):
        raise ArmcapError(f"{name}: one frame number per track row is needed ({len(f)} for {len(uv)})")
    return uv, f


def residual_curve(uv1, f1, uv2, f2, calibrations, lags, min_speed_px: float = MIN_SPEED_PX):
    """``(residual_px (K,), points (K,))``: the median reprojection residual of the moving
    markers and their number, per candidate offset of ``lags`` (camera 2 at its tracked
    frames ``f1 + L``, no interpolation: whole lags pair whole frames)."""
    cals = list(calibrations[:2])
    moving1 = _speeds(uv1, f1) >= min_speed_px
    sp2 = _speeds(uv2, f2)
    K, F, M = len(lags), len(f1), uv1.shape[1]
    order = np.argsort(f2)
    fs = f2[order]
    want = (f1[None, :] + np.asarray(lags, np.int64)[:, None]).ravel()        # (K*F,) camera-2 frames
    j = np.clip(np.searchsorted(fs, want), 0, max(len(fs) - 1, 0))
    ok = (len(fs) > 0) & (fs[j] == want) if len(fs) else np.zeros(len(want), bool)
    idx = order[j]
    b = np.full((K * F, M, 2), np.nan)
    b[ok] = uv2[idx[ok]]
    mv2 = np.zeros((K * F, M), bool)
    mv2[ok] = sp2[idx[ok]] >= min_speed_px
    b, mv2 = b.reshape(K, F, M, 2), mv2.reshape(K, F, M)
    # all lags in one triangulation, of the points that can count: moving in both cameras, seen in both
    cand = moving1[None] & mv2 & np.isfinite(uv1).all(axis=-1)[None] & np.isfinite(b).all(axis=-1)
    k, f, m = np.nonzero(cand)
    r = np.full((K, F, M), np.nan)
    if len(k):
        rec = reconstruct(cals, np.stack([uv1[f, m], b[k, f, m]])[:, :, None, :])
        r[k, f, m] = rec.residual_px[:, 0]
    use = np.isfinite(r)
    return _row_medians(r, use), use.sum(axis=(1, 2))


def _local_minima(res) -> list[int]:
    """Indices of the curve's local minima (finite, not above either finite neighbour)."""
    out = []
    n = len(res)
    for i in range(n):
        if not np.isfinite(res[i]):
            continue
        left = res[i - 1] if i > 0 else np.inf
        right = res[i + 1] if i < n - 1 else np.inf
        left = left if np.isfinite(left) else np.inf
        right = right if np.isfinite(right) else np.inf
        if res[i] <= left and res[i] <= right:
            out.append(i)
    return out


def subframe_fit(uv1, f1, uv2, f2, calibrations, offset: int, min_speed_px: float = MIN_SPEED_PX,
                 step: float = SUBFRAME_STEP, reach: float = SUBFRAME_REACH) -> dict:
    """The continuous minimum of the residual curve around the whole lag ``offset``: camera 2
    interpolated to ``f1 + offset + d`` (d in ±``reach`` frames, so that the minimum may lie past
    the next whole lag), the mean squared residual of a fixed set of moving points fitted by a
    parabola over the half frame either side of its lowest value; its vertex is ``d``.

    Per point the residual is nearly ``|a + b d|`` (the marker slides across its epipolar line
    as camera 2's instant moves), so the mean square is a parabola whose vertex weighs each point
    by its speed across the line squared.  The points: markers moving in camera 1 and seen at
    every ``d`` within a frame, whose lowest residual is under :data:`SUBFRAME_TRUST_PX` (a
    tracker on clutter misses by tens of pixels at every instant), and within three times the
    median residual at the instant where the median point meets best; then, until none goes,
    those within three times the median residual at the vertex (a point off by a few pixels, or
    one on clutter whose ray crosses the other's near some instant, would pull the vertex).  The same fit on the first and on the second half of the moving frames gives the
    spread.  Returns ``{"subframe": d, "spread", "d", "ms_px2", "points"}`` (``subframe`` None
    when it cannot be fitted, ``spread`` None when a half cannot)."""
    cals = list(calibrations[:2])
    d = np.round(np.arange(-reach, reach + 1e-9, step), 6)
    F, M = uv1.shape[:2]
    q = (f1[None, :] + offset + d[:, None]).ravel()
    b = tracks_at(uv2, f2, q, max_gap=1.0, cubic=True).reshape(len(d), F, M, 2)
    a = np.broadcast_to(uv1, (len(d), F, M, 2))
    rec = reconstruct(cals, np.stack([a.reshape(-1, M, 2), b.reshape(-1, M, 2)]))
    r = rec.residual_px.reshape(len(d), F, M)
    core = np.abs(d) <= 1.0 + 1e-9
    low = np.where(np.isfinite(r), r, np.inf).min(axis=0)
    base = np.isfinite(r[core]).all(axis=0) & (_speeds(uv1, f1) >= min_speed_px) & (low <= SUBFRAME_TRUST_PX)
    rows = np.arange(F)

    def fit(sel):
        use = base & sel[:, None]
        x, ms = None, None
        if use.sum() < MIN_POINTS // 2:
            return None, None, int(use.sum())
        # started from the instant where the median point meets best (a point on clutter may cross
        # its epipolar line anywhere, so the mean square alone can be pulled off by a few of them)
        med = _row_medians(r, use[None] & np.isfinite(r))
        at = r[int(np.nanargmin(med))] if np.isfinite(med).any() else r[int(np.argmin(np.abs(d)))]
        use = use & (at <= max(SUBFRAME_TRIM_FLOOR_PX, 3.0 * float(np.nanmedian(at[use]))))
        for _ in range(3):
            if use.sum() < MIN_POINTS // 2:
                return None, None, int(use.sum())
            vals = r[:, use] ** 2
            ok = np.isfinite(vals).all(axis=1)
            if ok.sum() < 5:
                return None, None, int(use.sum())
            ms = np.where(ok, vals.mean(axis=1) if vals.size else np.nan, np.nan)
            i = int(np.nanargmin(ms))
            near = ok & (np.abs(d - d[i]) <= 0.5 + 1e-9)
            c2, c1, _ = np.polyfit(d[near], ms[near], 2)
            x = float(np.clip(-c1 / (2 * c2) if c2 > 0 else d[i], d[near].min(), d[near].max()))
            at = r[int(np.argmin(np.abs(d - x)))]
            keep = use & (at <= max(SUBFRAME_TRIM_FLOOR_PX, 3.0 * float(np.median(at[use]))))
            if (keep == use).all():
                break
            use = keep
        return x, ms, int(use.sum())

    x, ms, n = fit(np.ones(F, bool))
    # the two halves of the take in time (a real lag is the same in both; an artefact of the
    # tracking or the fields that follows the motion is not)
    moving_rows = np.flatnonzero(base.any(axis=1))
    mid = int(np.median(moving_rows)) if len(moving_rows) else F // 2
    xa, _, _ = fit(rows <= mid)
    xb, _, _ = fit(rows > mid)
    if x is None:
        return {"subframe": None, "spread": None, "d": d.tolist(), "ms_px2": [], "points": n}
    spread = abs(xa - xb) / 2 if xa is not None and xb is not None else None
    return {"subframe": x, "spread": spread, "d": d.tolist(), "ms_px2": ms.tolist(), "points": n}


def geometric_offset(tracks_uv1, frames1, tracks_uv2, frames2, calibrations, lags=None, prior=None,
                     min_overlap: int | None = None, min_speed_px: float = MIN_SPEED_PX,
                     subframe: bool = True, unit: str = "frames") -> GeometryResult:
    """The camera offset from two cameras' own 2-D tracks and their calibrations.

    ``tracks_uv1`` (F1, M, 2) px on camera 1's own frame numbers ``frames1``
    (NaN = not seen), likewise camera 2; the same M markers in the same order.
    ``lags``: the candidate offsets (default: every lag at which the two tracks
    overlap by at least ``min_overlap`` frames - a fifth of the shorter track,
    at least 10).  ``prior``: the motion score's ``(offset, verdict)`` or None,
    used only to choose among periodic minima.  ``unit``: what the frame numbers count
    (``"fields"``: field-rate tracks of interlaced footage, field numbers ``2 n + parity``; the
    offset is then in fields and no fraction is fitted).  See the module docstring.
    """
    uv1, f1 = _check(tracks_uv1, frames1, "camera 1")
    uv2, f2 = _check(tracks_uv2, frames2, "camera 2")
    if uv1.shape[1] != uv2.shape[1]:
        raise ArmcapError(f"the cameras track different numbers of markers ({uv1.shape[1]} and {uv2.shape[1]})")
    if len(calibrations) < 2:
        raise ArmcapError("the offset from the geometry needs both cameras' calibrations")
    n1, n2 = len(f1), len(f2)
    if min_overlap is None:
        min_overlap = max(10, min(n1, n2) // 5)
    if lags is None:
        if not (n1 and n2):
            lags = np.zeros(0, int)
        else:
            lo = int(f2.min()) - int(f1.max()) + min_overlap - 1
            hi = int(f2.max()) - int(f1.min()) - min_overlap + 1
            lags = np.arange(lo, hi + 1) if hi >= lo else np.zeros(0, int)
    lags = np.asarray(list(lags), np.int64)
    out = GeometryResult(lags=lags, residual_px=np.full(len(lags), np.nan), points=np.zeros(len(lags), int),
                         min_overlap=int(min_overlap), unit=unit)
    if not len(lags):
        out.reasons = [f"the tracks do not overlap by {min_overlap} frames at any offset"]
        return out
    res, pts = residual_curve(uv1, f1, uv2, f2, calibrations, lags, min_speed_px)
    most = int(pts.max()) if len(pts) else 0
    res = np.where((pts >= MIN_POINTS) & (pts >= MIN_COVER * most), res, np.nan)
    out.residual_px, out.points = res, pts
    if not np.isfinite(res).any():
        out.reasons = [f"too few points of moving markers at every offset (need {MIN_POINTS} moving at least "
                       f"{min_speed_px:g} px per frame in both cameras): the markers hardly move"]
        return out
    b = int(np.nanargmin(res))
    best = float(res[b])
    # a minimum over a sliver of overlap (the first or last frames only) is no rival explanation
    minima = [i for i in _local_minima(res) if abs(i - b) > 1 and pts[i] >= RIVAL_COVER * pts[b]]
    rivals = sorted([i for i in minima if res[i] <= RIVAL_RATIO * best], key=lambda i: res[i])
    ru = min(minima, key=lambda i: res[i]) if minima else None
    if ru is None:            # no other minimum: the runner-up is the lowest lag outside the best's neighbours
        far = [i for i in range(len(res)) if abs(i - b) > 1 and np.isfinite(res[i])]
        ru = min(far, key=lambda i: res[i]) if far else None
    out.offset, out.best_residual_px = int(lags[b]), best
    out.runner_up_lag = None if ru is None else int(lags[ru])
    out.runner_up_px = math.nan if ru is None else float(res[ru])
    out.minima = [(int(lags[i]), float(res[i])) for i in sorted([b, *rivals])]
    reasons = []
    if len(rivals) >= 1:
        ml = sorted(int(lags[i]) for i in [b, *rivals])
        out.periodic = len(ml) >= 3 or (len(ml) == 2 and abs(ml[1] - ml[0]) > 2)
        out.period = float(np.median(np.diff(ml))) if len(ml) >= 2 else None
        reasons.append(f"several minima: offsets {', '.join(map(str, ml))} (residuals "
                       f"{', '.join(f'{res[np.flatnonzero(lags == m)[0]]:.2f}' for m in ml)} px)"
                       + (f", about {out.period:g} frames apart: periodic motion" if out.periodic else ""))
        po, pv = prior if prior is not None else (None, None)
        pick = None
        if po is not None and pv == "confident":
            near = [m for m in ml if abs(m - int(po)) <= 1]
            pick = near[0] if len(near) == 1 else None
        if pick is not None:
            out.offset = int(pick)
            j = int(np.flatnonzero(lags == pick)[0])
            out.best_residual_px = float(res[j])
            others = [(m, r) for m, r in out.minima if m != pick]
            if others:
                out.runner_up_lag, out.runner_up_px = min(others, key=lambda x: x[1])
            out.verdict, out.chosen_by = "confident", "motion score among the geometry's minima"
            reasons.append(f"the motion score (confident, offset {int(po)}) chooses {pick}")
        else:
            out.verdict = "ambiguous"
            reasons.append("the motion score cannot choose among them" if po is not None and pv == "confident"
                           else "no confident motion score to choose among them: give the offset by hand")
    else:
        r = out.ratio
        if not math.isfinite(r):
            out.verdict = "weak"
            reasons.append("no other offset to compare the best one with")
        elif r >= CONFIDENT_RATIO and out.runner_up_px - best >= CONFIDENT_DIFF_PX:
            out.verdict = "confident"
        else:
            out.verdict = "weak"
            reasons.append(f"the runner-up {out.runner_up_lag} is only ×{r:.2f} ({out.runner_up_px:.2f} px) "
                           f"above the best (needs ×{CONFIDENT_RATIO:g} and {CONFIDENT_DIFF_PX:g} px)")
    out.reasons = reasons
    if subframe and unit == "frames" and out.offset is not None:
        fit = subframe_fit(uv1, f1, uv2, f2, calibrations, out.offset, min_speed_px)
        x = fit["subframe"]
        if x is not None and abs(x) > 0.5:
            # the continuous minimum lies nearer the next whole lag than this one (the two whole
            # lags' medians nearly tie when the cameras are about half a frame apart): the whole
            # offset is the one nearest the minimum, and the fraction is measured from there
            whole = out.offset + int(round(x))
            j = np.flatnonzero(lags == whole)
            if len(j) and np.isfinite(res[j[0]]):
                reasons.append(f"the residual's continuous minimum is at {out.offset + x:+.2f}: the whole "
                               f"offset is {whole}, the lag nearest it (the whole lags' residuals: {out.offset} "
                               f"{out.best_residual_px:.2f} px, {whole} {float(res[j[0]]):.2f} px)")
                out.offset, out.best_residual_px = whole, float(res[j[0]])
                if out.runner_up_lag == whole:
                    out.runner_up_lag, out.runner_up_px = None, math.nan
                fit = subframe_fit(uv1, f1, uv2, f2, calibrations, out.offset, min_speed_px)
        if fit["subframe"] is not None:
            out.subframe = round(float(fit["subframe"]), 3)
            out.subframe_spread = None if fit["spread"] is None else round(float(fit["spread"]), 3)
            out.subframe_confident = bool(out.verdict == "confident" and out.subframe_spread is not None
                                          and out.subframe_spread <= SUBFRAME_CONFIDENT
                                          and abs(out.subframe) >= SUBFRAME_MIN)
            out.subframe_curve = {"d": fit["d"], "ms_px2": fit["ms_px2"]}
    return out


def field_offset_block(geo: GeometryResult) -> dict:
    """The ``sync.json`` ``fields`` block of an offset found at field rate: the offset in fields,
    whether it is odd (camera 1's top field meets camera 2's bottom field), and in frames."""
    L = int(geo.offset)
    return {"offset_fields": L, "odd": bool(L % 2), "offset_frames": L / 2, "whole_frames": L // 2,
            "pairing": (f"field by field: camera 1's field 2n + p meets camera 2's field 2n + p + {L}"
                        + (" (the other parity: the 3-D pairs camera 1's top field with camera 2's bottom "
                                  "field of the same instant)" if L % 2 else ""))}


def field_pairs(uv1, fields1, uv2, fields2, offset_fields: int, frames1) -> tuple[np.ndarray, np.ndarray]:
    """The two cameras' points at camera 1's top-field instants: for camera-1 frame ``n`` of
    ``frames1`` (−1 = none), camera 1's field ``2 n`` and camera 2's field ``2 n + offset_fields``
    from field-rate tracks ``uv (K, M, 2)`` on field numbers ``fields`` (NaN where a field was not
    tracked or is outside the video).  Returns ``(a (S, M, 2), b (S, M, 2))``."""
    def at(uv, k, want):
        uv = np.asarray(uv, float)
        pos = {int(x): i for i, x in enumerate(np.asarray(k))}
        idx = np.array([pos.get(int(w), -1) if w >= 0 else -1 for w in want], np.int64)
        out = np.full((len(want),) + uv.shape[1:], np.nan)
        out[idx >= 0] = uv[idx[idx >= 0]]
        return out

    n = np.asarray(frames1, np.int64)
    top = np.where(n >= 0, 2 * n, -1)
    return at(uv1, fields1, top), at(uv2, fields2, np.where(n >= 0, top + int(offset_fields), -1))
