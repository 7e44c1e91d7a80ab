"""One camera's video file, written frame by frame as the frames arrive.

``ffv1``: FFV1 (lossless, grey) in Matroska, each frame a cluster of its own flushed to the file,
so that a recording killed mid-take plays up to its last whole cluster (the frame being written
at the kill may be lost).  ``mjpg``: JPEG frames (quality :data:`JPEG_QUALITY`, libjpeg through
OpenCV) in AVI, each written through at once; a killed AVI lacks its index, which FFmpeg rebuilds
on reading.  Presentation times are in frames (1/fps), so a camera's dropped frames are a gap.
The file is opened with ``open_file(path, "wb")`` (a test passes one that fills up).
"""
from __future__ import annotations

import fractions

import av
import cv2
import numpy as np

from app.core.capture.errors import CaptureError

CODECS = {"ffv1": ".mkv", "mjpg": ".avi"}
#: JPEG quality of the MJPG codec (0-100): 95 keeps a marker's centroid within a few hundredths of a pixel
JPEG_QUALITY = 95


class VideoFile:
    """``write(image, pts)`` appends a grey frame; ``close()`` finishes the file.  Raises OSError when
    the file system refuses a write (a full disk)."""

    def __init__(self, path, codec: str, fps: float, width: int, height: int, open_file=open):
        if codec not in CODECS:
            raise CaptureError(f"codec '{codec}': choose one of {', '.join(CODECS)}")
        self.path, self.codec = path, codec
        self.bytes_written = 0
        self.frames = 0
        self._raw = open_file(path, "wb")
        self._file = _Counting(self._raw, self)
        rate = fractions.Fraction(float(fps)).limit_denominator(100000)
        self._tb = 1 / rate
        if codec == "ffv1":
            self._out = av.open(self._file, "w", format="matroska",
                                container_options={"flush_packets": "1", "cluster_time_limit": "0",
                                                   "cluster_size_limit": "1"})
            self._stream = self._out.add_stream("ffv1", rate=rate, options={"level": "3", "g": "1", "slices": "4",
                                                                            "threads": "1"})
            self._stream.pix_fmt = "gray"
        else:
            self._out = av.open(self._file, "w", format="avi", container_options={"flush_packets": "1"})
            self._stream = self._out.add_stream("mjpeg", rate=rate)
            self._stream.pix_fmt = "yuvj420p"
        self._stream.width, self._stream.height = int(width), int(height)
        self._stream.codec_context.time_base = self._tb

    def write(self, image: np.ndarray, pts: int) -> None:
        if self.codec == "ffv1":
            frame = av.VideoFrame.from_ndarray(image, format="gray")
            frame.pts, frame.time_base = int(pts), self._tb
            for packet in self._stream.encode(frame):
                self._out.mux(packet)
        else:
            ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
            if not ok:
                raise CaptureError(f"{self.path}: the JPEG encoder refused a frame")
            packet = av.Packet(buf.tobytes())
            packet.pts = packet.dts = int(pts)
            packet.time_base = self._tb
            packet.stream = self._stream
            packet.is_keyframe = True
            self._out.mux(packet)
        self.frames += 1

    def close(self, failed: bool = False) -> None:
        """Finish the file (the encoder's last packets, the index); after a failed write only close it."""
        try:
            if not failed:
                if self.codec == "ffv1":
                    for packet in self._stream.encode():
                        self._out.mux(packet)
                self._out.close()
        finally:
            try:
                self._raw.close()
            except OSError:
                pass


class _Counting:
    """The file object PyAV writes through: counts the bytes (the write rate, the disk check)."""

    def __init__(self, f, owner: VideoFile):
        self._f, self._owner = f, owner

    def write(self, b) -> int:
        n = self._f.write(b)
        self._f.flush()                       # through to the OS at once: a killed recording keeps it
        self._owner.bytes_written += len(b)
        return len(b) if n is None else n

    def seek(self, *a):
        return self._f.seek(*a)

    def tell(self):
        return self._f.tell()

    def flush(self):
        return self._f.flush()

    def seekable(self):
        return True

    def read(self, *a):  # pragma: no cover - the muxers only write
        return b""
