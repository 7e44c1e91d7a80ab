"""Synchronising two cameras that started at different times - honestly.

Convention (used everywhere in armcap): camera 1's frame ``N`` shows the
same instant as camera 2's frame ``N + offset``.

The evidence is the sync event of SPEC §1: at the start of each take the
subject moves the hand rapidly up and down, which makes a burst of image
change in both videos.  :func:`motion_energy` turns a video into a curve of
image change per frame (:func:`motion_energies`: over 1, 2, 4 frames in one
pass); :func:`estimate_offset` finds the lag at which the two curves agree
best (normalised cross-correlation over the first seconds) and judges it:
the runner-up lag, the margin, a verdict ``confident | weak |
contradicted`` and its reasons (:class:`SyncResult`).

:func:`choose_offset` is what processing calls: it detects a field-parity
pattern (:func:`detect_parity`: interlaced footage with one field per frame,
the fields alternating) and then scores on same-parity frames, cross-checks,
and refuses (:class:`SyncUncertain`) or flags an offset that is not
confident.  Once markers are tracked, :func:`verify_offset` triangulates them
at the lags around the offset and verifies or refines it by the residual;
:meth:`SyncResult.with_verification` folds that in.

:func:`sync_event_frame` finds where the hand comes back (frame 0 of the
thesis's takes); :func:`pair_frames` lists which frames pair up and which
have no partner (reported, never dropped silently).
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import cv2
import numpy as np

from app.core.errors import ArmcapError

METHOD = "motion-correlation"
DOWNSAMPLE = 2            # motion energy on a 2x area-downsampled copy (noise averaged, fast)
FPS_TOLERANCE = 1e-3      # relative difference of frame rates still called "the same"


# ----------------------------------------------------------------------------- energy
def _frames_of(video_source, frames):
    """(indices, iterator of grey frames) for a path, a VideoSource or an array/list of frames."""
    from pathlib import Path

    from app.core.video import VideoSource, open_video
    close = None
    if isinstance(video_source, (str, Path)):
        src = close = open_video(video_source)
    else:
        src = video_source
    if isinstance(src, VideoSource):
        n = src.n_frames
        get = src.frame
    elif hasattr(src, "__len__") and hasattr(src, "__getitem__"):     # a list, an array, a lazy sequence
        n = len(src)
        get = src.__getitem__
    else:
        arr = src if isinstance(src, np.ndarray) else list(src)
        n = len(arr)
        get = arr.__getitem__
    if frames is None:
        idx = list(range(n))
    elif isinstance(frames, (int, np.integer)):
        idx = list(range(min(int(frames), n)))
    else:
        idx = [int(i) for i in frames]
    return idx, get, close


def _shifted(img: np.ndarray, dx: int, dy: int) -> np.ndarray:
    """``img`` moved by whole pixels (content at (u, v) goes to (u + dx, v + dy)), edges replicated."""
    M = np.float32([[1, 0, dx], [0, 1, dy]])
    return cv2.warpAffine(img, M, (img.shape[1], img.shape[0]), flags=cv2.INTER_NEAREST,
                          borderMode=cv2.BORDER_REPLICATE)


def _bright(img: np.ndarray) -> np.ndarray:
    """The bright structure of a frame (grey above mean + 3 SD, float32): what phase
    correlation should align - the sensor noise of a dark frame would swamp it."""
    f = img.astype(np.float32)
    m, sd = cv2.meanStdDev(f)
    return np.maximum(f - np.float32(m[0, 0] + 3 * sd[0, 0]), np.float32(0))


def motion_energies(video_source, frames=None, steps=(1,), downsample: int = DOWNSAMPLE,
                    compensate_shifts: bool = True, progress=None, should_stop=None,
                    on_frame=None) -> dict:
    """Image change over ``s`` frames for each step ``s`` in ``steps``, in one pass:
    ``{s: e_s}`` with ``e_s[j]`` = mean |frame_j − frame_{j−s}| (grey levels, on a
    ``downsample``-times area-reduced copy; NaN for ``j < s``).

    Step 1 is :func:`motion_energy`.  Steps 2 and 4 compare frames of the
    same field parity in interlaced field footage (each frame one field, the
    fields alternating): their difference holds no half-line jump and no
    uneven field spacing, only motion (see :func:`detect_parity`).
    ``on_frame(j, grey_full_frame)`` is called for every frame read.
    Other arguments as for :func:`motion_energy`.
    """
    steps = tuple(sorted({int(s) for s in steps}))
    if not steps or steps[0] < 1:
        raise ValueError("steps must be positive whole numbers of frames")
    keep = steps[-1]
    idx, get, close = _frames_of(video_source, frames)
    try:
        out = {s: np.full(len(idx), np.nan) for s in steps}
        hist = []                       # the last ``keep`` frames: (cur, full, measured shift from its predecessor)
        prev_f = None
        for j, i in enumerate(idx):
            if should_stop is not None and should_stop():
                break
            full = np.asarray(get(i))
            if full.ndim == 3:
                full = cv2.cvtColor(full, cv2.COLOR_BGR2GRAY)
            if on_frame is not None:
                on_frame(j, full)
            img = full
            if downsample > 1:
                h, w = full.shape[0] // downsample, full.shape[1] // downsample
                img = cv2.resize(full, (w, h), interpolation=cv2.INTER_AREA)
            cur = img.astype(np.int16)
            shift = (0.0, 0.0)
            if compensate_shifts:
                cur_f = _bright(img)
                if prev_f is not None:
                    shift, _ = cv2.phaseCorrelate(prev_f, cur_f)
                prev_f = cur_f
            hist.append((cur, full, shift))
            if len(hist) > keep + 1:
                hist.pop(0)
            for s in steps:
                if s >= len(hist):
                    continue
                prev, prev_full, _ = hist[-1 - s]
                e = float(cv2.absdiff(cur, prev).mean())
                if compensate_shifts:
                    # the shift over s frames: the sum of the frame-to-frame shifts (one phase
                    # correlation per frame; the half-line jumps of alternating fields cancel)
                    dx = sum(h[2][0] for h in hist[-s:])
                    dy = sum(h[2][1] for h in hist[-s:])
                    sx, sy = int(round(dx * max(downsample, 1))), int(round(dy * max(downsample, 1)))
                    if sx or sy:
                        moved = _shifted(prev_full, sx, sy)
                        if downsample > 1:
                            moved = cv2.resize(moved, (img.shape[1], img.shape[0]), interpolation=cv2.INTER_AREA)
                        e = min(e, float(cv2.absdiff(cur, moved.astype(np.int16)).mean()))
                out[s][j] = e
            if progress is not None and j % 16 == 0:
                progress(j + 1, len(idx))
        return out
    finally:
        if close is not None:
            close.close()


def motion_energy(video_source, frames=None, downsample: int = DOWNSAMPLE, compensate_shifts: bool = True,
                  progress=None, should_stop=None, step: int = 1) -> np.ndarray:
    """Image change per frame: ``e[i]`` = mean |frame_i − frame_{i−step}| (grey levels) over a
    ``downsample``-times area-reduced copy; ``e[:step]`` is NaN (no predecessor).

    ``video_source``: a path, an open :class:`~app.core.video.VideoSource`, or a
    sequence / (F, H, W) array of grey frames.  ``frames``: None (all), an int
    (the first ``frames``) or a sequence of frame numbers (the differences
    are then between successive entries; the result is aligned with it).

    ``compensate_shifts``: a whole-image shift of the frame grabber (SPEC §4
    step 7) is not motion of the subject.  The translation between the two
    frames is measured by phase correlation of their bright parts (markers);
    when it is a pixel or more, the
    previous frame is moved by it (whole pixels) and the smaller of the two
    differences is kept, so only change that no global shift explains counts.
    """
    return motion_energies(video_source, frames, (step,), downsample, compensate_shifts, progress,
                           should_stop)[int(step)]


def _despike(e: np.ndarray, width: int = 5) -> np.ndarray:
    """Running median (NaN-aware), which removes the one- or two-frame spikes of
    whole-image shifts while keeping the sync burst (many frames long)."""
    e = np.asarray(e, float)
    if width <= 1 or len(e) < width:
        return e.copy()
    h = width // 2
    pad = np.pad(e, h, mode="edge")
    win = np.lib.stride_tricks.sliding_window_view(pad, width)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)     # all-NaN windows give NaN
        return np.nanmedian(win, axis=1)


# ----------------------------------------------------------------------------- field parity
CONTENT_RATIO = 1.15      # a phase's median change within this factor of the floor: same-parity frames
CONTENT_JUMP = 1.3        # some successive frames change this many times the floor: different fields
CYCLE_MIN = 0.35          # share of the energy's frame-to-frame wiggle that a 2-/4-frame cycle explains


def _cycle_strength(e, p: int) -> float:
    """How much of the frame-to-frame variation of ``e`` a cycle of ``p`` (2 or 4) frames
    explains (0..1).

    The curve minus its centred 4-frame moving average (which removes trends
    and keeps all of a 2- or 4-frame cycle) is averaged per phase ``i mod p``;
    the strength is the share of its sum of squares that those phase means
    carry, so a 4-frame cycle scores at least as high as a 2-frame one, and a
    pure alternation the same at both.  Pure noise gives about ``(p − 1) / N``.
    """
    e = np.asarray(e, float)
    n = len(e)
    if n < 16:
        return math.nan
    w = np.array([0.5, 1.0, 1.0, 1.0, 0.5]) / 4.0       # centred moving average over 4 frames
    trend = np.full(n, np.nan)
    trend[2:n - 2] = np.convolve(e, w, mode="valid")
    x = e - trend
    ok = np.isfinite(x)
    if ok.sum() < 12:
        return math.nan
    x = np.where(ok, x - x[ok].mean(), np.nan)
    phase = np.arange(n) % p
    total = float(np.sum(x[ok] ** 2))
    if not total > 0:
        return 0.0
    explained = 0.0
    for k in range(p):
        sel = ok & (phase == k)
        if sel.any():
            explained += sel.sum() * float(x[sel].mean()) ** 2
    return float(min(1.0, explained / total))


def _phase_medians(e, k: int = 4) -> np.ndarray:
    """Median of ``e[i]`` over the frames ``i ≡ p (mod k)``, for each phase ``p`` (NaN where none)."""
    e = np.asarray(e, float)
    out = np.full(k, np.nan)
    for p in range(k):
        x = e[p::k]
        x = x[np.isfinite(x)]
        if len(x):
            out[p] = float(np.median(x))
    return out


def detect_parity(energies: dict) -> dict:
    """Is there a field-parity pattern in a camera's motion energies?  ``energies`` as
    from :func:`motion_energies` with steps (1, 2, 4).

    *Content*: in footage made of single fields (lines doubled), two frames
    of different field parity differ everywhere there is detail (half a line
    apart), so their change sits well above the noise floor of two frames of
    the same parity.  For each step ``s`` and each phase ``i mod 4`` the
    median change is compared with the lowest of all (the floor): the phases
    within ``CONTENT_RATIO`` of it are *clean* (same-parity comparisons).
    Alternating fields (0,1,0,1): no clean phase at step 1, all at step 2;
    fields in pairs (0,0,1,1, a 4-frame cycle): every second phase at step 1,
    none at step 2, all at step 4.

    *Cycle*: without such clear content, the change per frame may still
    alternate with a 2- or 4-frame period (:func:`_cycle_strength` of
    ``e_1`` ≥ ``CYCLE_MIN``): fields in pairs whose half-line jump is faint,
    or fields unevenly spaced in time.  A 2-frame cycle: the smaller changes
    (every second frame; the same field twice, or the fields closer in time)
    are the clean ones at step 1, and all at step 2; a 4-frame cycle: step 4.

    Returns ``{"period": 1|2|4`` (frames this far apart always have the same
    parity; 1 = no pattern), ``"basis"`` (``"content"``, ``"cycle"`` or None),
    ``"step"`` (the smallest step with clean
    phases: what the sync scores on), ``"clean": {"1": [phases], "2": ...,
    "4": ...}`` (phases ``i mod 4``), ``"content_ratio": {"1": [4 ratios to
    the floor], ...}``, ``"cycle_strength": {"2": s, "4": s}, "why": text}``.
    """
    steps = [s for s in (1, 2, 4) if energies.get(s) is not None and np.isfinite(energies[s]).any()]
    med = {s: _phase_medians(energies[s]) for s in steps}
    allm = np.concatenate([m for m in med.values()]) if med else np.array([np.nan])
    floor = float(np.nanmin(allm)) if np.isfinite(allm).any() else math.nan
    ratio = {s: (m / floor if floor > 0 else np.full(4, np.nan)) for s, m in med.items()}
    clean = {s: [int(p) for p in range(4) if np.isfinite(r[p]) and r[p] <= CONTENT_RATIO] for s, r in ratio.items()}
    e1 = energies.get(1)
    c2 = _cycle_strength(e1, 2) if e1 is not None else math.nan
    c4 = _cycle_strength(e1, 4) if e1 is not None else math.nan
    content = bool(floor > 0) and 1 in ratio and bool(np.nanmax(ratio[1]) >= CONTENT_JUMP)
    period, step, why = 1, 1, "no field-parity pattern in the motion energy"
    if content:
        period = next((s for s in (2, 4) if len(clean.get(s, [])) == 4), 4)
        step = next((s for s in (1, 2, 4) if clean.get(s)), 4)
        if period == 2:
            why = (f"successive frames differ {np.nanmin(ratio[1]):.2f} times as much as frames two apart "
                   "(the fields alternate)")
        elif step == 1:
            why = (f"every second pair of successive frames differs {np.nanmax(ratio[1]):.2f} times as much "
                   "as the others (the fields come in pairs: a 4-frame cycle)")
        else:
            why = "frames differ less four apart than one or two apart (a 4-frame field pattern)"
    else:
        four = c4 >= CYCLE_MIN and not c2 >= 0.6 * c4      # a 4-frame cycle that is not just a 2-frame one
        if four:
            period = step = 4
            why = f"the change per frame follows a 4-frame cycle (strength {c4:.2f})"
            clean = {s: (list(range(4)) if s == 4 else []) for s in clean}
        elif c2 >= CYCLE_MIN:
            # every second change is the smaller: successive frames of the same field (fields in
            # pairs, 0,0,1,1) or fields closer in time - score on those, or over 2 frames
            period = 2
            r1 = ratio.get(1, np.full(4, np.nan))
            low = [0, 2] if np.nansum(r1[[0, 2]]) <= np.nansum(r1[[1, 3]]) else [1, 3]
            why = (f"the change per frame alternates with a 2-frame cycle (strength {c2:.2f}; the smaller "
                   f"changes at frames {low[0]}, {low[1]} mod 4)")
            clean = {s: (low if s == 1 else list(range(4))) for s in clean}
        else:                                               # progressive: every comparison is clean
            clean = {s: list(range(4)) for s in clean}

    def num(x):
        return round(float(x), 4) if math.isfinite(x) else None
    basis = "content" if content else ("cycle" if period > 1 else None)
    return {"period": period, "step": step, "basis": basis, "clean": {str(s): c for s, c in clean.items()},
            "content_ratio": {str(s): [num(x) for x in r] for s, r in ratio.items()},
            "cycle_strength": {"2": num(c2), "4": num(c4)}, "why": why}


def _clean_energy(e, phases) -> np.ndarray:
    """``e`` with the frames of other phases (``i mod 4`` not in ``phases``) set to NaN."""
    e = np.array(e, float)
    if phases is not None and len(phases) < 4:
        keep = np.isin(np.arange(len(e)) % 4, list(phases))
        e[~keep] = np.nan
    return e


# ----------------------------------------------------------------------------- offset
VERDICTS = ("confident", "weak", "contradicted")
MIN_SCORE = 0.5           # a confident offset correlates at least this well ...
MIN_MARGIN = 0.10         # ... and beats a rival peak by at least this much ...
MIN_FLANK_MARGIN = 0.04   # ... or, when the runner-up is on its own peak's flank, by this much
LOBE_TOLERANCE = 0.02     # a rise smaller than this on the flank of the peak is noise, not another peak


class SyncUncertain(ArmcapError):
    """The automatic offset is not confident; ``result`` holds the :class:`SyncResult` and its evidence."""

    def __init__(self, message: str, result: "SyncResult"):
        super().__init__(message)
        self.result = result


@dataclass
class SyncResult:
    """The offset found (camera-2 index = camera-1 index + ``offset``) and its evidence.

    ``score``: normalised correlation (−1..1) at ``offset``; ``runner_up_lag``
    and ``second_best_score``: the best lag more than ``exclusion`` (1) lags
    away - another peak, or the flank of a peak too broad to pin the frame;
    ``margin`` = ``score − second_best_score``; ``details["other_peak"]``:
    the best lag outside the main peak's flanks (a separate explanation of
    the motion, e.g. a field-parity echo); ``lags``/``scores``: the whole
    correlation curve.

    ``verdict``: ``confident`` (score ≥ MIN_SCORE; margin ≥ MIN_MARGIN over
    a rival peak, or ≥ MIN_FLANK_MARGIN when the runner-up is on the flank of
    the best lag's own peak - ``details["runner_up_kind"]``; the peak inside
    the searched lags; no other evidence against it),
    ``weak`` (not so: the offset is a guess and must not be used unchecked)
    or ``contradicted`` (a second, equally valid scoring in
    :func:`choose_offset` is confident about another lag).  ``reasons``: why, in words.  ``parity``: the field
    parity compensation used (``step`` 1 = none) and what was detected.
    """
    offset: int
    score: float
    second_best_score: float
    lags: np.ndarray
    scores: np.ndarray
    method: str = METHOD
    window_frames: int = 0
    exclusion: int = 1
    details: dict = field(default_factory=dict)
    runner_up_lag: int | None = None
    verdict: str = ""
    reasons: list = field(default_factory=list)
    parity: dict = field(default_factory=dict)

    def __post_init__(self):
        if not self.verdict:
            self.verdict, self.reasons = _judge(self)

    @property
    def margin(self) -> float:
        """``score − second_best_score`` (NaN when either is undefined)."""
        return float(self.score - self.second_best_score)

    @property
    def confident(self) -> bool:
        return self.verdict == "confident"

    def explain(self) -> str:
        """One sentence: the offset, its verdict and why."""
        ru = "" if self.runner_up_lag is None else (f", runner-up {self.runner_up_lag} at "
                                                   f"{self.second_best_score:.3f} (margin {self.margin:.3f})")
        comp = self.parity.get("step", 1)
        partial = any(p is not None and len(p) < 4 for p in self.parity.get("phases") or [])
        par = (f", scored on same-parity frames {comp} apart" if comp and comp > 1 else "") + \
            (", on the changes between frames of the same field only" if partial else "")
        why = "; ".join(self.reasons)
        return (f"camera offset {self.offset} ({self.verdict}): correlation {self.score:.3f}{ru}{par}"
                + (f" - {why}" if why else ""))

    def with_verification(self, verification: dict) -> "SyncResult":
        """This result updated by :func:`verify_offset`'s answer (a new object).

        ``verified`` → the offset stands, ``confident``; ``refined`` → the
        tracks' better offset replaces it, ``confident`` (the motion score's
        offset kept in ``details["motion_offset"]``); ``ambiguous`` → the
        tracks cannot tell: the verdict stays as it was (a weak one stays weak).
        """
        import copy
        new = copy.deepcopy(self)
        v = verification.get("verdict")
        new.details["verification"] = {k: verification[k] for k in
                                       ("verdict", "offset", "best_offset", "lags", "residual_px", "reason")
                                       if k in verification}
        new.details["motion_verdict"] = self.verdict       # the motion score's own verdict, kept
        if v in ("verified", "refined"):
            new.method = f"{self.method}+track-residual"
        if v == "verified":
            new.verdict, new.reasons = "confident", [f"verified by the tracks: {verification.get('reason', '')}"]
        elif v == "refined":
            new.details["motion_offset"] = int(self.offset)
            new.offset = int(verification["best_offset"])
            j = np.flatnonzero(np.asarray(self.lags) == new.offset)
            new.score = float(self.scores[j[0]]) if len(j) else math.nan
            new.verdict = "confident"
            new.reasons = [f"refined by the tracks from {self.offset} to {new.offset}: "
                           f"{verification.get('reason', '')}"]
        else:
            new.reasons = list(self.reasons) + [f"the tracks cannot tell: {verification.get('reason', '')}"]
        return new

    def to_dict(self, n1: int | None = None, n2: int | None = None, ratio: float | None = None) -> dict:
        """The ``sync.json`` content (FORMATS.md): offsets, method, evidence (score,
        runner-up lag and score, margin, verdict and reasons, parity
        compensation, the correlation curve: ``scores`` to 3 decimals for the
        lags ``lag_range[0] .. lag_range[1]``) and, with the frame counts
        ``n1``, ``n2`` given, the unpaired frames."""
        def num(x, nd=6):
            x = float(x)
            return round(x, nd) if math.isfinite(x) else None

        d = {"offsets": [0, int(self.offset)], "method": "auto",
             "evidence": {"method": self.method, "score": num(self.score),
                          "runner_up": {"lag": None if self.runner_up_lag is None else int(self.runner_up_lag),
                                        "score": num(self.second_best_score)},
                          "second_best_score": num(self.second_best_score), "margin": num(self.margin),
                          "verdict": self.verdict, "reasons": list(self.reasons),
                          "parity": _jsonable(self.parity) if self.parity else {"step": 1},
                          "window_frames": int(self.window_frames), "exclusion": int(self.exclusion),
                          "lag_range": [int(self.lags[0]), int(self.lags[-1])] if len(self.lags) else [],
                          "scores": [num(x, 3) for x in self.scores],
                          **_jsonable(self.details)}}
        if n1 is not None and n2 is not None:
            _, u1, u2 = pair_frames(n1, n2, self.offset, ratio=ratio)
            d["unpaired"] = {"camera1": u1.tolist(), "camera2": u2.tolist()}
        return d


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple, np.ndarray)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return round(float(x), 6) if math.isfinite(float(x)) else None
    return x


def _judge(res: SyncResult) -> tuple[str, list]:
    """(verdict, reasons) of a correlation curve on its own."""
    reasons = []
    if not math.isfinite(res.score) or res.score < MIN_SCORE:
        reasons.append(f"the best correlation {res.score:.3f} is below {MIN_SCORE}: the two videos' motion "
                       "hardly agrees at any lag")
    m = res.margin
    flank = res.details.get("runner_up_kind") == "flank"
    need = MIN_FLANK_MARGIN if flank else MIN_MARGIN
    if not math.isfinite(m):
        reasons.append("there is no other lag to compare the best one with")
    elif m < need:
        if flank:
            reasons.append(f"the peak is flat: lag {res.runner_up_lag}, {abs(res.runner_up_lag - res.offset)} "
                           f"frames away, scores nearly as well ({res.second_best_score:.3f}, margin {m:.3f} "
                           f"< {need})")
        else:
            reasons.append(f"lag {res.runner_up_lag} scores nearly as well ({res.second_best_score:.3f}, "
                           f"margin {m:.3f} < {need})")
    lags = np.asarray(res.lags)
    if len(lags) and res.offset in (int(lags.min()), int(lags.max())):
        reasons.append(f"the best lag {res.offset} is at the end of the searched lags "
                       f"({int(lags.min())}..{int(lags.max())}): the true offset may lie beyond")
    return ("weak" if reasons else "confident"), reasons


def _ncc(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3:
        return math.nan
    a, b = a[ok], b[ok]
    sa, sb = float(a.std()), float(b.std())
    tiny = 1e-9 * (1.0 + float(np.abs(a).mean()) + float(np.abs(b).mean()))
    if sa <= tiny or sb <= tiny:
        return math.nan                                  # a flat curve correlates with nothing
    return float(((a - a.mean()) * (b - b.mean())).mean() / (sa * sb))


def _main_lobe(scores: np.ndarray, best: int, exclusion: int, tol: float = LOBE_TOLERANCE) -> tuple[int, int]:
    """Index range ``[lo, hi]`` of the peak at ``best``: each flank followed outwards while
    the curve does not rise more than ``tol`` above its lowest point so far,
    and at least ``exclusion`` lags each side."""
    n = len(scores)

    def walk(step):
        j, low, end = best, scores[best], best
        while 0 <= j + step < n:
            s = scores[j + step]
            if not np.isfinite(s):
                break
            if s > low + tol:
                break
            j += step
            if s <= low:
                low, end = s, j
        return end

    lo, hi = walk(-1), walk(+1)
    return min(lo, max(best - exclusion, 0)), max(hi, min(best + exclusion, n - 1))


def _peak_and_runner_up(lags, scores, exclusion):
    """(index of the best lag, runner-up lag, its score, other peak lag, its score, runner-up kind).

    The runner-up is the best lag more than ``exclusion`` lags from the best
    (on a broad or flat-topped peak that is a lag on its flank: the peak does
    not pin the frame); the other peak is the best lag outside the main
    peak's flanks (:func:`_main_lobe`) - a separate explanation of the motion.
    """
    best = int(np.nanargmax(scores))
    far = (np.abs(np.arange(len(scores)) - best) > exclusion) & np.isfinite(scores)
    ru_lag, ru, ru_j = None, math.nan, None
    if far.any():
        ru_j = int(np.flatnonzero(far)[np.argmax(scores[far])])
        ru_lag, ru = int(lags[ru_j]), float(scores[ru_j])
    lo, hi = _main_lobe(scores, best, exclusion)
    kind = None if ru_j is None else ("flank" if lo <= ru_j <= hi else "peak")
    outside = np.ones(len(scores), bool)
    outside[lo:hi + 1] = False
    outside &= np.isfinite(scores)
    pk_lag, pk = None, math.nan
    if outside.any():
        j = int(np.flatnonzero(outside)[np.argmax(scores[outside])])
        pk_lag, pk = int(lags[j]), float(scores[j])
    return best, ru_lag, ru, pk_lag, pk, kind


def correlation_curve(energy1, energy2, max_lag: int = 30, window: int | None = 120, despike: int = 5,
                      min_overlap: int = 15) -> tuple[np.ndarray, np.ndarray, int]:
    """``(lags, scores, window)``: normalised correlation of ``energy1[n]`` with
    ``energy2[n + L]`` over camera-1 frames ``n < window`` for ``L`` in
    ``−max_lag..max_lag`` (after a ``despike``-frame running median; NaN where
    fewer than ``min_overlap`` frames overlap)."""
    e1, e2 = _despike(energy1, despike), _despike(energy2, despike)
    n1, n2 = len(e1), len(e2)
    W = n1 if window is None else min(int(window), n1)
    lags = np.arange(-int(max_lag), int(max_lag) + 1)
    scores = np.full(len(lags), np.nan)
    for j, L in enumerate(lags):
        lo = max(0, -L)
        hi = min(W, n2 - L)
        if hi - lo < min_overlap:
            continue
        scores[j] = _ncc(e1[lo:hi], e2[lo + L:hi + L])
    return lags, scores, W


def estimate_offset(energy1, energy2, max_lag: int = 30, window: int | None = 120, despike: int = 5,
                    min_overlap: int = 15, exclusion: int = 1) -> SyncResult:
    """The offset maximising the normalised cross-correlation of two motion-energy curves,
    with its runner-up, margin and verdict (see :class:`SyncResult`).

    For each lag ``L`` in ``−max_lag .. max_lag`` the curves are compared as
    ``energy1[n]`` against ``energy2[n + L]`` over camera-1 frames
    ``n < window`` (the first seconds, where the sync jerk dominates; None =
    everything), after a ``despike``-frame running median.  Lags with fewer
    than ``min_overlap`` common frames score NaN.  Raises ArmcapError when no
    lag can be scored (curves too short or without any change).
    """
    lags, scores, W = correlation_curve(energy1, energy2, max_lag, window, despike, min_overlap)
    if not np.isfinite(scores).any():
        raise ArmcapError("cannot synchronise: the motion-energy curves are too short or show no change "
                          f"(camera 1: {len(energy1)} frames, camera 2: {len(energy2)} frames, lags ±{max_lag})")
    best, ru_lag, ru_score, pk_lag, pk, kind = _peak_and_runner_up(lags, scores, exclusion)
    details = {"max_lag": int(max_lag), "despike": int(despike), "runner_up_kind": kind,
               "other_peak": {"lag": pk_lag, "score": round(pk, 6) if math.isfinite(pk) else None}}
    if 0 < best < len(lags) - 1 and np.isfinite(scores[best - 1:best + 2]).all():
        y0, y1, y2 = scores[best - 1:best + 2]
        den = y0 - 2 * y1 + y2
        sub = float(lags[best] + (0.5 * (y0 - y2) / den if den < 0 else 0.0))
        details["subframe"] = round(sub, 2)
        if abs(sub - lags[best]) > 0.3:
            lo = int(math.floor(sub))
            details["between"] = [lo, lo + 1]
    return SyncResult(offset=int(lags[best]), score=float(scores[best]), second_best_score=ru_score, lags=lags,
                      scores=scores, window_frames=W, exclusion=exclusion, runner_up_lag=ru_lag, details=details)


def sync_videos(video1, video2, max_lag: int = 30, seconds: float = 4.0, ratio: float | None = None,
                progress=None, should_stop=None) -> SyncResult:
    """Open two videos, check their frame rates and estimate the offset from the first
    ``seconds`` (plus ``max_lag`` frames of camera 2).  Field parity is not
    looked at: :func:`choose_offset` is the honest one."""
    from app.core.video import open_video
    with open_video(video1) as s1, open_video(video2) as s2:
        check_rates(s1.fps, s2.fps, ratio)
        if ratio not in (None, 1, 1.0):
            raise ArmcapError("automatic synchronisation needs cameras with the same frame rate; "
                              "give the offset by hand")
        n = int(round(seconds * s1.fps)) if s1.fps > 0 else 120
        e1 = motion_energy(s1, min(n, s1.n_frames), should_stop=should_stop)
        if progress:
            progress(1, 2)
        e2 = motion_energy(s2, min(n + max_lag, s2.n_frames), should_stop=should_stop)
        if progress:
            progress(2, 2)
    res = estimate_offset(e1, e2, max_lag=max_lag, window=n)
    res.details.update({"fps": [s1.fps, s2.fps], "seconds": seconds})
    return res


def choose_offset(video1, video2, max_lag: int = 30, require: str = "confident", window: int = 150,
                  parity="auto", ratio: float | None = None, progress=None, should_stop=None) -> SyncResult:
    """The camera offset from the motion in both videos, with its evidence and verdict.

    ``video1``, ``video2``: paths, open :class:`~app.core.video.VideoSource`
    objects or sequences of grey frames.  The motion energy of the first
    ``window`` frames of camera 1 (and ``window + max_lag`` of camera 2) is
    computed over 1, 2 and 4 frames.  ``parity``: ``"auto"`` detects a
    field-parity pattern in each camera (:func:`detect_parity`) and scores
    on same-parity comparisons only: the smallest step at which both cameras
    have them (alternating fields: changes over 2 frames; fields in pairs:
    the changes between the two frames of a pair, the others left out), so
    the fields' half-line jump and uneven spacing cancel; 1, 2 or 4 forces a
    step (all frames).  The curves are correlated (:func:`estimate_offset`)
    and cross-checked with the next larger clean step: when both are
    confident but more than a frame apart the verdict is ``contradicted``.
    The uncompensated result is kept in ``details["uncompensated"]``.

    What ``confident`` promises: no rival lag explains the motion nearly as
    well, and the peak is not flat.  The adjacent lags are not competitors of
    a motion score (its peak is several frames wide; with alternating fields
    and an odd offset paired frames are half a frame apart whatever the
    lag), so the last frame is for :func:`verify_offset` to settle:
    ``details["subframe"]`` is the peak's interpolated position, and
    ``details["between"]`` names the two lags when it lies near halfway.

    ``require="confident"`` raises :class:`SyncUncertain` (an ArmcapError
    carrying the result) unless the verdict is ``confident``;
    ``require="any"`` returns whatever was found - the caller must then look
    at ``result.verdict`` and not use a weak offset unchecked (verify it by
    the tracks with :func:`verify_offset`).
    """
    if require not in ("confident", "any"):
        raise ValueError("require must be 'confident' or 'any'")
    from pathlib import Path

    from app.core.video import VideoSource, open_video
    opened = []

    def src(v):
        if isinstance(v, (str, Path)):
            s = open_video(v)
            opened.append(s)
            return s
        return v

    try:
        s1, s2 = src(video1), src(video2)
        fps = [getattr(s, "fps", None) for s in (s1, s2)]
        if isinstance(s1, VideoSource) and isinstance(s2, VideoSource):
            check_rates(s1.fps, s2.fps, ratio)
        if ratio not in (None, 1, 1.0):
            raise ArmcapError("automatic synchronisation needs cameras with the same frame rate; "
                              "give the offset by hand")
        N1, N2 = len(s1), len(s2)
        n1, n2 = min(N1, int(window)), min(N2, int(window) + int(max_lag))
        en = []
        for k, (s, n) in enumerate(((s1, n1), (s2, n2))):
            en.append(motion_energies(s, n, steps=(1, 2, 4), should_stop=should_stop))
            if progress:
                progress(k + 1, 2)
    finally:
        for s in opened:
            s.close()
    found = [detect_parity(e) for e in en]
    if parity == "auto":
        # the smallest step at which both cameras have same-parity comparisons
        step = next((s for s in (1, 2, 4) if all(f["clean"].get(str(s)) for f in found)
                     and s >= max(f["step"] for f in found)), 4)
    elif parity in (1, 2, 4):
        step = int(parity)
    else:
        raise ValueError("parity must be 'auto', 1, 2 or 4")

    def phases(f, s):
        c = f["clean"].get(str(s)) if parity == "auto" else None
        return c if c else None

    use = [phases(f, step) for f in found]
    curves = [_clean_energy(e[step], ph) for e, ph in zip(en, use)]
    min_overlap = max(15, min(n1, n2) // 3)
    res = estimate_offset(curves[0], curves[1], max_lag=max_lag, window=n1, min_overlap=min_overlap)
    partial = any(u is not None and len(u) < 4 for u in use)
    res.method = (METHOD if step == 1 and not partial else
                  f"{METHOD} (same-parity frames, step {step}" + (", same-field phases only)" if partial else ")"))
    res.parity = {"step": step, "phases": [u if u is None else list(u) for u in use], "mode": parity,
                  "detected": [{k: f[k] for k in ("period", "basis", "step", "clean", "why", "content_ratio",
                                                  "cycle_strength")} for f in found]}
    res.details.update({"fps": fps, "frames_used": [n1, n2], "min_overlap": min_overlap})
    if step != 1 or partial:          # what the uncompensated score would have said
        naive = estimate_offset(en[0][1], en[1][1], max_lag=max_lag, window=n1, min_overlap=min_overlap)
        res.details["uncompensated"] = {"offset": naive.offset, "score": naive.score,
                                        "runner_up_lag": naive.runner_up_lag, "margin": naive.margin,
                                        "verdict": naive.verdict}
    # a second, equally valid scoring (a larger step with same-parity comparisons): it must not point elsewhere
    other = next((s for s in (2, 4) if s > step and all(phases(f, s) or parity != "auto" for f in found)), None)
    if other is not None:
        alt = estimate_offset(*(_clean_energy(e[other], phases(f, other)) for e, f in zip(en, found)),
                              max_lag=max_lag, window=n1, min_overlap=min_overlap)
        res.details["cross_check"] = {"step": other, "offset": alt.offset, "score": alt.score,
                                      "margin": alt.margin, "verdict": alt.verdict}
        if alt.verdict == "confident" and abs(alt.offset - res.offset) > 1 and res.verdict == "confident":
            res.verdict = "contradicted"
            res.reasons.append(f"scored on changes over {other} frames the best lag is {alt.offset} "
                               f"(correlation {alt.score:.3f}, margin {alt.margin:.3f}), not {res.offset}")
    if require == "confident" and res.verdict != "confident":
        raise SyncUncertain(f"cannot trust the automatic camera offset: {res.explain()}. Give the offset by "
                            "hand (--offset N) or have it verified by the tracked markers", res)
    return res


def sync_event_frame(energy, quiet_frames: int = 4, high: float = 0.4, low: float = 0.12,
                     despike: int = 5) -> int:
    """The frame where the hand returns after the sync jerk: the end of the first burst of motion.

    ``energy`` as from :func:`motion_energy` (``energy[i]`` = change from
    frame ``i − 1`` to ``i``).  After a ``despike``-frame running median (which
    removes image-shift spikes and the dips where the hand turns), with
    ``base`` the 10th percentile and ``peak`` the maximum: the burst starts at
    the first frame above ``base + high·(peak − base)`` and ends at the last
    frame above ``base + low·(peak − base)`` before ``quiet_frames`` frames in
    a row below it.  That last moving frame is where the hand arrives back.
    Raises ArmcapError when there is no burst.
    """
    e = _despike(np.asarray(energy, float), despike)
    fin = np.isfinite(e)
    if fin.sum() < quiet_frames + 2:
        raise ArmcapError("cannot find the sync event: too few frames")
    base = float(np.nanpercentile(e, 10))
    peak = float(np.nanmax(e))
    if not peak > base * (1 + 1e-6) + 1e-9:
        raise ArmcapError("cannot find the sync event: the video shows no motion")
    hi_thr, lo_thr = base + high * (peak - base), base + low * (peak - base)
    first = int(np.flatnonzero(fin & (e > hi_thr))[0])
    end, quiet = first, 0
    for i in range(first + 1, len(e)):
        if np.isfinite(e[i]) and e[i] > lo_thr:
            end, quiet = i, 0
        else:
            quiet += 1
            if quiet >= quiet_frames:
                break
    return int(end)


# ----------------------------------------------------------------------------- pairing
def check_rates(fps1: float | None, fps2: float | None, ratio: float | None = None) -> None:
    """Refuse cameras with different frame rates unless ``ratio`` (camera-2 frames per
    camera-1 frame) is stated and agrees with them."""
    if fps1 is None or fps2 is None or not (fps1 > 0 and fps2 > 0):
        return
    actual = fps2 / fps1
    if ratio is None:
        if abs(actual - 1.0) > FPS_TOLERANCE:
            raise ArmcapError(f"the cameras run at different frame rates ({fps1:g} and {fps2:g} frames/s); "
                              "frames cannot be paired one to one - state the pairing ratio "
                              f"(camera-2 frames per camera-1 frame, here {actual:g}; armcap process "
                              f"--ratio {actual:g}) to pair them")
    elif abs(actual / ratio - 1.0) > 0.01:
        raise ArmcapError(f"the pairing ratio {ratio:g} does not match the frame rates "
                          f"({fps1:g} and {fps2:g} frames/s give {actual:g})")


def pair_frames(n1: int, n2: int, offset: int, fps1: float | None = None, fps2: float | None = None,
                ratio: float | None = None):
    """Frames of two cameras that show the same instant.

    Camera-1 frame ``i`` pairs with camera-2 frame ``i·ratio + offset``
    (``ratio`` = 1 unless stated; only where that is a whole frame number in
    ``0 .. n2 − 1``).  Returns ``(pairs (K, 2) int, unpaired1, unpaired2)``:
    the frames of each camera with no partner.  Different ``fps1``/``fps2``
    without a ``ratio`` raise ArmcapError.
    """
    check_rates(fps1, fps2, ratio)
    n1, n2, offset = int(n1), int(n2), int(offset)
    if n1 < 0 or n2 < 0:
        raise ArmcapError("frame counts must not be negative")
    r = 1.0 if ratio is None else float(ratio)
    if not r > 0:
        raise ArmcapError(f"the pairing ratio must be positive (got {ratio})")
    i1 = np.arange(n1)
    x = i1 * r + offset
    i2 = np.rint(x).astype(np.int64)
    ok = (np.abs(x - i2) < 1e-6) & (i2 >= 0) & (i2 < n2)
    pairs = np.column_stack([i1[ok], i2[ok]]).astype(np.int64).reshape(-1, 2)
    used2 = np.zeros(n2, bool)
    used2[pairs[:, 1]] = True
    return pairs, i1[~ok].astype(np.int64), np.flatnonzero(~used2).astype(np.int64)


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


def verify_offset(tracks_uv1, frames1, tracks_uv2, frames2, calibrations, offset: int, lags=range(-3, 4),
                  interpolate: bool = True, ratio: float = VERIFY_RATIO, min_diff_px: float = VERIFY_DIFF_PX,
                  min_points: int = VERIFY_MIN_POINTS, min_speed_px: float = VERIFY_MIN_SPEED) -> dict:
    """Check a camera offset by triangulating the tracked markers at neighbouring lags.

    ``tracks_uv1`` (F1, M, 2), ``frames1`` (F1,): camera 1's tracked marker
    pixels (NaN = not seen) on its own frame numbers; likewise camera 2.
    ``calibrations``: the two :class:`~app.core.calibration.Calibration`.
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
    points).
    """
    from app.core.triangulate import reconstruct

    uv1 = np.asarray(tracks_uv1, float)
    uv2 = np.asarray(tracks_uv2, float)
    f1 = np.asarray(frames1).astype(np.int64)
    f2 = np.asarray(frames2).astype(np.int64)
    if uv1.ndim != 3 or uv2.ndim != 3 or uv1.shape[-1] != 2 or uv2.shape[-1] != 2:
        raise ArmcapError(f"tracks must be (frames, markers, 2) arrays, got {uv1.shape} and {uv2.shape}")
    if uv1.shape[1] != uv2.shape[1]:
        raise ArmcapError(f"the cameras track different numbers of markers ({uv1.shape[1]} and {uv2.shape[1]})")
    if len(f1) != len(uv1) or len(f2) != len(uv2):
        raise ArmcapError("each track needs one frame number per row")
    offset = int(offset)
    deltas = sorted({int(d) for d in lags} | {0})
    cand = [offset + d for d in deltas]
    steps = np.diff(np.unique(f2))
    max_gap = (2 * int(np.median(steps)) if len(steps) else 0) if interpolate else 0
    def speeds(uv, f):
        """Speed (px per frame) of each (row, marker) of a track, by central differences."""
        order = np.argsort(f)
        out = np.full(uv.shape[:2], np.nan)
        if len(f) >= 3:
            fo, uo = f[order].astype(float), uv[order]
            sp = np.full(uo.shape[:2], np.nan)
            sp[1:-1] = np.linalg.norm(uo[2:] - uo[:-2], axis=-1) / (fo[2:] - fo[:-2])[:, None]
            out[order] = sp
        return out

    moving1 = speeds(uv1, f1) >= min_speed_px
    speed2 = speeds(uv2, f2)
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
    b = int(np.nanargmin(res))
    best = cand[b]
    out["best_offset"] = best
    others = np.delete(res, b)
    fin = np.isfinite(others)
    if fin.any():
        j = int(np.flatnonzero(fin)[np.argmin(others[fin])])
        ru_lag = [c for k, c in enumerate(cand) if k != b][j]
        ru = float(others[j])
    else:
        ru_lag, ru = None, math.nan
    out["runner_up"] = {"offset": ru_lag, "residual_px": round(ru, 4) if math.isfinite(ru) else None}
    clear = math.isfinite(ru) and ru >= ratio * res[b] and ru - res[b] >= min_diff_px
    at_end = len(cand) > 1 and b in (0, len(cand) - 1)
    desc = (f"median residual {res[b]:.2f} px at offset {best}, next best {ru:.2f} px at {ru_lag}"
            if math.isfinite(ru) else f"median residual {res[b]:.2f} px at offset {best}, no other lag scored")
    if not clear:
        out["reason"] = desc + f": not a clear minimum (needs ×{ratio:g} and {min_diff_px:g} px)"
    elif at_end and best != offset:
        out["reason"] = desc + f": the minimum is at the end of the tried lags ({cand[0]}..{cand[-1]}); try wider"
    elif best == offset:
        out["verdict"], out["reason"] = "verified", desc
    else:
        out["verdict"], out["reason"] = "refined", desc
    return out
