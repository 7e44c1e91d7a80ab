"""The live checks an operator watches before and while recording, per camera and frame.

* the blob count against the marker set (``camera 2: 6 of 7 — a marker hidden?``), with the
  detection threshold adjustable live (:func:`app.core.detect.blobs.detect`);
* the reference marker against its place at calibration: the blob nearest the reference position
  (:func:`app.core.detect.blobs.reference_shift`) — the camera was bumped when it moved more than
  :data:`BUMP_PX`; without a reference position the check says that a bump is not checked (the
  whole view against the calibration image cannot tell: the calibration frame is gone and the
  subject is in view, and a phase correlation then reports shifts the camera never made);
* a motion level (the mean grey change between preview frames, 0..1) for the sync hand jerk;
* disk time left at the rate being written.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from app.core.detect.blobs import detect, reference_shift
from app.core.detect.settings import DetectSettings

#: a reference marker moved more than this many pixels: the camera was bumped
BUMP_PX = 2.0
#: the motion level that counts as the hand jerk's motion
MOTION_HIGH = 0.35


def blob_count_line(camera: int, found: int, expected: int) -> tuple[str, bool]:
    """The blob count in words and whether it is what the marker set wants."""
    if found == expected:
        return f"camera {camera}: {found} of {expected} markers", True
    if found < expected:
        what = "a marker hidden?" if expected - found == 1 else f"{expected - found} markers hidden?"
        return f"camera {camera}: {found} of {expected} — {what}", False
    return f"camera {camera}: {found} of {expected} — a reflection or another light in view?", False


def locate_reference(image: np.ndarray, near_uv, settings: DetectSettings | None = None) -> tuple[float, float] | None:
    """The reference marker's centre ``(u, v)`` px in ``image``: the blob nearest ``near_uv`` within
    ``settings.reference_radius`` (the operator's rough click, or its place at calibration), or None."""
    s = settings or DetectSettings()
    near = (float(near_uv[0]), float(near_uv[1]))
    du, dv = reference_shift(image, DetectSettings(**{**s.__dict__, "reference_uv": near}))
    if not math.isfinite(du):
        return None
    return near[0] + du, near[1] + dv


class MotionMeter:
    """The motion between successive preview frames: the mean absolute grey change of 8× smaller
    frames × ``scale`` / 255 (at most 1: bright markers of a hand moving fast through a dark view read
    near 1); :attr:`peak` since the last reset."""

    def __init__(self, scale: float = 50.0):
        self.scale = float(scale)
        self._last: np.ndarray | None = None
        self.level = 0.0
        self.peak = 0.0

    def update(self, image: np.ndarray) -> float:
        small = cv2.resize(np.asarray(image), None, fx=0.125, fy=0.125, interpolation=cv2.INTER_AREA).astype(np.float32)
        if self._last is not None and self._last.shape == small.shape:
            self.level = float(min(1.0, self.scale * np.mean(np.abs(small - self._last)) / 255.0))
            self.peak = max(self.peak, self.level)
        self._last = small
        return self.level

    def reset(self) -> None:
        self.peak = 0.0


@dataclass
class CameraCheck:
    """One preview frame's checks: the blobs (u, v px), the count line, the reference line."""
    camera: int
    uv: np.ndarray
    count_line: str
    count_ok: bool
    reference_line: str | None = None
    reference_ok: bool = True
    shift_px: tuple[float, float] | None = None
    motion: float = 0.0
    lines: list = field(default_factory=list)


class LiveChecker:
    """The checks of one camera.  ``expected``: the marker set's number of markers; ``settings``:
    detection settings (the threshold can be changed any time with :meth:`set_threshold`);
    ``reference_uv``: the reference marker's position at calibration (px) or None (then
    :attr:`no_reference` says why a bump is not checked, or nothing when None)."""

    def __init__(self, camera: int, expected: int, settings: DetectSettings | None = None,
                 reference_uv=None, no_reference: str | None = None):
        self.camera, self.expected = int(camera), int(expected)
        self.settings = settings or DetectSettings()
        self.reference_uv = None if reference_uv is None else (float(reference_uv[0]), float(reference_uv[1]))
        self.no_reference = no_reference
        self.motion = MotionMeter()

    def set_threshold(self, threshold: int) -> None:
        s = self.settings
        self.settings = DetectSettings(**{**s.__dict__, "threshold": int(threshold)})

    def check(self, image: np.ndarray) -> CameraCheck:
        det = detect(image, self.settings)
        uv = det.as_uv()
        if self.reference_uv is not None:              # the reference marker is not a body marker
            keep = np.hypot(uv[:, 0] - self.reference_uv[0], uv[:, 1] - self.reference_uv[1]) > \
                self.settings.reference_radius
            body = uv[keep]
        else:
            body = uv
        line, ok = blob_count_line(self.camera, len(body), self.expected)
        out = CameraCheck(self.camera, uv, line, ok, motion=self.motion.update(image))
        if self.reference_uv is not None:
            s = DetectSettings(**{**self.settings.__dict__, "reference_uv": self.reference_uv})
            du, dv = reference_shift(image, s)
            if not math.isfinite(du):
                out.reference_line = (f"camera {self.camera}: the reference marker is not within "
                                      f"{s.reference_radius:g} px of its place at calibration — bumped or covered?")
                out.reference_ok = False
            else:
                d = math.hypot(du, dv)
                out.shift_px = (du, dv)
                out.reference_ok = d <= BUMP_PX
                out.reference_line = (f"camera {self.camera}: reference marker {d:.1f} px from its place at "
                                      f"calibration" + ("" if out.reference_ok else " — the camera was bumped? recalibrate"))
        elif self.no_reference:
            out.reference_line = f"camera {self.camera}: {self.no_reference}"
        out.lines = [out.count_line] + ([out.reference_line] if out.reference_line else [])
        return out


def disk_line(free_bytes: int, bytes_per_s: float) -> tuple[str, float]:
    """``("disk: 74.1 GB free, 5 h 12 min at this rate", seconds left)`` (inf when nothing is written)."""
    gb = free_bytes / 1e9
    if bytes_per_s <= 0:
        return f"disk: {gb:.1f} GB free", math.inf
    left = free_bytes / bytes_per_s
    h, m = int(left // 3600), int(left % 3600 // 60)
    when = f"{h} h {m:02d} min" if h else (f"{m} min" if m else f"{int(left)} s")
    return f"disk: {gb:.1f} GB free, {when} at this rate ({bytes_per_s / 1e6:.1f} MB/s)", left
