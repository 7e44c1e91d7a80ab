"""Speed of frame-exact video reading (app.core.video.source), against bare PyAV decoding.

Generates a 640×480 H.264 clip (2 B-frames, 250-frame GOP) and an MJPG clip
in a temporary folder, then prints for each:

* sequential decode fps through ``VideoSource.frame(i)`` and the floor: bare
  ``container.decode()`` with no index, grey conversion or cache (ratio < 1
  is our overhead);
* random-seek latency p50/p95 in ms (50 seeks, fixed seed), also as a
  multiple of one sequentially decoded frame;
* +1 step latency after a jump (the decoder goes on, no seek), -1 step back
  to a frame already seen (from the cache) and -1 past the frame jumped to
  (cached if the jump decoded it on the way from the keyframe, else a seek).

Run:  python benchmarks/bench_video.py [--frames 300]
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import av
import numpy as np

from app.core.video.source import open_video
from app.core.video.writer import write_video


def scene(n: int, width: int = 640, height: int = 480, seed: int = 1):
    """Moving texture with sensor-like noise: ``n`` grey ``(height, width)`` uint8 frames."""
    rng = np.random.default_rng(seed)
    y = np.arange(height)[:, None]
    x = np.arange(width)[None, :]
    for i in range(n):
        img = 110 + 50 * np.sin((x + 4 * i) / 31.0) * np.cos((y - 3 * i) / 23.0)
        cx, cy = (width // 2 + 200 * np.cos(i / 20.0)), (height // 2 + 150 * np.sin(i / 15.0))
        img[(x - cx) ** 2 + (y - cy) ** 2 < 30 ** 2] = 230
        img += rng.normal(0, 4, (height, width))
        yield np.clip(img, 0, 255).astype(np.uint8)


def bare_decode_fps(path: Path) -> float:
    with av.open(str(path)) as c:
        t = time.perf_counter()
        n = sum(1 for _ in c.decode(video=0))
        return n / (time.perf_counter() - t)


def bench(path: Path, n: int) -> dict:
    r = {"floor_fps": max(bare_decode_fps(path) for _ in range(2)), "seq_fps": 0.0}
    for _ in range(2):  # best of two, like the floor
        with open_video(path) as src:  # fresh: cold cache
            assert len(src) == n, (len(src), n)
            t = time.perf_counter()
            for i in range(n):
                src.frame(i)
            r["seq_fps"] = max(r["seq_fps"], n / (time.perf_counter() - t))
    rng = np.random.default_rng(42)
    seeks, plus, minus, past = [], [], [], []
    with open_video(path) as src:
        for i in rng.integers(1, n - 1, 50).tolist():
            t0 = time.perf_counter()
            src.frame(i)
            t1 = time.perf_counter()
            src.frame(i + 1)
            t2 = time.perf_counter()
            src.frame(i)  # back by one: from the cache
            t3 = time.perf_counter()
            src.frame(i - 1)  # and one further back than the jump went
            t4 = time.perf_counter()
            seeks.append(t1 - t0)
            plus.append(t2 - t1)
            minus.append(t3 - t2)
            past.append(t4 - t3)
    ms = lambda v, q: 1000 * float(np.percentile(v, q))  # noqa: E731
    r.update(seek_p50=ms(seeks, 50), seek_p95=ms(seeks, 95), plus_p50=ms(plus, 50), minus_p50=ms(minus, 50),
             past_p50=ms(past, 50), past_p95=ms(past, 95))
    return r


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=300)
    args = ap.parse_args()
    n = args.frames
    with tempfile.TemporaryDirectory() as d:
        clips = {"H.264 640x480 (bf=2, g=250)": (Path(d) / "clip.mp4", "h264"),
                 "MJPG 640x480": (Path(d) / "clip.avi", "mjpeg")}
        for name, (path, codec) in clips.items():
            t = time.perf_counter()
            write_video(path, scene(n), 25, codec)
            print(f"\n{name}: {n} frames, {path.stat().st_size / 1e6:.1f} MB, written in {time.perf_counter() - t:.1f} s")
            r = bench(path, n)
            frame_ms = 1000 / r["floor_fps"]
            print(f"  sequential decode  {r['seq_fps']:7.0f} fps   floor (bare PyAV decode) {r['floor_fps']:7.0f} fps"
                  f"   ratio {r['seq_fps'] / r['floor_fps']:.2f}")
            print(f"  random seek        p50 {r['seek_p50']:6.2f} ms   p95 {r['seek_p95']:6.2f} ms"
                  f"   = {r['seek_p50'] / frame_ms:.1f} / {r['seek_p95'] / frame_ms:.1f} frame decodes")
            print(f"  step +1 p50 {r['plus_p50']:6.3f} ms   step -1 (seen) p50 {r['minus_p50']:6.3f} ms"
                  f"   step -1 past the jump p50 {r['past_p50']:6.3f} ms  p95 {r['past_p95']:6.3f} ms")


if __name__ == "__main__":
    main()
