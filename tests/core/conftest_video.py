"""Test videos whose pixels carry their own frame number.

Frame ``i`` shows ``i`` as a 16-bit code of big black/white blocks (two rows
of eight 40×40-pixel blocks at the top, most significant bit first), robust to
JPEG and H.264 compression, plus the number drawn in digits for humans and a
moving background so that P- and B-frames have something to predict.
"""
from __future__ import annotations

import fractions
import struct
from pathlib import Path

import av
import cv2
import numpy as np

BLOCK = 40  # pixels per code block (side)
BITS = 16


def stamped_frame(i: int, width: int = 320, height: int = 240) -> np.ndarray:
    """Grey ``(height, width)`` uint8 frame carrying the number ``i`` (0 <= i < 2**16)."""
    assert width >= 8 * BLOCK and height >= 2 * BLOCK + 40
    wave = np.outer(np.cos((np.arange(height) - 2 * i) / 17.0), np.sin((np.arange(width) + 3 * i) / 23.0))
    img = (96 + 40 * wave).astype(np.uint8)
    cx, cy = (37 * i) % width, 2 * BLOCK + (11 * i) % (height - 2 * BLOCK)
    cv2.circle(img, (int(cx), int(cy)), 18, 200, -1)
    for b in range(BITS):
        r, c = divmod(b, 8)
        bit = (i >> (BITS - 1 - b)) & 1
        img[r * BLOCK:(r + 1) * BLOCK, c * BLOCK:(c + 1) * BLOCK] = 255 if bit else 0
    cv2.putText(img, str(i), (10, height - 12), cv2.FONT_HERSHEY_SIMPLEX, 1.2, 255, 3)
    return img


def read_stamp(img: np.ndarray) -> int:
    """The number carried by a frame made by :func:`stamped_frame`."""
    value = 0
    q = BLOCK // 4
    for b in range(BITS):
        r, c = divmod(b, 8)
        cell = img[r * BLOCK + q:(r + 1) * BLOCK - q, c * BLOCK + q:(c + 1) * BLOCK - q]
        value = (value << 1) | int(cell.mean() > 127)
    return value


def stamped_frames(n: int, width: int = 320, height: int = 240):
    return (stamped_frame(i, width, height) for i in range(n))


def mux_mjpeg(path: Path, n: int, pts=None, garbage_at=(), time_base=fractions.Fraction(1, 25)) -> Path:
    """MJPEG video muxed packet by packet: packet timestamps ``pts`` (ticks of
    ``time_base``, may repeat, e.g. in .mkv) and frames ``garbage_at`` replaced
    by bytes no decoder accepts."""
    pts = list(range(n)) if pts is None else list(pts)
    with av.open(str(path), "w") as out:
        s = out.add_stream("mjpeg", rate=25)
        s.width, s.height, s.pix_fmt = 320, 240, "yuvj420p"
        s.codec_context.time_base = time_base
        rng = np.random.default_rng(7)
        for i, img in enumerate(stamped_frames(n)):
            frame = av.VideoFrame.from_ndarray(img, format="gray")
            frame.pts, frame.time_base = i, time_base
            for p in s.encode(frame):
                if i in garbage_at:
                    p = av.Packet(b"\xff\xd8\xff\xdb" + rng.integers(0, 256, 900, dtype=np.uint8).tobytes())
                    p.stream = s
                p.pts = p.dts = pts[i]
                p.time_base = time_base
                out.mux(p)
        for p in s.encode():
            out.mux(p)
    return path


def patch_avi_frame_count(path: Path, count: int) -> None:
    """Make an AVI's headers lie: avih dwTotalFrames and strh dwLength := ``count``."""
    data = bytearray(path.read_bytes())
    i = data.index(b"avih")
    struct.pack_into("<I", data, i + 8 + 16, count)
    j = data.index(b"strh")
    struct.pack_into("<I", data, j + 8 + 32, count)
    path.write_bytes(bytes(data))
