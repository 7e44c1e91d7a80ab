"""Issue 14: the rendered stand-in for real field footage (app/core/synthetic/field.py),
calibration from its images with rough guesses through the CLI, and the errors
that name what to change."""
import json

import cv2
import numpy as np
import pytest

from app.cli import main
from app.cli.detect_options import add_detect_arguments, area_limits, detect_settings_from_args, parse_diameter
from app.core.calib import dlt
from app.core.calib.calibration import Calibration
from app.core.calib.triangulate import reconstruct
from app.core.detect.blobs import detect
from app.core.detect.settings import DetectSettings
from app.core.detect.suggest import suggest_detection
from app.core.errors import ArmcapError
from app.core.files.tables import read_pixels
from app.core.synthetic import field as F
from app.core.video.source import open_video

SIZE_OPTS = ["--marker-diameter", "3-7", "--threshold", "140"]


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    out = tmp_path_factory.mktemp("field")
    info = F.render_field_take(out, seed=3, offset=-4, n_frames=(10, 8))
    return out, info, dict(np.load(out / "truth.npz"))


def _calibrate(take_dir, cam, extra, capsys):
    args = ["calibrate", "--points", str(take_dir / "control_points.csv"), "--image",
            str(take_dir / f"calib_camera{cam}.png"), "--guess", str(take_dir / f"guess_camera{cam}.csv"),
            "--out", str(take_dir / f"cam{cam}.json"), *extra]
    rc = main(args)
    return rc, capsys.readouterr()


# ----------------------------------------------------------------------------- the stand-in itself
def test_stand_in_has_the_traits_of_the_real_footage(take):
    out, info, truth = take
    assert info["fps"] == 25.0 and info["offset"] == -4 and info["frames"] == [10, 8]
    for c in (1, 2):
        src = open_video(out / f"camera{c}.avi")
        assert src.n_frames == info["frames"][c - 1]
        img = src.frame(0)
        assert img.shape == (220, 720)
        assert np.array_equal(img[0::2].astype(int) // 8, img[1::2].astype(int) // 8) or \
            np.abs(img[0::2].astype(int) - img[1::2]).mean() < 3        # doubled lines (up to JPEG)
        cal = cv2.imread(str(out / f"calib_camera{c}.png"), cv2.IMREAD_GRAYSCALE)
        assert cal.shape == (220, 720) and np.array_equal(cal[0::2], cal[1::2])
        assert 80 < np.median(cal) < 130                                    # grey ground
        assert (cal >= 190).mean() > 0.005                                  # white lines, ball, sign
    cams = F.field_cameras()
    ax = [cam.rotation[2] for cam in cams]
    assert 40 < np.degrees(np.arccos(ax[0] @ ax[1])) < 50
    from app.core.synthetic.render import sphere_radius_px
    names, xyz = F.control_points()
    assert len(names) == 12 and len({tuple(p[:2]) for p in xyz}) == 4      # 4 posts x 3 heights
    for cam in cams:
        d = 2 * sphere_radius_px(cam, xyz, F.CONTROL_RADIUS_MM)
        leg = 2 * sphere_radius_px(cam, truth["P1_mm"].reshape(-1, 3), F.LEG_MARKER_RADIUS_MM)
        assert 2 <= min(d.min(), leg.min()) and max(d.max(), leg.max()) <= 8
    g = truth["guess1_px"] - truth["control_img_uv1_px"]
    assert np.abs(g).max() <= 2.0
    names_g, guess = read_pixels(out / "guess_camera1.csv")
    assert names_g == names and np.allclose(guess, truth["guess1_px"], atol=1e-3)
    assert json.loads((out / "take.json").read_text())["offset_convention"].startswith("camera-1 frame N")


def test_default_detection_fails_as_on_the_real_footage(take):
    out, _, truth = take
    img = cv2.imread(str(out / "calib_camera1.png"), cv2.IMREAD_GRAYSCALE)
    # the old limit of 20 px drops most markers; with small-marker limits all 12 are found near the truth
    old = detect(img, DetectSettings(threshold=140)).as_uv()
    new = detect(img, DetectSettings(threshold=140, min_area=3, max_area=80, min_roundness=0.3)).as_uv()
    near = lambda found: sum(np.hypot(*(found - p).T).min() < 0.5 if len(found) else False
                             for p in truth["control_img_uv1_px"])
    assert near(old) < 6
    assert near(new) == 12


# ----------------------------------------------------------------------------- calibration through the CLI
def test_calibrate_from_image_with_rough_guesses_meets_the_accuracy(take, capsys):
    out, _, truth = take
    cals = []
    for c in (1, 2):
        rc, cap = _calibrate(out, c, SIZE_OPTS, capsys)
        assert rc == 0, cap.err
        cal = Calibration.load(out / f"cam{c}.json")
        assert cal.rms_px <= 0.8
        assert f"RMS reprojection error: {cal.rms_px:.4f} px" in cap.out
        cals.append(cal)
    names, xyz = F.control_points()
    uv = np.stack([cal.uv for cal in cals])[:, None]                    # (2, 1, 12, 2)
    ours = np.sqrt(np.mean(np.sum((reconstruct(cals, uv).xyz[0] - xyz) ** 2, axis=1)))
    # an independent DLT from the true image positions with noise of the size of our centroid error
    rng = np.random.default_rng(0)
    ref = []
    sig = []
    for c, cal in enumerate(cals):
        e = cal.uv - truth[f"control_img_uv{c + 1}_px"]
        sig.append(np.sqrt(np.mean(np.sum((e - e.mean(axis=0)) ** 2, axis=1)) / 2))
    for _ in range(40):
        Ls, pts = [], []
        for c in range(2):
            p = truth[f"control_img_uv{c + 1}_px"] + rng.normal(0, sig[c], (12, 2))
            Ls.append(dlt.solve_dlt11(xyz, p).L)
            pts.append(p)
        rec = reconstruct(Ls, np.stack(pts)[:, None])
        ref.append(np.sqrt(np.mean(np.sum((rec.xyz[0] - xyz) ** 2, axis=1))))
    assert ours <= 1.5 * np.mean(ref), (ours, np.mean(ref), sig)


def test_calibrate_without_settings_uses_the_suggestion_and_says_so(take, capsys):
    out, _, _ = take
    rc, cap = _calibrate(out, 2, [], capsys)
    assert rc == 0, cap.err
    assert "suggested from the 12 guesses" in cap.out and "detection: --threshold" in cap.out
    assert Calibration.load(out / "cam2.json").rms_px <= 0.8


def test_suggestion_from_the_guesses_finds_all_twelve(take):
    out, _, truth = take
    img = cv2.imread(str(out / "calib_camera1.png"), cv2.IMREAD_GRAYSCALE)
    s, why = suggest_detection(img, truth["guess1_px"])
    assert "12 of 12" in why and "--min-area" in why
    found = detect(img, s).as_uv()
    assert all(np.hypot(*(found - p).T).min() < 0.5 for p in truth["control_img_uv1_px"])
    assert s.min_area < 20 and s.max_area < 200


# ----------------------------------------------------------------------------- bad input: one line naming the change
def _one_line_error(cap):
    lines = [ln for ln in cap.err.splitlines() if ln.strip()]
    assert len(lines) == 1, cap.err
    return lines[0]


def test_markers_below_min_area_name_the_area_to_use(take, capsys):
    out, _, _ = take
    rc, cap = _calibrate(out, 1, ["--threshold", "140", "--min-area", "40"], capsys)
    assert rc == 2
    msg = _one_line_error(cap)
    assert "no detected marker within 25 px" in msg and "the nearest blob is" in msg
    assert "peak grey" in msg and "area" in msg and "lower --min-area to" in msg
    need = int(msg.split("to take all")[1].split("lower --min-area to ")[1].split(";")[0])
    rc, cap = _calibrate(out, 1, ["--threshold", "140", "--min-area", str(need), "--max-area", "80",
                                  "--min-roundness", "0.3"], capsys)
    assert rc == 0, cap.err                                        # the advice works


def test_guess_with_no_blob_nearby_names_it_and_what_to_change(take, capsys, tmp_path):
    out, _, _ = take
    names, guess = read_pixels(out / "guess_camera1.csv")
    img = cv2.imread(str(out / "calib_camera1.png"), cv2.IMREAD_GRAYSCALE)
    s = DetectSettings(threshold=140, min_area=3, max_area=80, min_roundness=0.3)
    found = detect(img, s).as_uv()
    # a spot of bare ground with no blob within 45 px
    spot = next((u, v) for v in range(30, 200, 10) for u in range(30, 700, 10)
                if np.hypot(found[:, 0] - u, found[:, 1] - v).min() > 45)
    guess[4] = spot
    bad = tmp_path / "guess.csv"
    bad.write_text("name,u_px,v_px\n" + "".join(f"{n},{u},{v}\n" for n, (u, v) in zip(names, guess)))
    rc = main(["calibrate", "--points", str(out / "control_points.csv"), "--image", str(out / "calib_camera1.png"),
               "--guess", str(bad), "--out", str(tmp_path / "c.json"), *SIZE_OPTS])
    cap = capsys.readouterr()
    assert rc == 2
    msg = _one_line_error(cap)
    assert f"control point(s) {names[4]}:" in msg and str(bad) in msg
    assert "--threshold" in msg or "check the guess" in msg
    # a guess 30 px off its marker: the nearest blob is named with its distance
    guess = read_pixels(out / "guess_camera1.csv")[1]
    guess[0] += (0.0, 30.0)
    bad.write_text("name,u_px,v_px\n" + "".join(f"{n},{u},{v}\n" for n, (u, v) in zip(names, guess)))
    rc = main(["calibrate", "--points", str(out / "control_points.csv"), "--image", str(out / "calib_camera1.png"),
               "--guess", str(bad), "--out", str(tmp_path / "c.json"), *SIZE_OPTS])
    msg = _one_line_error(capsys.readouterr())
    assert rc == 2 and names[0] in msg and ("check the guess" in msg or "nearest blob" in msg)


def test_without_settings_a_bad_guess_is_named_not_fitted(take, capsys, tmp_path):
    """The suggestion leaves out a guess where nothing stands out, and the error says to check it."""
    out, _, _ = take
    names, guess = read_pixels(out / "guess_camera1.csv")
    img = cv2.imread(str(out / "calib_camera1.png"), cv2.IMREAD_GRAYSCALE)
    s, _ = suggest_detection(img, guess)
    found = detect(img, s).as_uv()
    spot = next((u, v) for v in range(30, 200, 10) for u in range(30, 700, 10)
                if np.hypot(found[:, 0] - u, found[:, 1] - v).min() > 45)
    guess[0] = spot
    bad = tmp_path / "guess.csv"
    bad.write_text("name,u_px,v_px\n" + "".join(f"{n},{u},{v}\n" for n, (u, v) in zip(names, guess)))
    s2, why = suggest_detection(img, guess)
    assert "left out: point(s) 1" in why and "11 of 11" in why
    assert s2.background == "global" and abs(s2.threshold - s.threshold) <= 10 and s2.max_area <= 2 * s.max_area
    rc = main(["calibrate", "--points", str(out / "control_points.csv"), "--image", str(out / "calib_camera1.png"),
               "--guess", str(bad), "--out", str(tmp_path / "c.json")])
    msg = _one_line_error(capsys.readouterr())
    assert rc == 2 and f"control point(s) {names[0]}:" in msg and "check the guess" in msg


def test_threshold_that_whitens_the_background_says_so(take, capsys):
    out, _, _ = take
    rc, cap = _calibrate(out, 2, ["--threshold", "90", "--min-area", "3"], capsys)
    assert rc == 2
    msg = _one_line_error(cap)
    assert "threshold 90" in msg and "background into one blob" in msg and "raise --threshold to about" in msg
    t = int(msg.split("raise --threshold to about ")[1].split()[0])
    assert 120 <= t <= 200


def test_local_background_calibrates_too(take, capsys):
    out, _, _ = take
    rc, cap = _calibrate(out, 1, ["--background", "local", "--threshold", "60", "--marker-diameter", "3-7"], capsys)
    assert rc == 0, cap.err
    assert Calibration.load(out / "cam1.json").rms_px <= 0.8


# ----------------------------------------------------------------------------- the options module
def _parse(argv):
    import argparse
    p = argparse.ArgumentParser()
    p.add_argument("--threshold", type=int)            # a command's own option is left alone
    add_detect_arguments(p)
    return p.parse_args(argv)


def test_detect_options_give_settings():
    base = DetectSettings()
    s = detect_settings_from_args(_parse(["--marker-diameter", "2-8", "--background", "local"]), base)
    assert (s.min_area, s.max_area, s.background) == (*area_limits(2, 8), "local")
    assert s.min_area == 1 and 150 <= s.max_area <= 250
    s = detect_settings_from_args(_parse(["--marker-diameter", "5", "--min-area", "2", "--threshold", "99"]), base)
    assert s.min_area == 2 and s.max_area == area_limits(5, 5)[1] and s.threshold == 99
    assert detect_settings_from_args(_parse([]), base) == base
    assert parse_diameter("3..6") == (3.0, 6.0)
    with pytest.raises(ArmcapError, match="--max-area"):
        detect_settings_from_args(_parse(["--min-area", "50", "--max-area", "10"]), base)
    with pytest.raises(SystemExit):
        _parse(["--marker-diameter", "big"])


def test_periodic_and_still_takes_render(tmp_path):
    info = F.render_field_take(tmp_path, seed=1, offset=2, n_frames=6, motion="periodic", parity="alternate")
    assert info["frames"] == [6, 6] and info["kick_frame1"] == -1
    t = np.load(tmp_path / "truth.npz")
    assert t["parity1"].tolist() == [0, 1, 0, 1, 0, 1] and t["offset"] == 2


def test_suggestion_from_the_first_labelled_markers_finds_them_in_every_frame(take):
    """The operator's two seeds in the first frame suggest settings that find both leg markers throughout."""
    out, info, truth = take
    import csv
    rows = [r for r in csv.reader(open(out / "seeds.csv")) if r and not r[0].startswith("#")][1:]
    for c in (1, 2):
        first = info["seed_frames"][c - 1][0]
        pts = np.array([[float(r[3]), float(r[4])] for r in rows if int(r[0]) == c and int(r[1]) == first])
        src = open_video(out / f"camera{c}.avi")
        s, why = suggest_detection(src.frame(first), pts)
        assert "2 of 2" in why and s.min_area < 20
        uv = truth[f"img_uv{c}_px"]
        for k in range(src.n_frames):
            found = detect(src.frame(k), s).as_uv()
            for m in range(2):
                assert np.hypot(*(found - uv[k, m]).T).min() < 1.0, (c, k, m)
