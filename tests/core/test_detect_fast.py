"""The tracking loop's windowed detection (app/core/detect/windows.py) against the
full modern detector, and the compiled kernels against their Python source."""
import numpy as np
import pytest

from app.core.calib import triangulate as tri
from app.core.detect import windows as df
from app.core.detect.blobs import detect
from app.core.detect.settings import DetectSettings
from app.core.detect.windows import detect_windows_fast
from tests.core.test_detect import H, W, lit_scene, random_scene, render_blobs

S = DetectSettings(min_roundness=0.0, merge_px=0.0)      # the fast path has neither gate


def _sorted(uv):
    uv = np.asarray(uv).reshape(-1, 2)
    return uv[np.lexsort((uv[:, 0], uv[:, 1]))]


def _inside(uv, pred, window):
    h = window // 2
    return uv[np.array([any(abs(u - p[0]) < h - 10 and abs(v - p[1]) < h - 10 for p in pred) for u, v in uv],
                       bool).reshape(-1)]


@pytest.mark.parametrize("seed", range(6))
def test_blobs_in_windows_equal_the_full_frame_answer(seed):
    cent, radii, img = random_scene(9, seed, spacing=30)
    full = detect(img, S).as_uv()
    rng = np.random.default_rng(seed)
    pred = cent[:7] + rng.normal(0, 3, (7, 2))
    uv, shift = detect_windows_fast(img, S, pred, 48)
    assert shift == (0.0, 0.0)
    # every blob wholly inside a window is found once, exactly where the full detector puts it
    want = _inside(full, pred, 48)
    got = _sorted(uv)
    for p in want:
        assert np.abs(got - p).sum(axis=1).min() < 1e-9
    assert len(np.unique(np.round(got, 6), axis=0)) == len(got)        # no blob twice
    for p in got:                                                       # nothing the full pass lacks
        assert np.abs(full - p).sum(axis=1).min() < 1e-9


def test_cut_and_merged_blobs_are_grown_whole():
    # two markers touching (one long blob) and a window that cuts it: the grown
    # window finds it whole, as the full detector does
    img = render_blobs([(200.0, 200.0), (209.0, 200.0), (400.0, 300.0)], [6.0, 6.0, 5.0], noise=0.0)
    full = _sorted(detect(img, S).as_uv())
    assert len(full) == 2
    uv, _ = detect_windows_fast(img, S, [(192.0, 200.0), (400.0, 300.0)], 16)
    assert np.allclose(_sorted(uv), full, atol=1e-9)


def test_blob_on_the_image_border_is_not_cut():
    img = render_blobs([(3.0, 100.0)], [6.0], noise=0.0)
    uv, _ = detect_windows_fast(img, S, [(5.0, 100.0)], 40)
    assert np.allclose(uv, detect(img, S).as_uv(), atol=1e-9)


def test_reference_shift_is_found_in_the_same_pass_and_subtracted():
    ref = (600.0, 440.0)
    body = [(100.0, 100.0), (300.0, 200.0), (500.0, 150.0)]
    s = DetectSettings(min_roundness=0.0, merge_px=0.0, use_reference=True, reference_uv=ref)
    shift = np.array([3.4, -2.2])
    img = render_blobs([tuple(np.add(c, shift)) for c in body + [ref]], [6.0] * 4, noise=0.0)
    slow = detect(img, s)
    for hint in ((0.0, 0.0), tuple(shift)):          # a stale guess places the windows again
        uv, got_shift = detect_windows_fast(img, s, body, 40, hint)
        assert np.allclose(got_shift, slow.reference_shift, atol=1e-9)
        assert np.allclose(_sorted(uv), _sorted(slow.as_uv()), atol=1e-9)
    # no reference marker in view: the full detector must decide
    s2 = DetectSettings(use_reference=True, reference_uv=(50.0, 400.0))
    assert detect_windows_fast(img, s2, body, 40) is None


def test_what_the_fast_path_leaves_to_the_full_detector():
    img = render_blobs([(100.0, 100.0)], [6.0])
    assert detect_windows_fast(img, DetectSettings(method="thesis"), [(100.0, 100.0)], 40) is None
    masked = DetectSettings(mask=np.ones((H, W), bool))
    assert detect_windows_fast(img, masked, [(100.0, 100.0)], 40) is None
    uv, _ = detect_windows_fast(img, S, [(300.0, 300.0)], 40)          # nothing there
    assert uv.shape == (0, 2)


def test_compiled_kernels_equal_their_python_source():
    cent, radii, img = random_scene(9, 3, spacing=30)
    R = np.array([[50, 40, 130, 120], [0, 0, 64, 64], [300, 200, 640, 480]], np.int64)
    a, b = np.empty((200, 10)), np.empty((200, 10))
    na, nb = df._tile_blobs(img, R, 128, a), df._tile_blobs_py(img, R, 128, b)
    assert na == nb > 0 and np.array_equal(a[:na], b[:nb], equal_nan=True)
    assert df._tile_blobs(img, R, 128, np.empty((1, 10))) == -1           # table too small: said so
    rng = np.random.default_rng(0)
    L = rng.normal(0, 1, (2, 11)) * [1, 1, 1, 300, 1, 1, 1, 200, 1e-3, 1e-3, 1e-3]
    U, V = rng.normal(300, 50, (2, 50)), rng.normal(200, 50, (2, 50))
    U[0, 3] = np.nan
    for x, y in zip(tri._solve(L, U, V), tri._solve_py(L, U, V)):
        assert np.array_equal(x, y, equal_nan=True)


@pytest.mark.parametrize("kw", [dict(min_area=40.0, max_area=120.0), dict(min_area=1.0, max_area=60.0),
                                dict(background="local", threshold=40, min_area=1.0, max_area=150.0),
                                dict(background="local", background_px=25, threshold=30, min_area=30.0)])
def test_size_limits_and_local_background_agree_with_the_full_detector(kw):
    s = DetectSettings(min_roundness=0.0, merge_px=0.0, **kw)
    for seed in range(3):
        cent, radii, img = random_scene(9, seed, rmin=1.5, rmax=8.0, spacing=30)
        if s.background == "local":                     # unevenly lit: the local background matters
            img = np.clip(img.astype(int) + np.linspace(0, 120, W).astype(int)[None, :], 0, 255).astype(np.uint8)
        full = detect(img, s).as_uv()
        pred = cent[:7] + np.random.default_rng(seed).normal(0, 2, (7, 2))
        uv, _ = detect_windows_fast(img, s, pred, 48)
        want = _inside(full, pred, 48)
        got = _sorted(uv)
        assert len(got) >= len(want)
        for p in want:
            assert np.abs(got - p).sum(axis=1).min() < 1e-9
        for p in got:
            assert np.abs(full - p).sum(axis=1).min() < 1e-9


def test_local_background_in_the_tracking_loop_finds_small_markers_on_lit_ground():
    cent, radii, img = lit_scene()
    s = DetectSettings(background="local", threshold=35, min_area=1, max_area=80, min_roundness=0.0, merge_px=0.0)
    uv, _ = detect_windows_fast(img, s, cent + 1.5, 24)
    assert len(uv) == len(cent)
    assert np.allclose(_sorted(uv), _sorted(detect(img, s).as_uv()), atol=1e-9)
    glob = DetectSettings(threshold=128, min_area=1, max_area=80, min_roundness=0.0, merge_px=0.0)
    assert detect_windows_fast(img, glob, cent + 1.5, 24) is None or \
        len(detect_windows_fast(img, glob, cent + 1.5, 24)[0]) != len(cent)


def test_the_numpy_blob_labelling_equals_the_compiled_source_bit_for_bit():
    """The plain-Python path's blob labelling (numpy runs and integer sums, used with
    NUMBA_DISABLE_JIT for the demo's first trial) gives the very table of the loop it replaces,
    on random tiles (dense noise and sparse blobs, tiles cut by the image edge or not)."""
    from app.core.detect.windows import _tile_blobs_np, _tile_blobs_py
    rng = np.random.default_rng(0)
    for trial in range(150):
        H, W = (int(x) for x in rng.integers(20, 90, 2))
        img = (rng.random((H, W)) * 255).astype(np.uint8)
        if trial % 2:
            img = np.where(rng.random((H, W)) < 0.85, 0, img).astype(np.uint8)
        R = []
        for _ in range(int(rng.integers(1, 5))):
            x0, y0 = int(rng.integers(0, W - 5)), int(rng.integers(0, H - 5))
            R.append([x0, y0, int(rng.integers(x0 + 1, W + 1)), int(rng.integers(y0 + 1, H + 1))])
        R = np.array(R, np.int64)
        a, b = np.full((4000, 10), -7.0), np.full((4000, 10), -7.0)
        th = int(rng.integers(50, 200))
        na, nb = _tile_blobs_py(img, R, th, a), _tile_blobs_np(img, R, th, b)
        assert na == nb and np.array_equal(a[:na], b[:nb], equal_nan=True), trial
    small = np.full((1, 10), -7.0)                        # too small a table: -1, as the loop says
    assert _tile_blobs_np(img, R, 0, small) == _tile_blobs_py(img, R, 0, np.full((1, 10), -7.0)) == -1
