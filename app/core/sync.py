"""Synchronising two cameras that started at different times.

Convention (used everywhere in armcap): camera 1's frame ``N`` shows the
same instant as camera 2's frame ``N + offset``.

The evidence is the sync event of SPEC §1: at the start of each take the
subject moves the hand rapidly up and down, which makes a burst of image
change in both videos.  :func:`motion_energy` turns a video into a curve of
image change per frame; :func:`estimate_offset` finds the lag at which the
two curves agree best (normalised cross-correlation over the first seconds);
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


def motion_energy(video_source, frames=None, downsample: int = DOWNSAMPLE, compensate_shifts: bool = True,
                  progress=None, should_stop=None) -> np.ndarray:
    """Image change per frame: ``e[i]`` = mean |frame_i − frame_{i−1}| (grey levels) over a
    ``downsample``-times area-reduced copy; ``e[0]`` is NaN (no predecessor).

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
    idx, get, close = _frames_of(video_source, frames)
    try:
        out = np.full(len(idx), np.nan)
        prev = prev_full = prev_f = None
        for j, i in enumerate(idx):
            if should_stop is not None and should_stop():
                break
            full = np.asarray(get(i))
            if full.ndim == 3:
                full = cv2.cvtColor(full, cv2.COLOR_BGR2GRAY)
            img = full
            if downsample > 1:
                h, w = full.shape[0] // downsample, full.shape[1] // downsample
                img = cv2.resize(full, (w, h), interpolation=cv2.INTER_AREA)
            cur = img.astype(np.int16)
            cur_f = _bright(img) if compensate_shifts else None
            if prev is not None:
                e = float(cv2.absdiff(cur, prev).mean())
                if compensate_shifts:
                    (dx, dy), _ = cv2.phaseCorrelate(prev_f, cur_f)
                    sx, sy = int(round(dx * max(downsample, 1))), int(round(dy * max(downsample, 1)))
                    if sx or sy:
                        moved = _shifted(prev_full, sx, sy)
                        if downsample > 1:
                            moved = cv2.resize(moved, (img.shape[1], img.shape[0]), interpolation=cv2.INTER_AREA)
                        e = min(e, float(cv2.absdiff(cur, moved.astype(np.int16)).mean()))
                out[j] = e
            prev, prev_full, prev_f = cur, full, cur_f
            if progress is not None and j % 16 == 0:
                progress(j + 1, len(idx))
        return out
    finally:
        if close is not None:
            close.close()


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


# ----------------------------------------------------------------------------- offset
@dataclass
class SyncResult:
    """The offset found (camera-2 index = camera-1 index + ``offset``) and its evidence.

    ``score``: normalised correlation (−1..1) at ``offset``; ``second_best_score``:
    the best correlation at lags more than ``exclusion`` frames away (a clear
    result has ``score`` near 1 and well above it); ``lags``/``scores``: the
    whole correlation curve.
    """
    offset: int
    score: float
    second_best_score: float
    lags: np.ndarray
    scores: np.ndarray
    method: str = METHOD
    window_frames: int = 0
    exclusion: int = 2
    details: dict = field(default_factory=dict)

    @property
    def margin(self) -> float:
        """``score − second_best_score`` (NaN when either is undefined)."""
        return float(self.score - self.second_best_score)

    def to_dict(self, n1: int | None = None, n2: int | None = None, ratio: float | None = None) -> dict:
        """The ``sync.json`` content (FORMATS.md): offsets, method, evidence and,
        with the frame counts ``n1``, ``n2`` given, the unpaired frames."""
        def num(x):
            x = float(x)
            return round(x, 6) if math.isfinite(x) else None

        d = {"offsets": [0, int(self.offset)], "method": "auto",
             "evidence": {"method": self.method, "score": num(self.score),
                          "second_best_score": num(self.second_best_score), "margin": num(self.margin),
                          "window_frames": int(self.window_frames), "exclusion": int(self.exclusion),
                          "lags": [int(x) for x in self.lags], "scores": [num(x) for x in self.scores],
                          **self.details}}
        if n1 is not None and n2 is not None:
            _, u1, u2 = pair_frames(n1, n2, self.offset, ratio=ratio)
            d["unpaired"] = {"camera1": u1.tolist(), "camera2": u2.tolist()}
        return d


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


def estimate_offset(energy1, energy2, max_lag: int = 30, window: int | None = 120, despike: int = 5,
                    min_overlap: int = 15, exclusion: int = 2) -> SyncResult:
    """The offset maximising the normalised cross-correlation of two motion-energy curves.

    For each lag ``L`` in ``−max_lag .. max_lag`` the curves are compared as
    ``energy1[n]`` against ``energy2[n + L]`` over camera-1 frames
    ``n < window`` (the first seconds, where the sync jerk dominates; None =
    everything), after a ``despike``-frame running median.  Lags with fewer
    than ``min_overlap`` common frames score NaN.  Raises ArmcapError when no
    lag can be scored (curves too short or without any change).
    """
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
    if not np.isfinite(scores).any():
        raise ArmcapError("cannot synchronise: the motion-energy curves are too short or show no change "
                          f"(camera 1: {n1} frames, camera 2: {n2} frames, lags ±{max_lag})")
    best = int(np.nanargmax(scores))
    far = np.abs(lags - lags[best]) > exclusion
    second = float(np.nanmax(scores[far])) if np.isfinite(scores[far]).any() else math.nan
    return SyncResult(offset=int(lags[best]), score=float(scores[best]), second_best_score=second, lags=lags,
                      scores=scores, window_frames=W, exclusion=exclusion,
                      details={"max_lag": int(max_lag), "despike": int(despike)})


def sync_videos(video1, video2, max_lag: int = 30, seconds: float = 4.0, ratio: float | None = None,
                progress=None, should_stop=None) -> SyncResult:
    """Open two videos, check their frame rates and estimate the offset from the first
    ``seconds`` (plus ``max_lag`` frames of camera 2)."""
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
