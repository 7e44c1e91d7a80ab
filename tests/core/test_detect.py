"""Marker detection (SPEC §4): thesis run centroid and modern windowed detection."""
import json

import cv2
import numpy as np
import pytest

from app.core.detect.blobs import detect, detect_modern, detect_thesis, reference_shift
from app.core.detect.settings import Detections, DetectSettings, mask_to_rle, rle_to_mask
from app.core.errors import ArmcapError

H, W = 480, 640


def render_blobs(centres, radii, shape=(H, W), amp=220.0, bg=15.0, blur=0.8, noise=2.0, seed=0, ss=8):
    """Gaussian-shaded spheres at sub-pixel centres (u, v), supersampled ss x ss, blurred, noisy."""
    rng = np.random.default_rng(seed)
    img = np.full(shape, bg, float)
    off = (np.arange(ss) + 0.5) / ss - 0.5
    for (cu, cv), R in zip(centres, radii):
        r0, r1 = max(int(cv - R - 2), 0), min(int(cv + R + 3), shape[0])
        c0, c1 = max(int(cu - R - 2), 0), min(int(cu + R + 3), shape[1])
        yy = (np.arange(r0, r1)[:, None] + off).ravel()
        xx = (np.arange(c0, c1)[:, None] + off).ravel()
        d2 = (yy[:, None] - cv) ** 2 + (xx[None, :] - cu) ** 2
        val = np.where(d2 <= R * R, amp * np.exp(-0.5 * d2 / (0.9 * R) ** 2), 0.0)
        img[r0:r1, c0:c1] += val.reshape(r1 - r0, ss, c1 - c0, ss).mean(axis=(1, 3))
    if blur > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur)
    img += rng.normal(0, noise, shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def random_scene(n, seed, rmin=3.0, rmax=8.0, margin=30, spacing=40):
    rng = np.random.default_rng(seed)
    cent = []
    while len(cent) < n:
        c = rng.uniform([margin, margin], [W - margin, H - margin])
        if all(np.hypot(*(c - d)) > spacing for d in cent):
            cent.append(c)
    cent, radii = np.array(cent), rng.uniform(rmin, rmax, n)
    return cent, radii, render_blobs(cent, radii, seed=seed)


def match_errors(found_uv, truth):
    """Distance from each true centre to the nearest detection."""
    return np.array([np.hypot(*(found_uv - c).T).min() for c in truth])


# --------------------------------------------------------------------------- thesis centroid
def test_thesis_centroid_symmetric_blob_is_exactly_its_centre_pixel():
    img = np.zeros((40, 50), np.uint8)
    yy, xx = np.mgrid[:40, :50]
    img[(yy - 15) ** 2 + (xx - 20) ** 2 <= 16] = 255        # disk centred on pixel (u=20, v=15)
    img[30:33, 40:45] = 200                                  # 3 x 5 block: centre (42, 31)
    d = detect_thesis(img, DetectSettings(method="thesis", min_area=5, scan_step=2))
    assert len(d) == 2
    uv = d.sorted_by_row().as_uv()
    assert uv[0].tolist() == [20.0, 15.0]
    assert uv[1].tolist() == [42.0, 31.0]
    assert d.sorted_by_row().area.tolist() == [float((((yy - 15) ** 2 + (xx - 20) ** 2) <= 16).sum()), 15.0]


def test_thesis_centroid_hand_made_asymmetric_blob():
    # row 5: columns 3..6 (run of 4, centre 4.5); row 6: columns 3..4 (run of 2, centre 3.5)
    img = np.zeros((30, 30), np.uint8)
    img[5, 3:7] = 255
    img[6, 3:5] = 255
    d = detect(img, DetectSettings(method="thesis", min_area=1, scan_step=1))
    assert len(d) == 1
    assert d.u[0] == pytest.approx((4 * 4.5 + 2 * 3.5) / 6, abs=1e-12)
    assert d.v[0] == pytest.approx((4 * 5 + 2 * 6) / 6, abs=1e-12)
    assert d.area[0] == 6


def test_thesis_run_centroid_equals_mean_of_white_pixels():
    rng = np.random.default_rng(3)
    blob = rng.random((9, 11)) < 0.7
    blob[4, :] = True                                        # keep it one connected piece
    img = np.zeros((60, 60), np.uint8)
    img[20:29, 25:36] = np.where(blob, 255, 0)
    d = detect_thesis(img, DetectSettings(method="thesis", min_area=1, scan_step=1, window=24))
    rr, cc = np.nonzero(img)
    best = np.argmax(d.area)
    assert d.area[best] == rr.size
    assert d.u[best] == pytest.approx(cc.mean(), abs=1e-9)
    assert d.v[best] == pytest.approx(rr.mean(), abs=1e-9)


# --------------------------------------------------------------------------- accuracy
def test_rendered_blobs_modern_well_under_a_tenth_of_a_pixel_and_beats_thesis():
    err_m, err_t = [], []
    for seed in range(8):
        cent, radii, img = random_scene(8, seed)
        s = DetectSettings(min_area=10, window=32, scan_step=3)   # k set by the smallest marker
        dm = detect(img, s)
        s.method = "thesis"
        dt = detect(img, s)
        assert len(dm) == 8 and len(dt) == 8
        err_m.append(match_errors(dm.as_uv(), cent))
        err_t.append(match_errors(dt.as_uv(), cent))
    rms_m = np.sqrt(np.mean(np.square(err_m)))
    rms_t = np.sqrt(np.mean(np.square(err_t)))
    assert rms_m < 0.04
    assert np.max(err_m) < 0.1
    assert rms_m < 0.5 * rms_t
    assert rms_t < 0.3                                       # the thesis method still works, coarser


def test_detections_report_area_roundness_and_intensity():
    cent, radii, img = random_scene(5, 11, rmin=5, rmax=7)
    d = detect_modern(img, DetectSettings())
    assert len(d) == 5
    assert (d.roundness > 0.85).all() and (d.roundness <= 1).all()
    order = [int(np.argmin(np.hypot(*(d.as_uv() - c).T))) for c in cent]
    assert np.allclose(d.area[order], np.pi * radii ** 2, rtol=0.35)
    assert (d.peak >= d.mean).all() and (d.mean >= 128).all()
    assert not d.at_border.any()
    assert d.as_uv().shape == (5, 2) and d.as_uv().dtype == np.float64


# --------------------------------------------------------------------------- windows
def test_windows_give_the_full_frame_answer_for_blobs_inside_them():
    rng = np.random.default_rng(5)
    for seed in range(4):
        cent, radii, img = random_scene(8, 100 + seed)
        s = DetectSettings(min_area=10)
        full = detect_modern(img, s)
        pred = cent + rng.normal(0, 4, cent.shape)
        pred[1] += 10.0                                      # blob only partly inside its window
        pred = np.vstack([pred, [np.nan, np.nan]])           # NaN rows are ignored
        win = detect_modern(img, s, predictions=pred)
        assert len(win) == len(full) == 8
        assert np.allclose(win.as_uv(), full.as_uv(), atol=1e-9)
        assert np.array_equal(win.area, full.area)


def test_overlapping_windows_do_not_double_count_and_far_blobs_are_not_searched():
    cent = np.array([[100.3, 100.6], [112.8, 104.1], [400.0, 300.0]])
    img = render_blobs(cent, [5, 5, 5])
    s = DetectSettings()
    preds = np.array([[100, 100], [113, 104], [106, 102], [106, 102]], float)   # windows overlap
    d = detect_modern(img, s, predictions=preds)
    assert len(d) == 2
    assert match_errors(d.as_uv(), cent[:2]).max() < 0.1
    assert len(detect_modern(img, s, predictions=np.full((3, 2), np.nan))) == 0
    assert len(detect(img, s, predictions=[[400, 300]])) == 1


# --------------------------------------------------------------------------- merge, limits, mask
def test_merge_of_close_pieces():
    img = np.zeros((60, 60), np.uint8)
    img[20:30, 20:22] = 200                                  # two bars one black column apart:
    img[20:30, 23:25] = 200                                  # centres 3 px apart, not connected
    merged = detect_modern(img, DetectSettings(min_area=5, min_roundness=0))
    assert len(merged) == 1 and merged.area[0] == 40 and merged.u[0] == pytest.approx(22.0)
    assert merged.rejected["merged"] == 1
    apart = detect_modern(img, DetectSettings(min_area=5, min_roundness=0, merge_px=0))
    assert len(apart) == 2
    # thesis: one marker seen from many seeds is reported once
    cent, radii, scene = random_scene(6, 21, rmin=6, rmax=8)
    dt = detect_thesis(scene, DetectSettings(method="thesis", window=32))
    assert len(dt) == 6 and dt.rejected["merged"] > 0


def test_size_and_roundness_limits():
    img = np.zeros((100, 200), np.uint8)
    img[10:13, 10:13] = 220                                  # 9 px: noise
    img[10:17, 50:57] = 220                                  # 49 px: a marker
    img[40:100, 100:160] = 220                               # 3600 px: too large
    img[80:82, 10:40] = 220                                  # 2 x 30 bar: not round
    d = detect_modern(img, DetectSettings())
    assert len(d) == 1 and d.u[0] == pytest.approx(53.0) and d.v[0] == pytest.approx(13.0)
    assert d.rejected == {"too_small": 1, "too_large": 1, "not_round": 1}
    assert len(detect_modern(img, DetectSettings(min_roundness=0))) == 2
    dt = detect_thesis(img, DetectSettings(method="thesis", scan_step=1))
    assert any(abs(u - 53) < 1e-9 and abs(v - 13) < 1e-9 for u, v in dt.as_uv())
    assert not any(abs(u - 11) < 2 and abs(v - 11) < 2 for u, v in dt.as_uv())   # 9 px < 20


def test_mask_excludes_regions_in_both_methods():
    cent = np.array([[100.0, 100.0], [500.0, 100.0], [500.0, 400.0]])
    img = render_blobs(cent, [6, 6, 6])
    mask = np.ones((H, W), bool)
    mask[:, 320:] = False
    for method in ("modern", "thesis"):
        d = detect(img, DetectSettings(method=method, mask=mask))
        assert len(d) == 1 and abs(d.u[0] - 100) < 0.3
    d = detect(img, DetectSettings(mask=mask), predictions=cent)
    assert len(d) == 1
    with pytest.raises(ArmcapError, match="mask"):
        detect(img, DetectSettings(mask=np.ones((10, 10), bool)))


# --------------------------------------------------------------------------- reference marker
def test_reference_shift_is_measured_and_subtracted():
    cent = np.array([[150.2, 120.7], [300.6, 250.1], [420.4, 90.9]])
    ref = np.array([600.3, 440.2])
    shift = np.array([2.3, -1.7])
    img = render_blobs(np.vstack([cent, ref]) + shift, [6, 6, 6, 6])
    for method, tol in (("modern", 0.05), ("thesis", 0.3)):
        s = DetectSettings(method=method, use_reference=True, reference_uv=tuple(ref), window=32)
        assert np.allclose(reference_shift(img, s), shift, atol=tol)
        d = detect(img, s)
        assert len(d) == 3                                   # the reference blob is not a marker
        assert np.allclose(d.reference_shift, shift, atol=tol)
        assert match_errors(d.as_uv(), cent).max() < 2 * tol
    # windows around corrected predictions are placed in the shifted frame
    s = DetectSettings(use_reference=True, reference_uv=tuple(ref))
    dw = detect(img, s, predictions=cent)
    assert len(dw) == 3 and match_errors(dw.as_uv(), cent).max() < 0.05
    # reference marker gone: shift NaN, detections left uncorrected
    img2 = render_blobs(cent + shift, [6, 6, 6])
    assert np.isnan(reference_shift(img2, s)).all()
    d2 = detect(img2, s)
    assert np.isnan(d2.reference_shift).all()
    assert match_errors(d2.as_uv(), cent + shift).max() < 0.05


# --------------------------------------------------------------------------- edge cases
def test_zero_blobs_border_blob_and_all_white_frame():
    black = np.zeros((H, W), np.uint8)
    for method in ("modern", "thesis"):
        d = detect(black, DetectSettings(method=method))
        assert len(d) == 0 and d.as_uv().shape == (0, 2)
    assert len(detect(black, DetectSettings(), predictions=[[10, 10], [300, 200]])) == 0

    img = render_blobs([[1.0, 200.0]], [6])                  # cut by the left edge
    for method in ("modern", "thesis"):
        d = detect(img, DetectSettings(method=method, min_roundness=0))
        assert len(d) == 1 and d.at_border[0] and 0 <= d.u[0] < 4 and abs(d.v[0] - 200) < 0.5
    d = detect(img, DetectSettings(min_roundness=0), predictions=[[3, 200]])
    assert len(d) == 1 and d.at_border[0]

    white = np.full((H, W), 255, np.uint8)
    dm = detect(white, DetectSettings())
    assert len(dm) == 0 and dm.rejected == {"too_large": 1}
    dt = detect(white, DetectSettings(method="thesis"))
    assert len(dt) == 0 and dt.rejected.get("window_full", 0) > 0
    assert len(detect(white, DetectSettings(), predictions=[[320, 240]])) == 0


def test_bad_images_raise_clear_errors():
    with pytest.raises(ArmcapError, match="uint8"):
        detect(np.zeros((10, 10), np.float32))
    with pytest.raises(ArmcapError, match="grey"):
        detect(np.zeros((10, 10, 3), np.uint8))
    with pytest.raises(ArmcapError, match="empty"):
        detect(np.zeros((0, 5), np.uint8))
    off_frame = DetectSettings(reference_uv=(5000.0, 5000.0))
    assert np.isnan(reference_shift(np.zeros((50, 50), np.uint8), off_frame)).all()


# --------------------------------------------------------------------------- settings
def test_settings_round_trip_through_json():
    mask = np.zeros((7, 9), bool)
    mask[2:5, 3:8] = True
    s = DetectSettings(method="thesis", threshold=90, min_area=12, window=30, scan_step=4,
                       mask=mask, use_reference=True, reference_uv=(600.5, 400.25))
    back = DetectSettings.from_dict(json.loads(json.dumps(s.to_dict())))
    assert np.array_equal(back.mask, mask)
    assert back.to_dict() == s.to_dict()
    assert np.array_equal(rle_to_mask(mask_to_rle(~mask)), ~mask)
    assert DetectSettings.from_dict(DetectSettings().to_dict()) == DetectSettings()


@pytest.mark.parametrize("kw, name", [
    (dict(threshold=300), "threshold"), (dict(threshold=1.5), "threshold"),
    (dict(method="fast"), "method"), (dict(min_area=50, max_area=10), "max_area"),
    (dict(min_roundness=1.5), "min_roundness"), (dict(window="big"), "window"),
    (dict(scan_step=0), "scan_step"), (dict(use_reference=True), "reference_uv"),
    (dict(reference_uv=(1.0, float("nan"))), "reference_uv"), (dict(mask=np.ones(5)), "mask"),
    (dict(background="tophat"), "background"), (dict(background_px=2.5), "background_px"),
])
def test_bad_settings_name_the_setting(kw, name):
    with pytest.raises(ArmcapError, match=f"'{name}'"):
        DetectSettings(**kw)


def test_from_dict_rejects_unknown_keys():
    with pytest.raises(ArmcapError, match="thresh"):
        DetectSettings.from_dict({"thresh": 100})


def test_empty_detections_object():
    e = Detections.empty()
    assert len(e) == 0 and e.as_uv().shape == (0, 2) and len(e.subset(np.zeros(0, bool))) == 0


# --------------------------------------------------------------------------- issue 14: small markers, local background
def lit_scene(seed=0):
    """Small markers (2-4 px radius) on a ground lit from 60 (left) to 200 (right) grey, with texture."""
    rng = np.random.default_rng(seed)
    cent = np.array([[60.0 + 80 * i + rng.uniform(-0.5, 0.5), 100.0 + 60 * (i % 3) + rng.uniform(-0.5, 0.5)]
                     for i in range(7)])
    radii = np.array([1.2, 1.6, 2.0, 2.5, 3.0, 3.5, 4.0])
    img = render_blobs(cent, radii, amp=90.0, bg=0.0, noise=0.0, blur=0.6).astype(float)
    ramp = np.linspace(60, 200, W)[None, :] + 10 * cv2.GaussianBlur(rng.normal(0, 1, (H, W)), (0, 0), 6) * 3
    img = np.clip(np.round(img + ramp + rng.normal(0, 1.5, (H, W))), 0, 255).astype(np.uint8)
    return cent, radii, img


def test_min_and_max_area_take_small_markers_and_drop_the_rest():
    cent, radii = np.array([[100.0, 100.0], [200.0, 100.0], [300.0, 100.0]]), [1.5, 4.0, 9.0]
    img = render_blobs(cent, radii, noise=0.0)
    areas = detect(img, DetectSettings(min_area=0, max_area=1e6, min_roundness=0)).area
    assert len(areas) == 3 and areas[0] < 20 < areas[1] < areas[2]
    default = detect(img, DetectSettings())                               # min_area 20 drops the small one
    assert len(default) == 2 and default.rejected.get("too_small") == 1
    for method in ("modern", "thesis"):
        s = DetectSettings(method=method, min_area=max(1, areas[0] - 1), max_area=areas[1] + 1, scan_step=1)
        d = detect(img, s)
        assert len(d) == 2, method
        assert match_errors(d.as_uv(), cent[:2]).max() < 0.3
        assert d.rejected.get("too_large", 0) >= 1


def test_local_background_finds_markers_a_global_threshold_cannot():
    cent, radii, img = lit_scene()
    s_local = DetectSettings(background="local", threshold=35, min_area=1, max_area=80, min_roundness=0.3)
    found = detect(img, s_local)
    assert len(found) == len(cent)
    assert match_errors(found.as_uv(), cent).max() < 0.25
    assert found.peak.max() < 120                   # peaks are measured above the local background
    # no single global threshold takes all 7 without taking the lit ground
    for t in range(60, 256, 5):
        g = detect(img, DetectSettings(threshold=t, min_area=1, max_area=80, min_roundness=0.3))
        assert not (len(g) == len(cent) and match_errors(g.as_uv(), cent).max() < 0.5)
    # the thesis method honours it too, and the windowed search agrees with the full frame
    th = detect(img, DetectSettings(method="thesis", background="local", threshold=35, min_area=1, max_area=80,
                                    scan_step=1, window=12))
    assert match_errors(th.as_uv(), cent).max() < 0.5
    win = detect(img, s_local, predictions=cent + 2.0)
    assert np.allclose(win.as_uv(), found.as_uv(), atol=1e-9)


def test_background_kernel_follows_the_marker_size():
    from app.core.detect.settings import background_kernel, contrast_image
    assert background_kernel(DetectSettings(max_area=80)) < background_kernel(DetectSettings(max_area=2000))
    assert background_kernel(DetectSettings(background_px=30)) == 31
    img = np.full((50, 60), 120, np.uint8)
    assert contrast_image(img, DetectSettings()) is img                   # global: untouched, no copy
    assert contrast_image(img, DetectSettings(background="local")).max() == 0
    d = DetectSettings(background="local", background_px=15)
    assert DetectSettings.from_dict(json.loads(json.dumps(d.to_dict()))) == d
    old = DetectSettings().to_dict()
    del old["background"], old["background_px"]                           # settings saved before issue 14
    assert DetectSettings.from_dict(old) == DetectSettings()


def test_suggest_detection_from_labelled_markers():
    from app.core.detect.suggest import suggest_detection
    cent, radii, img = lit_scene(1)
    s, why = suggest_detection(img, cent + np.random.default_rng(0).uniform(-2, 2, cent.shape))
    assert s.background == "local" and "7 of 7" in why and "--background local" in why
    found = detect(img, s)
    assert match_errors(found.as_uv(), cent).max() < 0.3
    # a dark scene: the global threshold does and is kept
    cent2, _, img2 = random_scene(6, 2, rmin=2.0, rmax=4.0)
    s2, why2 = suggest_detection(img2, cent2)
    assert s2.background == "global" and "6 of 6" in why2
    assert match_errors(detect(img2, s2).as_uv(), cent2).max() < 0.1
