"""Recording a take: each camera written by a thread of its own, both started together.

A camera's frames are queued as they arrive (the camera's reading thread never waits) and written by
its writer thread: the video frame (:class:`app.core.capture.video_file.VideoFile`) and its row of the
time-stamp side file (:class:`app.core.capture.timestamps.TimestampFile`).  Counted live: frames
written, frames the camera dropped (gaps in its time stamps, at their frame numbers) and frames armcap
itself dropped (the queue full: the writer did not keep up), bytes written.  A write the file system
refuses (a full disk) stops the whole recording: what was written is kept and playable, and
:attr:`Recorder.error` says why.  ``stop()`` writes the files whole.
"""
from __future__ import annotations

import os
import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from app.core.capture.camera_source import CameraSource
from app.core.capture.errors import CaptureError
from app.core.capture.frames import CapturedFrame
from app.core.capture.timestamps import FrameClock, TimestampFile
from app.core.capture.video_file import CODECS, VideoFile

#: seconds of frames a camera's queue holds before armcap drops one
QUEUE_SECONDS = 2.0


@dataclass
class CameraStats:
    """Live counts of one camera's recording."""
    frames: int = 0
    bytes: int = 0
    camera_dropped: list = field(default_factory=list)     # {"after_frame", "missing"} (recorded frame numbers)
    armcap_dropped: int = 0
    write_s: float = 0.0                                   # seconds spent writing (encode + file)

    @property
    def n_camera_dropped(self) -> int:
        return sum(d["missing"] for d in self.camera_dropped)


class CameraRecorder:
    """One camera's writer thread: ``put(frame)`` from the camera's thread, ``finish()`` at the end."""

    def __init__(self, camera: int, source: CameraSource, folder: Path, codec: str, t0: float,
                 on_error, open_file=open):
        info = source.info
        self.camera, self.source, self.codec = camera, source, codec
        self.video_path = Path(folder) / f"camera{camera}{CODECS[codec]}"
        self.timestamps_path = Path(folder) / f"camera{camera}_timestamps.csv"
        self.t0 = t0
        self.stats = CameraStats()
        self.clock = FrameClock(info.fps)
        self.error: str | None = None
        self._on_error = on_error
        self._q: queue.Queue = queue.Queue(maxsize=max(8, int(QUEUE_SECONDS * info.fps)))
        self._accepting = True
        self._video = VideoFile(self.video_path, codec, info.fps, info.width, info.height, open_file=open_file)
        clock_name = "the simulated camera's clock" if info.kind == "simulated" else f"{info.backend} buffer time"
        self._ts = TimestampFile(self.timestamps_path, camera, info.describe(), clock_name, open_file=open_file)
        self._thread = threading.Thread(target=self._run, name=f"writer camera {camera}", daemon=True)
        self._thread.start()

    def put(self, frame: CapturedFrame) -> None:
        if not self._accepting or frame.host_s < self.t0:
            return
        try:
            self._q.put_nowait(frame)
        except queue.Full:
            self.stats.armcap_dropped += 1

    def _run(self) -> None:
        failed = False
        while True:
            f = self._q.get()
            if f is None:
                break
            if failed:
                continue
            t = f.device_s if f.device_s is not None else f.host_s
            try:
                w0 = time.perf_counter()
                pts, missing = self.clock.next(t)
                self._video.write(f.image, pts)
                self._ts.row(self.stats.frames, pts, f.host_s - self.t0, f.device_s, missing)
                self.stats.write_s += time.perf_counter() - w0
                self.stats.frames += 1
                self.stats.bytes = self._video.bytes_written
                self.stats.camera_dropped = list(self.clock.dropped)
            except OSError as err:
                failed = True
                self._accepting = False
                where = err.filename or self.video_path
                self.error = (f"camera {self.camera}: {where}: {err.strerror or err} after {self.stats.frames} "
                              "frames; recording stopped, the frames written are kept")
                self._on_error(self.error)
        try:
            self._video.close(failed=failed)
        except OSError as err:
            if self.error is None:
                self.error = f"camera {self.camera}: {self.video_path}: {err.strerror or err} while finishing the file"
                self._on_error(self.error)
        self._ts.close()

    def finish(self) -> None:
        """Stop taking frames, write what is queued, close the files."""
        self._accepting = False
        self._q.put(None)
        self._thread.join()


class Recorder:
    """Both (all) cameras recorded into ``folder`` (created): ``camera<N>.mkv|avi`` and
    ``camera<N>_timestamps.csv``.  The sources must be open; they are started here when not yet
    running (a preview may already run them), and every camera's frames from one common instant
    on are recorded, so the host time stamps of the two files share one zero."""

    def __init__(self, sources: list[CameraSource], folder, codec: str = "ffv1", open_file=open):
        if codec not in CODECS:
            raise CaptureError(f"--codec {codec}: choose one of {', '.join(CODECS)}")
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.sources, self.codec = list(sources), codec
        self.error: str | None = None
        self.stopped = threading.Event()
        self.t0 = time.monotonic()
        self.started_wall = time.time()
        self.cameras = [CameraRecorder(c + 1, s, self.folder, codec, self.t0, self._failed, open_file=open_file)
                        for c, s in enumerate(self.sources)]
        for s, cam in zip(self.sources, self.cameras):
            if getattr(s, "_thread", None) is None:
                s.start(cam.put)
            else:
                s.set_deliver(cam.put)
        self.ended_s: float | None = None

    def _failed(self, message: str) -> None:
        if self.error is None:
            self.error = message
        self.stopped.set()
        for s in self.sources:
            s.set_deliver(None)

    @property
    def elapsed_s(self) -> float:
        return (self.ended_s if self.ended_s is not None else time.monotonic()) - self.t0

    def sources_ended(self) -> bool:
        """Every camera stopped giving frames (a simulated camera at its video's end, a camera unplugged)."""
        return all(s.ended.is_set() for s in self.sources)

    def stop(self) -> None:
        """Stop recording (the cameras keep running for the preview) and write the files whole."""
        if self.ended_s is None:
            self.ended_s = time.monotonic()
        for s in self.sources:
            s.set_deliver(None)
        for cam in self.cameras:
            cam.finish()
        self.stopped.set()
        for s in self.sources:
            if s.error and self.error is None:
                self.error = s.error

    def write_rate(self) -> float:
        """Bytes per second written so far, all cameras."""
        t = max(self.elapsed_s, 1e-6)
        return sum(c.stats.bytes for c in self.cameras) / t


def free_bytes(folder) -> int:
    """Bytes free on the disk of ``folder`` (for the disk check)."""
    st = os.statvfs(folder)
    return int(st.f_bavail * st.f_frsize)
