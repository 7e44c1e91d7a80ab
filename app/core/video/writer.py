"""Writing grey or colour frames to a video file (MJPG in AVI, H.264 in MP4),
atomically, with optional presentation timestamps (for simulated drops)."""
from __future__ import annotations

import fractions

import av
import numpy as np

from app.core.errors import VideoError
from app.core.files.atomic import atomic_target

#: ``write_video`` codecs: encoder name, pixel format, default options.
WRITE_CODECS = {
    "mjpeg": ("mjpeg", "yuvj420p", {}),
    "h264": ("libx264", "yuv420p", {"bf": "2", "g": "250", "crf": "18", "preset": "veryfast"}),
}


def write_video(path, frames, fps: float, codec: str = "mjpeg", pts=None, time_base=None, options=None) -> int:
    """Encode grey ``(H, W)`` uint8 frames (or BGR ``(H, W, 3)``); return how many were written.

    ``codec``: ``"mjpeg"`` (intra-only, yuvj420p; for ``.avi``) or ``"h264"``
    (libx264 with 2 B-frames and a 250-frame GOP, yuv420p; for ``.mp4``).
    ``pts``: optional strictly increasing timestamps in ``time_base`` ticks
    (default ``1/fps``), e.g. with gaps to simulate dropped frames.
    ``options`` override the encoder options.  Written atomically.
    """
    if codec not in WRITE_CODECS:
        raise VideoError(f"{path}: unknown codec {codec!r}; choose one of {', '.join(WRITE_CODECS)}")
    encoder, pix_fmt, opts = WRITE_CODECS[codec]
    if encoder not in av.codecs_available:
        raise VideoError(f"{path}: this PyAV/FFmpeg build has no {encoder!r} encoder (needed for {codec})")
    rate = fractions.Fraction(fps).limit_denominator(100000)
    tb = fractions.Fraction(time_base) if time_base is not None else 1 / rate
    frames, pts = iter(frames), (iter(pts) if pts is not None else None)
    n = 0
    with atomic_target(path) as tmp, av.open(str(tmp), "w") as out:
        stream = out.add_stream(encoder, rate=rate, options={**opts, **(options or {})})
        stream.pix_fmt = pix_fmt
        stream.codec_context.time_base = tb
        for img in frames:
            img = np.ascontiguousarray(img, dtype=np.uint8)
            if n == 0:
                stream.height, stream.width = img.shape[:2]
                if pix_fmt.endswith("420p") and (img.shape[0] % 2 or img.shape[1] % 2):
                    raise VideoError(f"{path}: {codec} needs an even width and height, got {img.shape[1]}x{img.shape[0]}")
            frame = av.VideoFrame.from_ndarray(img, format="gray" if img.ndim == 2 else "bgr24")
            frame.pts = n if pts is None else int(next(pts))
            frame.time_base = tb
            for packet in stream.encode(frame):
                out.mux(packet)
            n += 1
        if n == 0:
            raise VideoError(f"{path}: no frames to write")
        for packet in stream.encode():
            out.mux(packet)
    return n
