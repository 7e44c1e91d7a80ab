"""A video file (or frames in memory) played as a live camera, in real time on its own clock.

Frame ``i`` of the file is due at ``start + i / fps`` (plus an optional jitter) on the host's
monotonic clock; the reading thread sleeps until then, so a slow reader makes the camera drop frames
as a real camera would (it never queues them).  ``drop``: frame numbers of the file the camera
drops (they are never delivered: a gap in its time stamps, as a camera's own drop leaves one);
``drop_rate`` with ``seed`` drops frames at random instead.  The device time stamp is the frame's
time on the simulated camera's clock, ``i / fps`` plus its jitter.  Like a camera's driver it holds
``buffer_frames`` frames: a frame is dropped only when the reader is that far behind.
"""
from __future__ import annotations

import os
import time

import numpy as np

from app.core.capture.camera_source import CameraSource
from app.core.capture.errors import CaptureError
from app.core.capture.frames import CameraInfo, CapturedFrame
from app.core.errors import ArmcapError


class SimulatedCamera(CameraSource):
    """``path``: a video file, or ``frames``: a sequence of grey frames (with ``fps``).
    ``loop``: play again from the start at the end (a camera that never ends)."""

    def __init__(self, path=None, *, frames=None, fps: float | None = None, drop=(), drop_rate: float = 0.0,
                 jitter_s: float = 0.0, seed: int = 0, loop: bool = False, name: str | None = None,
                 buffer_frames: int = 4):
        super().__init__()
        if (path is None) == (frames is None):
            raise ValueError("give a video path or frames")
        self.path, self._frames, self._fps = path, frames, fps
        self.drop = {int(i) for i in drop}
        self.drop_rate, self.jitter_s, self.loop = float(drop_rate), float(jitter_s), bool(loop)
        self.buffer_frames = int(buffer_frames)
        self._rng = np.random.default_rng(seed)
        self._name = name or (os.fspath(path) if path is not None else "frames")
        self._src = None
        self._i = 0
        self._delivered = 0
        self._t0: float | None = None
        self.late_dropped = 0        # frames dropped because the reader was more than the buffer behind

    def open(self) -> CameraInfo:
        if self.path is not None:
            from app.core.video.source import open_video
            if not os.path.isfile(self.path):
                raise CaptureError(f"{self.path}: no such video file to simulate a camera with; check the path")
            try:
                self._src = open_video(self.path)
            except ArmcapError as err:
                raise CaptureError(f"{self.path}: cannot be played as a camera: {err}") from None
            n, fps = len(self._src), float(self._fps or self._src.fps)
            w, h = int(self._src.width), int(self._src.height)
        else:
            if not self._fps:
                raise ValueError("frames need an fps")
            n, fps = len(self._frames), float(self._fps)
            h, w = np.asarray(self._frames[0]).shape[:2]
        if n == 0 or not fps > 0:
            raise CaptureError(f"{self._name}: no frames (or no frame rate) to play as a camera")
        self.n_frames = n
        self.info = CameraInfo(name=self._name, kind="simulated", width=int(w), height=int(h), fps=fps,
                               backend="simulated", asked={"fps": fps})
        return self.info

    def _image(self, i: int) -> np.ndarray:
        if self._src is not None:
            return np.ascontiguousarray(self._src.frame(i))
        return np.ascontiguousarray(self._frames[i], dtype=np.uint8)

    def read(self) -> CapturedFrame | None:
        fps = self.info.fps
        if self._t0 is None:
            self._t0 = time.monotonic()
        while True:
            i = self._i
            if i >= self.n_frames * (1 if not self.loop else 1 << 62):
                return None
            self._i += 1
            due_s = i / fps + (self._rng.uniform(-self.jitter_s, self.jitter_s) if self.jitter_s else 0.0)
            dropped = i in self.drop or (self.drop_rate and self._rng.random() < self.drop_rate)
            late = time.monotonic() - (self._t0 + due_s)
            if not dropped and late > self.buffer_frames / fps:  # the reader fell behind the driver's buffers
                dropped = True                                    # gone, as on a camera
                self.late_dropped += 1
            if dropped:
                continue
            img = self._image(i % self.n_frames)
            wait = self._t0 + due_s - time.monotonic()
            if wait > 0:
                if self._stop.wait(wait):
                    return None
            f = CapturedFrame(img, self._delivered, time.monotonic(), due_s)
            self._delivered += 1
            return f

    def close(self) -> None:
        if self._src is not None:
            self._src.close()
            self._src = None
