"""Verifying a camera offset by the tracks (for :mod:`app.core.sync.offset`): once markers are
tracked, :func:`verify_offset` triangulates them at the lags around the offset and verifies
or refines it by the residual.
"""
from __future__ import annotations

import math

import numpy as np

from app.core.errors import ArmcapError

# ----------------------------------------------------------------------------- verification by tracks
VERIFY_RATIO = 1.3        # the best lag's median residual must be this many times below every other lag's ...
VERIFY_DIFF_PX = 0.15     # ... and at least this many pixels below
VERIFY_MIN_POINTS = 8     # triangulated (frame, marker) points a lag needs to be scored
VERIFY_MIN_SPEED = 1.0    # px per frame: markers slower than this in camera 1 say little about the lag


def _track_at(uv, frames, query, max_gap):
    """Camera track ``uv`` (F, M, 2) on frame numbers ``frames`` (F,) at frame numbers ``query`` (Q,):
    the tracked point where the frame was tracked, else linear interpolation between the
    tracked frames either side when they are at most ``max_gap`` apart (NaN otherwise)."""
    frames = np.asarray(frames, float)
    order = np.argsort(frames)
    frames, uv = frames[order], np.asarray(uv, float)[order]
    q = np.asarray(query, float)
    out = np.full((len(q),) + uv.shape[1:], np.nan)
    if len(frames) == 0:
        return out
    k = np.searchsorted(frames, q)                        # frames[k-1] < q <= frames[k]
    exact = (k < len(frames)) & (frames[np.minimum(k, len(frames) - 1)] == q)
    out[exact] = uv[k[exact]]
    mid = ~exact & (k > 0) & (k < len(frames))
    if max_gap and mid.any():
        a, b = k[mid] - 1, k[mid]
        gap = frames[b] - frames[a]
        w = ((q[mid] - frames[a]) / gap)[:, None, None]
        val = uv[a] * (1 - w) + uv[b] * w
        val[gap > max_gap] = np.nan
        out[mid] = val
    return out


#: camera-1 frames each side of a split when the lag is checked along the take (frames lost without a gap)
STEP_MIN_FRAMES = 25


def lag_step(tracks_uv1, frames1, tracks_uv2, frames2, calibrations, offset: int, lags=range(-3, 4),
             min_frames: int = STEP_MIN_FRAMES) -> dict | None:
    """The lag checked on either side of each split of the take (at least ``min_frames`` camera-1
    frames each side): where both sides clearly settle on a lag (:func:`verify_offset` says verified or
    refined) and the lags differ, frames were lost (or repeated) there without a gap in the time stamps.
    Of such splits the one whose two sides triangulate best is taken.  Returns ``{"before", "after",
    "frames": k, "camera1_frame", "camera2_frame", "cause"}`` (the split in each camera's frames; the
    cause in words), else None."""
    uv1 = np.asarray(tracks_uv1, float)
    f1 = np.asarray(frames1).astype(np.int64)
    if not len(f1):
        return None
    _check_tracks(uv1, f1, np.asarray(tracks_uv2, float), np.asarray(frames2))
    lo, hi = int(f1.min()), int(f1.max())
    best = None
    d = sorted({int(x) for x in lags} | {0})
    lags = range(d[0] - 2, d[-1] + 3)                   # a side's lag at an end of ``lags`` still scores
    # every lag's residuals over the whole take at once; a side's verdict is the one verify_offset
    # gives on that side's rows (the residual of a camera-1 frame does not depend on the others;
    # its speed does only at the side's first and last rows, which verify_offset cannot difference)
    per = _lag_residuals(uv1, f1, tracks_uv2, frames2, calibrations, [int(offset) + x for x in lags])
    sp1 = _speeds(uv1, f1)
    for cut in range(lo + min_frames, hi - min_frames + 2, 5):
        sides = []
        for rows in (f1 < cut, f1 >= cut):
            v = _judge_side(per, uv1, f1, rows, sp1, int(offset), [int(offset) + x for x in lags])
            if v is None:
                break
            sides.append(v)
        if len(sides) == 2 and sides[0][0] != sides[1][0]:
            score = sides[0][1] + sides[1][1]
            if best is None or score < best[0]:
                best = (score, cut, sides[0][0], sides[1][0])
    if best is None:
        return None
    _, cut, l0, l1 = best
    k = abs(l1 - l0)
    if l1 < l0:
        cause = f"camera 2 lost {k} frame(s) near its frame {cut + l1} (or camera 1 repeated as many)"
    else:
        cause = (f"camera 1 lost {k} frame(s) near its frame {cut} (or camera 2 repeated as many near its frame "
                 f"{cut + l0})")
    return {"before": l0, "after": l1, "frames": k, "camera1_frame": cut, "camera2_frame": cut + min(l0, l1),
            "cause": cause + f" without a gap in the time stamps: the tracks pair at offset {l0} before camera-1 "
                             f"frame {cut} and at {l1} after it"}


def _check_tracks(uv1, f1, uv2, f2) -> None:
    if uv1.ndim != 3 or uv2.ndim != 3 or uv1.shape[-1] != 2 or uv2.shape[-1] != 2:
        raise ArmcapError(f"tracks must be (frames, markers, 2) arrays, got {uv1.shape} and {uv2.shape}")
    if uv1.shape[1] != uv2.shape[1]:
        raise ArmcapError(f"the cameras track different numbers of markers ({uv1.shape[1]} and {uv2.shape[1]})")
    if len(f1) != len(uv1) or len(f2) != len(uv2):
        raise ArmcapError("each track needs one frame number per row")


def _speeds(uv, f) -> np.ndarray:
    """Speed (px per frame) of each (row, marker) of a track, by central differences (NaN at its ends)."""
    f = np.asarray(f)
    order = np.argsort(f)
    out = np.full(uv.shape[:2], np.nan)
    if len(f) >= 3:
        fo, uo = f[order].astype(float), uv[order]
        sp = np.full(uo.shape[:2], np.nan)
        sp[1:-1] = np.linalg.norm(uo[2:] - uo[:-2], axis=-1) / (fo[2:] - fo[:-2])[:, None]
        out[order] = sp
    return out


def _lag_residuals(uv1, f1, tracks_uv2, frames2, calibrations, cand, interpolate: bool = True,
                   min_speed_px: float = VERIFY_MIN_SPEED):
    """Per candidate offset of ``cand``: ``(residual (F, M), camera 2 moving (F, M))`` of camera 1's
    rows paired with camera 2 at ``f1 + L`` (interpolated as in :func:`verify_offset`)."""
    from app.core.calib.triangulate import reconstruct

    uv2 = np.asarray(tracks_uv2, float)
    f2 = np.asarray(frames2).astype(np.int64)
    steps = np.diff(np.unique(f2))
    max_gap = (2 * int(np.median(steps)) if len(steps) else 0) if interpolate else 0
    speed2 = _speeds(uv2, f2)
    out = []
    for L in cand:
        uvb = _track_at(uv2, f2, f1 + L, max_gap)
        moving2 = _track_at(speed2[..., None], f2, f1 + L, max_gap)[..., 0] >= min_speed_px
        rec = reconstruct(list(calibrations[:2]), np.stack([uv1, uvb]))
        out.append((rec.residual_px, moving2))
    return out


def _judge_side(per, uv1, f1, rows, sp1, offset, cand, ratio: float = VERIFY_RATIO,
                min_diff_px: float = VERIFY_DIFF_PX, min_points: int = VERIFY_MIN_POINTS,
                min_speed_px: float = VERIFY_MIN_SPEED):
    """:func:`verify_offset`'s verdict on camera 1's ``rows`` from the whole take's residuals
    ``per`` (:func:`_lag_residuals`): ``(best offset, lowest scored residual rounded as it reports
    it)`` when it says verified or refined, else None."""
    idx = np.flatnonzero(rows)
    if not len(idx):
        return None
    sp = sp1[idx].copy()
    fo = np.asarray(f1)[idx]
    # the side's own ends have no central difference
    sp[np.argmin(fo)] = np.nan
    sp[np.argmax(fo)] = np.nan
    if len(idx) < 3:
        sp[:] = np.nan
    moving1 = sp >= min_speed_px
    res, npts = [], []
    for r_all, mv2 in per:
        r, m2 = r_all[idx], mv2[idx]
        sel = r[np.isfinite(r) & moving1 & m2]
        npts.append(int(sel.size))
        res.append(float(np.median(sel)) if sel.size >= min_points else math.nan)
    most = max(npts) if npts else 0
    res = np.array([x if n >= 0.5 * most else math.nan for x, n in zip(res, npts)])
    if not np.isfinite(res).any():
        return None
    verdict, best = _verdict(res, cand, offset, ratio, min_diff_px)[:2]
    if verdict not in ("verified", "refined"):
        return None
    return int(best), float(np.nanmin([round(float(x), 4) for x in res if math.isfinite(x)]))


def _verdict(res, cand, offset, ratio, min_diff_px):
    """``(verdict, best offset, runner-up offset, runner-up residual, the residuals in words, the
    reason)`` of the per-lag median residuals ``res`` (some finite) at the offsets ``cand``."""
    b = int(np.nanargmin(res))
    best = cand[b]
    others = np.delete(res, b)
    fin = np.isfinite(others)
    if fin.any():
        j = int(np.flatnonzero(fin)[np.argmin(others[fin])])
        ru_lag = [c for k, c in enumerate(cand) if k != b][j]
        ru = float(others[j])
    else:
        ru_lag, ru = None, math.nan
    clear = math.isfinite(ru) and ru >= ratio * res[b] and ru - res[b] >= min_diff_px
    at_end = len(cand) > 1 and b in (0, len(cand) - 1)
    desc = (f"median residual {res[b]:.2f} px at offset {best}, next best {ru:.2f} px at {ru_lag}"
            if math.isfinite(ru) else f"median residual {res[b]:.2f} px at offset {best}, no other lag scored")
    if not clear:
        return ("ambiguous", best, ru_lag, ru, desc,
                desc + f": not a clear minimum (needs ×{ratio:g} and {min_diff_px:g} px)")
    if at_end and best != offset:
        return ("ambiguous", best, ru_lag, ru, desc,
                desc + f": the minimum is at the end of the tried lags ({cand[0]}..{cand[-1]}); try wider")
    return ("verified" if best == offset else "refined"), best, ru_lag, ru, desc, desc


def verify_offset(tracks_uv1, frames1, tracks_uv2, frames2, calibrations, offset: int, lags=range(-3, 4),
                  interpolate: bool = True, ratio: float = VERIFY_RATIO, min_diff_px: float = VERIFY_DIFF_PX,
                  min_points: int = VERIFY_MIN_POINTS, min_speed_px: float = VERIFY_MIN_SPEED,
                  _steps: bool = True) -> dict:
    """Check a camera offset by triangulating the tracked markers at neighbouring lags.

    ``tracks_uv1`` (F1, M, 2), ``frames1`` (F1,): camera 1's tracked marker
    pixels (NaN = not seen) on its own frame numbers; likewise camera 2.
    ``calibrations``: the two :class:`~app.core.calib.calibration.Calibration`.
    ``lags``: the candidate offsets *relative to* ``offset`` (0 is always
    tried).  At each candidate ``L = offset + d`` camera-1 frame ``n`` pairs
    with camera-2 frame ``n + L``; where camera 2 was not tracked on that
    frame its track is interpolated between the tracked frames either side
    (``interpolate``; only across gaps up to twice its usual step, so a track
    sampled every k frames can still be compared at every lag).  The score of
    a lag is the median reprojection residual (px) over the triangulated
    points of markers that move at least ``min_speed_px`` per frame in both
    cameras (a still marker triangulates equally well at every lag, and most
    of a take may be still): at the true offset the rays meet; a frame away
    they miss by about the distance the markers moved.  Lags whose overlap
    holds fewer than half the moving points of the best-covered lag are not
    scored (a sliver of overlap proves nothing).

    Returns ``{"offset", "best_offset", "verdict", "reason", "lags" (absolute
    offsets tried), "residual_px" (median per lag, None where fewer than
    ``min_points`` points), "points" (moving points scored per lag), "residual_all_px" (median over
    all points), "runner_up": {"offset", "residual_px"}}``.  ``verdict``: ``verified`` (``offset`` has the lowest
    residual, at least ``ratio`` times and ``min_diff_px`` below every other
    lag's), ``refined`` (another lag is that clearly best: use
    ``best_offset``) or ``ambiguous`` (no lag stands out - e.g. the markers
    hardly move - or the best lies at the end of the tried lags, or too few
    points, or the lag changes along the take: :func:`lag_step`, kept in
    ``"lag_step"`` and named in ``"reason"``: frames lost or repeated without
    a gap in the time stamps).
    """
    from app.core.calib.triangulate import reconstruct

    uv1 = np.asarray(tracks_uv1, float)
    uv2 = np.asarray(tracks_uv2, float)
    f1 = np.asarray(frames1).astype(np.int64)
    f2 = np.asarray(frames2).astype(np.int64)
    _check_tracks(uv1, f1, uv2, f2)
    offset = int(offset)
    deltas = sorted({int(d) for d in lags} | {0})
    cand = [offset + d for d in deltas]
    steps = np.diff(np.unique(f2))
    max_gap = (2 * int(np.median(steps)) if len(steps) else 0) if interpolate else 0
    moving1 = _speeds(uv1, f1) >= min_speed_px
    speed2 = _speeds(uv2, f2)
    res, res_all, npts = [], [], []
    for L in cand:
        uvb = _track_at(uv2, f2, f1 + L, max_gap)
        moving2 = _track_at(speed2[..., None], f2, f1 + L, max_gap)[..., 0] >= min_speed_px
        rec = reconstruct(list(calibrations[:2]), np.stack([uv1, uvb]))
        ok = np.isfinite(rec.residual_px)
        r = rec.residual_px[ok & moving1 & moving2]
        npts.append(int(r.size))
        res.append(float(np.median(r)) if r.size >= min_points else math.nan)
        res_all.append(float(np.median(rec.residual_px[ok])) if ok.any() else math.nan)
    # a lag whose overlap holds far fewer moving points than the best-covered one is not comparable
    most = max(npts) if npts else 0
    res = [x if n >= 0.5 * most else math.nan for x, n in zip(res, npts)]
    res = np.array(res)

    def rnd(x):
        return round(float(x), 4) if math.isfinite(x) else None
    out = {"offset": offset, "best_offset": None, "verdict": "ambiguous", "lags": cand,
           "residual_px": [rnd(x) for x in res], "points": npts, "residual_all_px": [rnd(x) for x in res_all],
           "runner_up": {"offset": None, "residual_px": None}}
    if not np.isfinite(res).any():
        out["reason"] = (f"too few triangulated points of moving markers at every lag (need {min_points} "
                         f"moving at least {min_speed_px:g} px per frame): the markers hardly move, or the "
                         "two tracks do not overlap in time")
        return out
    verdict, best, ru_lag, ru, desc, reason = _verdict(res, cand, offset, ratio, min_diff_px)
    out["best_offset"] = best
    out["runner_up"] = {"offset": ru_lag, "residual_px": round(ru, 4) if math.isfinite(ru) else None}
    out["verdict"], out["reason"] = verdict, reason
    step = lag_step(uv1, f1, uv2, f2, calibrations, offset, lags) if _steps else None
    if step is not None:                        # no one offset pairs the whole take: say why, verify nothing
        out["verdict"], out["lag_step"] = "ambiguous", step
        out["reason"] = f"{step['cause']}; {desc}"
    return out
