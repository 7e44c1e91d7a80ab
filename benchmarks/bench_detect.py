"""Marker-detection timing on a rendered 640 x 480 frame with 8 markers.

Run:  python benchmarks/bench_detect.py [--repeat N]

Prints the time per frame of the modern method over the full frame and in
windows around predicted positions (what the tracker asks for), and of the
thesis method (and, last, the modern method and the tracking loop with the
threshold above the local background, ``background="local"``: the white
top-hat of the frame comes first), each also as a multiple of a floor measured in the same run:
copying the frame and thresholding it (the least any detector must do).
Times are the best of several batches, so other load on the machine
inflates them less.
"""
from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from app.core.detect.blobs import detect_modern, detect_thesis
from app.core.detect.settings import DetectSettings
from app.core.detect.windows import detect_windows_fast


def render(centres, radii, shape=(480, 640), seed=0):
    """Gaussian-shaded spheres (8 x 8 supersampled), blur 0.8 px, noise sigma 2 grey levels."""
    rng = np.random.default_rng(seed)
    img = np.full(shape, 15.0)
    off = (np.arange(8) + 0.5) / 8 - 0.5
    for (cu, cv), R in zip(centres, radii):
        r0, r1 = int(cv - R - 2), int(cv + R + 3)
        c0, c1 = int(cu - R - 2), int(cu + R + 3)
        yy = (np.arange(r0, r1)[:, None] + off).ravel()
        xx = (np.arange(c0, c1)[:, None] + off).ravel()
        d2 = (yy[:, None] - cv) ** 2 + (xx[None, :] - cu) ** 2
        val = np.where(d2 <= R * R, 220 * np.exp(-0.5 * d2 / (0.9 * R) ** 2), 0.0)
        img[r0:r1, c0:c1] += val.reshape(r1 - r0, 8, c1 - c0, 8).mean(axis=(1, 3))
    img = cv2.GaussianBlur(img, (0, 0), 0.8) + rng.normal(0, 2.0, shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def best_time(fn, repeat: int, batches: int = 5) -> float:
    """Best mean seconds per call over ``batches`` batches of ``repeat`` calls."""
    fn()
    best = float("inf")
    for _ in range(batches):
        t0 = time.perf_counter()
        for _ in range(repeat):
            fn()
        best = min(best, (time.perf_counter() - t0) / repeat)
    return best


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=100, help="calls per timing batch")
    args = ap.parse_args(argv)

    rng = np.random.default_rng(1)
    centres = np.column_stack([rng.uniform(40, 600, 8), rng.uniform(40, 440, 8)])
    radii = rng.uniform(4, 8, 8)
    img = render(centres, radii)
    predictions = centres + rng.normal(0, 3, centres.shape)     # tracker's predictions, ~3 px off
    modern = DetectSettings()
    thesis = DetectSettings(method="thesis", window=32)
    local = DetectSettings(background="local", threshold=100, max_area=400)
    assert len(detect_modern(img, modern)) == 8
    assert len(detect_modern(img, modern, predictions)) == 8
    assert len(detect_windows_fast(img, modern, predictions, 46)[0]) == 8
    assert len(detect_modern(img, local)) == 8 and len(detect_windows_fast(img, local, predictions, 46)[0]) == 8

    n = args.repeat
    t_copy = best_time(lambda: img.copy(), n * 10)
    t_thr = best_time(lambda: cv2.threshold(img, 127, 255, cv2.THRESH_BINARY), n * 10)
    floor = t_copy + t_thr
    rows = [
        ("copy frame", t_copy),
        ("threshold frame", t_thr),
        ("floor = copy + threshold", floor),
        ("modern, full frame", best_time(lambda: detect_modern(img, modern), n)),
        ("modern, 8 windows of 24 px", best_time(lambda: detect_modern(img, modern, predictions), n)),
        ("thesis, full frame (k=5, 32 px windows)", best_time(lambda: detect_thesis(img, thesis), n)),
        ("tracking loop: 8 windows of 46 px (compiled)",
         best_time(lambda: detect_windows_fast(img, modern, predictions, 46), n * 10)),
        ("modern, full frame, local background", best_time(lambda: detect_modern(img, local), n)),
        ("tracking loop, local background", best_time(lambda: detect_windows_fast(img, local, predictions, 46), n)),
    ]
    print(f"640 x 480 frame, 8 markers, best of 5 batches of {n} calls")
    print(f"{'':46s} {'ms/frame':>9s} {'x floor':>8s}")
    for name, t in rows:
        print(f"{name:46s} {t * 1e3:9.3f} {t / floor:8.1f}")
    full, win, fast = rows[3][1], rows[4][1], rows[6][1]
    print(f"windowed is {full / win:.1f}x cheaper than the full-frame pass; the tracking loop's "
          f"{full / fast:.1f}x")


if __name__ == "__main__":
    main()
