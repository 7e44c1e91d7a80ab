"""Cameras that OpenCV's ``VideoCapture`` opens (V4L2 on Linux, DirectShow / Media Foundation on
Windows, AVFoundation on macOS), by index or device path, with the size, frame rate and exposure
asked for, and the values the camera really gives read back (those are shown and stored).

Frames are delivered grey (colour cameras: OpenCV's BGR → luma).  The device time stamp is
``CAP_PROP_POS_MSEC`` where the backend fills it (V4L2 gives the driver's buffer time).
"""
from __future__ import annotations

import glob
import os
import platform
import time

import cv2
import numpy as np

from app.core.capture.camera_source import CameraSource
from app.core.capture.errors import CaptureError
from app.core.capture.frames import CameraInfo, CapturedFrame

#: a frame rate the camera gives may differ this much (relative) from the one asked for
FPS_TOLERANCE = 0.01


def device_key(device) -> str:
    """A name that is the same for two spellings of one device (``0`` and ``/dev/video0``)."""
    if isinstance(device, int) or (isinstance(device, str) and device.isdigit()):
        return f"index {int(device)}" if platform.system() != "Linux" else os.path.realpath(f"/dev/video{int(device)}")
    return os.path.realpath(str(device))


def parse_device(text: str):
    """``"0"`` → 0 (an index), anything else stays a path."""
    return int(text) if str(text).isdigit() else str(text)


def _backend() -> int:
    return {"Linux": cv2.CAP_V4L2, "Windows": cv2.CAP_MSMF, "Darwin": cv2.CAP_AVFOUNDATION}.get(
        platform.system(), cv2.CAP_ANY)


def _open(device) -> cv2.VideoCapture:
    cap = cv2.VideoCapture(device, _backend())
    if not cap.isOpened():
        cap.release()
        cap = cv2.VideoCapture(device)
    return cap


class OpenCVCamera(CameraSource):
    """``device``: an index (0, 1 ...) or a device path (``/dev/video2``).  ``size`` ``(w, h)``,
    ``fps`` and ``exposure`` (the backend's units) are asked for when given; a camera that gives
    another size or rate than asked is refused by :meth:`open`, naming what it gives."""

    def __init__(self, device, size: tuple[int, int] | None = None, fps: float | None = None,
                 exposure: float | None = None):
        super().__init__()
        self.device, self.size, self.fps, self.exposure = device, size, fps, exposure
        self._cap: cv2.VideoCapture | None = None
        self._n = 0

    def open(self) -> CameraInfo:
        cap = _open(self.device)
        if not cap.isOpened():
            raise CaptureError(f"camera {self.device}: not there (no device opens at this "
                               f"{'index' if isinstance(self.device, int) else 'path'}); "
                               "'armcap capture --list' lists the cameras found")
        if self.size is not None:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, int(self.size[0]))
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, int(self.size[1]))
        if self.fps is not None:
            cap.set(cv2.CAP_PROP_FPS, float(self.fps))
        if self.exposure is not None:
            cap.set(cv2.CAP_PROP_EXPOSURE, float(self.exposure))
        ok, img = cap.read()                      # the values read back once a frame has come
        if not ok or img is None:
            cap.release()
            raise CaptureError(f"camera {self.device}: opens but gives no frame (in use by another program?); "
                               "close the other program or choose another camera")
        h, w = img.shape[:2]
        fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
        exp = cap.get(cv2.CAP_PROP_EXPOSURE)
        self._cap = cap
        self.info = CameraInfo(name=str(self.device), kind="opencv", width=int(w), height=int(h), fps=fps,
                               exposure=float(exp) if exp not in (None, -1) else None, backend=cap.getBackendName(),
                               asked={"size": list(self.size) if self.size else None, "fps": self.fps,
                                      "exposure": self.exposure})
        if self.size is not None and (w, h) != tuple(int(x) for x in self.size):
            cap.release()
            raise CaptureError(f"camera {self.device}: cannot give {self.size[0]}x{self.size[1]} "
                               f"(it gives {w}x{h} at {fps:g} frames/s); ask for {w}x{h} or leave --size out")
        if self.fps is not None and abs(fps - self.fps) > FPS_TOLERANCE * self.fps:
            cap.release()
            raise CaptureError(f"camera {self.device}: cannot give {self.fps:g} frames/s at {w}x{h} "
                               f"(it gives {fps:g}); ask for {fps:g} or leave --fps out")
        if not fps > 0:
            cap.release()
            raise CaptureError(f"camera {self.device}: does not say its frame rate; give --fps")
        return self.info

    def read(self) -> CapturedFrame | None:
        ok, img = self._cap.read()
        host = time.monotonic()
        if not ok or img is None:
            self.error = f"camera {self.device}: stopped giving frames (unplugged?)"
            return None
        ms = self._cap.get(cv2.CAP_PROP_POS_MSEC)
        grey = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        f = CapturedFrame(np.ascontiguousarray(grey), self._n, host, ms / 1000.0 if ms and ms > 0 else None)
        self._n += 1
        return f

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None


def list_cameras(max_index: int = 8) -> list[dict]:
    """The cameras found: ``{"device", "width", "height", "fps", "backend"}`` each (Linux: every
    ``/dev/video*`` that gives a frame; elsewhere the indices 0 .. ``max_index - 1``)."""
    if platform.system() == "Linux":
        candidates = sorted(glob.glob("/dev/video*"), key=lambda p: int("0" + "".join(c for c in p if c.isdigit())))
    else:
        candidates = list(range(max_index))
    found = []
    for dev in candidates:
        cap = _open(dev)
        try:
            if not cap.isOpened():
                continue
            ok, img = cap.read()
            if not ok or img is None:
                continue                          # a metadata node of a camera, not a camera
            found.append({"device": dev, "width": int(img.shape[1]), "height": int(img.shape[0]),
                          "fps": float(cap.get(cv2.CAP_PROP_FPS) or 0.0), "backend": cap.getBackendName()})
        finally:
            cap.release()
    return found
