"""The local background's top-hat is computed only inside the windows the tracker searches (with
the margin the top-hat reads), once per frame, and gives the whole-frame top-hat's detections."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from app.core.detect import blobs
from app.core.detect import settings as ds
from app.core.detect.windows import detect_windows_fast


def _frame(rng, centres, shape=(300, 400)):
    H, W = shape
    img = (rng.normal(90, 4, shape) + np.linspace(0, 60, W)[None]
           + 25 * np.sin(np.arange(H) / 17.0)[:, None]).clip(0, 255)
    yy, xx = np.mgrid[:H, :W]
    for u, v in centres:
        img += 120 * np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * rng.uniform(1.5, 3.5) ** 2))
    return img.clip(0, 255).astype(np.uint8)


def _settings(**kw):
    return ds.DetectSettings(**{"threshold": 40, "min_area": 5, "max_area": 200, "background": "local",
                                "background_px": 23, **kw})


def test_the_contrast_inside_windows_is_the_whole_frames():
    """Random frames and windows (near the edges too): every block computed holds the whole
    frame's top-hat exactly; nothing outside the windows' blocks is computed."""
    rng = np.random.default_rng(11)
    for trial in range(12):
        shape = (int(rng.integers(120, 400)), int(rng.integers(120, 500)))
        img = _frame(rng, rng.uniform(0, 1, (6, 2)) * shape[::-1], shape)
        s = _settings(background_px=int(rng.choice([5, 9, 23, 41])))
        whole = ds.contrast_image(img, s)
        lc = blobs.LocalContrast(img, s)
        rects = []
        for _ in range(int(rng.integers(1, 6))):
            x0, y0 = int(rng.integers(-20, shape[1])), int(rng.integers(-20, shape[0]))
            rects.append([x0, y0, x0 + int(rng.integers(4, 90)), y0 + int(rng.integers(4, 90))])
        got = lc.cover(rects)
        B = blobs.CONTRAST_BLOCK
        done = np.kron(lc.done, np.ones((B, B), np.uint8))[:shape[0], :shape[1]].astype(bool)
        assert np.array_equal(got[done], whole[done]), (trial, rects)
        for x0, y0, x1, y1 in rects:                       # every window inside the computed blocks
            assert done[max(y0, 0):y1, max(x0, 0):x1].all()
        assert done.mean() < 1.0 or max(shape) < 200


def test_half_a_kernel_of_margin_would_not_do():
    """The top-hat (erosion, then dilation) reads a whole kernel's width around a pixel: a crop
    only half a kernel wider than a window gives other values in it (so the margin is k - 1)."""
    rng = np.random.default_rng(3)
    img = _frame(rng, [[200, 150], [215, 160]])
    s = _settings(background_px=23)
    whole = ds.contrast_image(img, s)
    x0, y0, x1, y1, h = 180, 130, 240, 190, 11
    half = ds.contrast_image(img[y0 - h:y1 + h, x0 - h:x1 + h], s)[h:-h, h:-h]
    full = ds.contrast_image(img[y0 - 2 * h:y1 + 2 * h, x0 - 2 * h:x1 + 2 * h], s)[2 * h:-2 * h, 2 * h:-2 * h]
    assert not np.array_equal(half, whole[y0:y1, x0:x1])
    assert np.array_equal(full, whole[y0:y1, x0:x1])


def test_windowed_detections_equal_the_whole_frame_top_hats():
    """Random frames, markers and windows (sizes, some cut by the frame edge, some cutting a
    blob): the windowed detection on the contrast computed in its windows finds exactly what it
    finds on the whole frame's top-hat, and so does the full detector's windowed search."""
    rng = np.random.default_rng(7)
    n_found = 0
    for trial in range(25):
        centres = np.column_stack([rng.uniform(-3, 403, 5), rng.uniform(-3, 303, 5)])
        img = _frame(rng, centres)
        s = _settings(background_px=int(rng.choice([9, 15, 23])))
        pred = centres[:3] + rng.normal(0, 4, (3, 2))
        sizes = rng.integers(12, 90, 3)
        whole_first = img.copy()
        blobs.frame_contrast(whole_first, s)               # this frame's top-hat: whole, beforehand
        ref = detect_windows_fast(whole_first, s, pred, sizes)
        got = detect_windows_fast(img, s, pred, sizes)     # a new frame: only its windows computed
        assert (ref is None) == (got is None), trial
        if ref is not None:
            assert np.array_equal(ref[0], got[0]), trial
            n_found += len(got[0])
        lc = blobs.local_contrast(img, s)
        assert not lc.done.all()
        w = int(sizes.max())
        win = replace(s, window=w)
        a = blobs.detect(img.copy(), win, predictions=pred).as_uv()
        b = blobs._modern(ds.contrast_image(img, win), win, pred).as_uv()
        assert np.array_equal(a, b), trial
    assert n_found >= 25                                   # the windows did hold markers


def test_contrast_once_per_frame(monkeypatch):
    """However many windowed searches a frame gets, each of its pixels' top-hat is computed at
    most once; a whole-frame search computes the rest and then nothing more."""
    rng = np.random.default_rng(4)
    centres = np.array([[60.3, 80.7], [200.2, 150.4], [330.8, 240.1]])
    s = _settings()
    px = []
    real = ds.contrast_image

    def counted(img, settings):
        px.append(img.size)
        return real(img, settings)

    monkeypatch.setattr(blobs, "contrast_image", counted)
    img = _frame(rng, centres)
    for size in (24, 40, 24, 40):                          # the loop's windows, wider windows, again
        uv, _ = detect_windows_fast(img, s, centres + 1.0, size)
        assert len(uv) == 3
    windows_px = sum(px)
    assert 0 < windows_px < img.size / 2
    n = len(px)
    uv, _ = detect_windows_fast(img, s, centres + 1.0, 24)
    assert len(px) == n                                    # already computed there: nothing again
    full = blobs.detect(img, s).as_uv()                    # the whole frame, for a lost marker
    assert len(full) == 3
    assert len(px) == n + 1 and px[-1] == img.size
    blobs.detect(img, s).as_uv()
    detect_windows_fast(img, s, centres + 1.0, 80)
    assert len(px) == n + 1
