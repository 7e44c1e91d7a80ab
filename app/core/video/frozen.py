"""A camera that froze: the same image again for some frames, with new time stamps.

A frozen camera (a driver that hands out its last image again, a capture card
that repeats a frame) keeps writing frames whose time stamps go on, so from
there its frame numbers no longer count time.  Two frames of a real camera are
never the same image - sensor noise alone changes them - so an image equal to
the previous one is a repeat.  :func:`repeated_images` finds the runs cheaply:
each frame is reduced to a small signature (area-averaged to at most
:data:`SIGNATURE_WIDTH` px wide) and compared with the previous frame's.
:func:`repeat_runs` groups repeated frames into runs and :func:`repeat_text`
says one in words; the probe (``armcap probe``) and the pipeline's refusal of a
frozen camera (:func:`app.core.pipeline.preflight.check_frozen_cameras`, which
finds the repeats in the tracked markers) use the same runs and the same words.

Frame numbers are the video's own, 0-based.
"""
from __future__ import annotations

import cv2
import numpy as np

from app.core.errors import VideoError

#: px: the widest signature a frame is reduced to (area average)
SIGNATURE_WIDTH = 80
#: grey levels: mean absolute difference of two signatures at or below which the images are the same
#: (the noise of a real camera leaves ~0.3 and more even after the averaging; a repeat leaves 0)
SAME_IMAGE_GREY = 0.05


def signature(img) -> np.ndarray:
    """A frame's small signature: grey, area-averaged to at most :data:`SIGNATURE_WIDTH` px wide, float32."""
    a = np.asarray(img)
    if a.ndim == 3:
        a = cv2.cvtColor(a, cv2.COLOR_BGR2GRAY)
    h, w = a.shape[:2]
    k = max(1, int(np.ceil(w / SIGNATURE_WIDTH)))
    if k > 1:
        a = cv2.resize(a, (max(1, w // k), max(1, h // k)), interpolation=cv2.INTER_AREA)
    return a.astype(np.float32)


def same_image(sig_a, sig_b) -> bool:
    """Two signatures of one image (a repeat), not two exposures."""
    return sig_a.shape == sig_b.shape and float(np.mean(np.abs(sig_a - sig_b))) <= SAME_IMAGE_GREY


def repeat_runs(repeated, frames=None) -> list[tuple[int, int]]:
    """``(first, last)`` frame numbers of each run of consecutive repeated frames; ``repeated[j]``: frame
    ``frames[j]`` (default ``j``) shows the image of the frame before it (``frames[j - 1]``)."""
    rep = [bool(x) for x in repeated]
    fr = list(range(len(rep))) if frames is None else [int(f) for f in frames]
    runs, start = [], None
    for j, r in enumerate(rep):
        if r and start is None:
            start = j
        if start is not None and (not r or j == len(rep) - 1):
            end = j if r else j - 1
            runs.append((fr[start], fr[end]))
            start = None
    return runs


def repeat_text(first: int, last: int) -> str:
    """A run in words: ``frame(s) 24-26 repeat frame 23's image``."""
    return f"frame(s) {first}-{last} repeat frame {first - 1}'s image"


def repeated_images(src, should_stop=None) -> tuple[list[dict], list[int]]:
    """Decode every frame of the source ``src`` in order: ``(runs, undecodable)``, the runs of frames
    whose image repeats the previous frame's (``{"first", "last", "frames", "repeats_frame", "text"}``)
    and the frame numbers that could not be decoded (a frame after one is compared with nothing)."""
    repeated, bad, prev = [], [], None
    for i in range(src.n_frames):
        if should_stop is not None and should_stop():
            break
        try:
            sig = signature(src.frame(i))
        except VideoError:
            bad.append(i)
            repeated.append(False)
            prev = None
            continue
        repeated.append(prev is not None and same_image(prev, sig))
        prev = sig
    runs = [{"first": a, "last": b, "frames": b - a + 1, "repeats_frame": a - 1, "text": repeat_text(a, b)}
            for a, b in repeat_runs(repeated)]
    return runs, bad


__all__ = ["SIGNATURE_WIDTH", "SAME_IMAGE_GREY", "signature", "same_image", "repeat_runs", "repeat_text",
           "repeated_images"]
