"""The local background's top-hat is computed once per frame, however many windowed detections
the tracking loop makes in it, and gives the same detections as computed afresh."""
from __future__ import annotations

import numpy as np

from app.core.detect import blobs
from app.core.detect import settings as ds
from app.core.detect.windows import detect_windows_fast


def _frame(rng, centres):
    img = (rng.normal(90, 4, (300, 400)) + np.linspace(0, 60, 400)[None]).clip(0, 255)
    yy, xx = np.mgrid[:300, :400]
    for u, v in centres:
        img += 120 * np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * 2.0 ** 2))
    return img.clip(0, 255).astype(np.uint8)


def test_contrast_once_per_frame_and_the_same_detections(monkeypatch):
    rng = np.random.default_rng(4)
    centres = np.array([[60.3, 80.7], [200.2, 150.4], [330.8, 240.1]])
    s = ds.DetectSettings(threshold=40, min_area=5, max_area=200, background="local", background_px=23)
    calls = []
    real = ds.contrast_image

    def counted(img, settings):
        calls.append(id(img))
        return real(img, settings)

    monkeypatch.setattr(blobs, "contrast_image", counted)
    frames = [_frame(rng, centres + i) for i in range(3)]
    for img in frames:
        for size in (24, 40, 80):                          # the loop's windows, wider windows
            uv, _ = detect_windows_fast(img, s, centres + 1.0, size)
            assert len(uv) == 3
        full = blobs.detect(img, s).as_uv()                # the whole frame, for a lost marker
        assert len(full) == 3
    assert len(calls) == len(frames)                       # one top-hat per frame
    for img in frames:                                     # other arrays (new frames): computed again, the same
        fresh = blobs.detect(img.copy(), s).as_uv()
        assert np.array_equal(fresh, blobs.detect(img, s).as_uv())
    assert len(calls) == 2 * len(frames)
