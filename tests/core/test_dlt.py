"""DLT-11 and the extended model: the published cube, refusals, pose, files."""
from __future__ import annotations

import json

import numpy as np
import pytest

from app.core.calib.calibration import Calibration, calibrate
from app.core.calib.dlt import camera_pose, project_ideal
from app.core.calib.triangulate import reconstruct
from app.core.errors import CalibrationError, InputFileError
from app.core.files.tables import match_names, read_control_points, read_pixels
from app.core.synthetic.cameras import thesis_cameras


def _cube(cube_dir, view):
    names, xyz, units = read_control_points(cube_dir / "control_points_cm.csv")
    pn, uv = read_pixels(cube_dir / f"view{view}_pixels.csv")
    return names, xyz, uv[match_names(names, pn, "cp", "px")], units


@pytest.mark.parametrize("view", [1, 2, 3, 4])
def test_cube_rms_matches_published(cube_dir, view):
    pub = json.loads((cube_dir / "published_results.json").read_text())
    names, xyz, uv, units = _cube(cube_dir, view)
    assert units == "cm"
    cal = calibrate(names, xyz, uv)
    want = pub["dlt11_normalized_solution"]["rms_reprojection_px"][view - 1]
    assert cal.rms_px == pytest.approx(want, rel=0.01)
    # same parameters as the published normalised solution (cm -> mm rescaling of L1-3, 5-7, 9-11)
    Lp = np.array(pub["dlt11_normalized_solution"][f"L_view{view}"][:11])
    scale = np.array([0.1, 0.1, 0.1, 1, 0.1, 0.1, 0.1, 1, 0.1, 0.1, 0.1])
    np.testing.assert_allclose(cal.L, Lp * scale, rtol=5e-3)


def test_cube_reconstruction_mean_error(cube_dir):
    pub = json.loads((cube_dir / "published_results.json").read_text())
    cals, uvs = [], []
    for v in range(1, 5):
        names, xyz, uv, _ = _cube(cube_dir, v)
        cals.append(calibrate(names, xyz, uv))
        uvs.append(uv)
    rec = reconstruct(cals, np.stack(uvs)[:, None])          # (C, F=1, M=8, 2)
    err_cm = np.linalg.norm(rec.xyz[0] - xyz, axis=1).mean() / 10
    assert err_cm == pytest.approx(pub["dlt11_normalized_solution"]["reconstruction_all_4_views_mean_error_cm"], rel=0.01)
    rec12 = reconstruct(cals[:2], np.stack(uvs[:2])[:, None])
    err12 = np.linalg.norm(rec12.xyz[0] - xyz, axis=1).mean() / 10
    assert err12 == pytest.approx(pub["dlt11_plain_least_squares"]["reconstruction_views_1_and_2_mean_error_cm"], rel=0.01)
    np.testing.assert_allclose(rec.xyz[0] / 10, pub["dlt11_normalized_solution"]["reconstruction_all_4_views_xyz_cm"],
                               atol=0.01)


def test_leave_one_out_names_worst_point(cube_dir):
    names, xyz, uv, _ = _cube(cube_dir, 3)
    cal = calibrate(names, xyz, uv)
    loo = cal.loo
    assert loo.reason == ""
    # recompute by hand for the point it names
    i = names.index(loo.best_removal)
    keep = np.arange(8) != i
    sub = calibrate([n for n, k in zip(names, keep) if k], xyz[keep], uv[keep], leave_one_out=False)
    assert loo.rms_without_px[i] == pytest.approx(sub.rms_px, rel=1e-9)
    assert loo.rms_without_px[i] == pytest.approx(np.min(loo.rms_without_px))
    pred = project_ideal(sub.L, xyz[i]) - uv[i]
    assert loo.residual_px[i] == pytest.approx(np.hypot(*pred), rel=1e-9)
    assert np.all(loo.residual_px > cal.residual_px)   # a left-out point always fits worse


def _synthetic_control(n=8, rng=None):
    rng = rng or np.random.default_rng(3)
    base = np.array([[x, y, z] for x in (100, 700) for y in (100, 600) for z in (0, 500)], float)
    xyz = base[:n] if n <= 8 else np.vstack([base, rng.uniform([100, 100, 0], [700, 600, 500], (n - 8, 3))])
    return [f"p{i + 1}" for i in range(len(xyz))], xyz


def test_pose_recovered_from_parameters():
    cam = thesis_cameras()[0]
    names, xyz = _synthetic_control()
    cal = calibrate(names, xyz, cam.project(xyz))
    assert cal.rms_px < 1e-8
    pose = camera_pose(cal.L)
    np.testing.assert_allclose(pose.position, cam.position, atol=1e-6)
    np.testing.assert_allclose(pose.rotation, cam.rotation, atol=1e-9)
    assert pose.principal_distance_px[0] == pytest.approx(cam.f_px, rel=1e-9)
    assert pose.principal_distance_px[1] == pytest.approx(cam.f_px, rel=1e-9)
    np.testing.assert_allclose(pose.principal_point_px, cam.principal_point, atol=1e-6)
    assert abs(pose.skew) < 1e-6


@pytest.mark.parametrize("case,message", [
    ("five", "at least 6"),
    ("coplanar", "coplanar"),
    ("collinear", "collinear"),
    ("duplicate", "appears twice"),
    ("nan", "missing"),
])
def test_refusals(case, message):
    cam = thesis_cameras()[0]
    names, xyz = _synthetic_control()
    if case == "five":
        names, xyz = names[:5], xyz[:5]
    elif case == "coplanar":
        xyz = xyz.copy()
        xyz[:, 2] = 0.0
    elif case == "collinear":
        xyz = np.c_[np.linspace(0, 700, 8), np.linspace(0, 700, 8) * 0.5, np.linspace(0, 700, 8) * 0.2]
    elif case == "duplicate":
        names = list(names)
        names[3] = names[1]
    uv = cam.project(xyz)
    if case == "nan":
        uv[2, 0] = np.nan
    with pytest.raises(CalibrationError, match=message):
        calibrate(names, xyz, uv)


def test_distortion_model_recovers_lens_and_reconstruction_honours_it():
    from app.core.calib.distortion import Distortion

    rng = np.random.default_rng(5)
    cams = thesis_cameras()
    names = [f"p{i}" for i in range(40)]
    xyz = rng.uniform([100, 100, 0], [650, 600, 550], (40, 3))
    lens = Distortion(("k1", "k2", "p1", "p2"), {"k1": -0.08, "k2": 0.01, "p1": 0.002, "p2": -0.001},
                      (319.5, 239.5), 400.0)
    uvs = [lens.distort(c.project(xyz)) for c in cams]
    plain = calibrate(names, xyz, uvs[0], image_size=(640, 480))
    ext = calibrate(names, xyz, uvs[0], model="distortion", terms=("k1", "k2", "p1", "p2"), image_size=(640, 480))
    assert plain.rms_px > 0.5                      # a plain DLT cannot absorb this lens
    assert ext.rms_px < 1e-6
    for t in ("k1", "k2", "p1", "p2"):
        assert ext.distortion.coefficients[t] == pytest.approx(lens.coefficients[t], abs=1e-6)
    assert ext.loo.reason == "" and np.nanmax(ext.loo.residual_px) < 1e-5
    ext2 = calibrate(names, xyz, uvs[1], model="distortion", terms=("k1", "k2", "p1", "p2"), image_size=(640, 480))
    pts = rng.uniform([200, 200, 100], [500, 500, 450], (5, 3))
    uv_pts = np.stack([lens.distort(c.project(pts)) for c in cams])[:, None]
    rec = reconstruct([ext, ext2], uv_pts)
    np.testing.assert_allclose(rec.xyz[0], pts, atol=1e-4)
    rec_plain = reconstruct([plain, calibrate(names, xyz, uvs[1])], uv_pts)
    assert np.abs(rec_plain.xyz[0] - pts).max() > 0.1


def test_distortion_overfit_visible_in_leave_one_out(cube_dir):
    names, xyz, uv, _ = _cube(cube_dir, 4)
    plain = calibrate(names, xyz, uv)
    ext = calibrate(names, xyz, uv, model="distortion", terms=("k1", "p1", "p2"))
    assert ext.rms_px < plain.rms_px                           # fits the 8 points better ...
    assert np.nanmean(ext.loo.residual_px) > np.nanmean(plain.loo.residual_px)   # ... predicts worse
    with pytest.raises(CalibrationError, match="at least 8"):
        calibrate(names[:7], xyz[:7], uv[:7], model="distortion")


def test_json_round_trip(tmp_path, cube_dir):
    names, xyz, uv, _ = _cube(cube_dir, 2)
    for model, terms in (("dlt11", ()), ("distortion", ("k1",))):
        cal = calibrate(names, xyz, uv, model=model, terms=terms, image_size=(2048, 1536), camera_name="cam2")
        p = tmp_path / f"{model}.json"
        cal.save(p)
        back = Calibration.load(p)
        np.testing.assert_array_equal(back.L, cal.L)
        assert back.model == model and back.units == "mm" and back.image_size == (2048, 1536)
        assert back.point_names == names and back.rms_px == cal.rms_px
        np.testing.assert_array_equal(back.residuals_uv, cal.residuals_uv)
        np.testing.assert_array_equal(back.project(xyz), cal.project(xyz))
        d = json.loads(p.read_text())
        assert d["created"] and d["software"].startswith("armcap") and d["schema_version"] == 1


def test_bad_calibration_files(tmp_path):
    p = tmp_path / "c.json"
    p.write_text('{"schema_version": 1, "kind": "armcap.calibration", "L": [1, 2')
    with pytest.raises(InputFileError, match="truncated"):
        Calibration.load(p)
    p.write_text('{"schema_version": 99, "kind": "armcap.calibration", "L": []}')
    with pytest.raises(InputFileError, match="newer armcap"):
        Calibration.load(p)
    p.write_text('{"schema_version": 1, "kind": "armcap.calibration", "L": [1, 2, 3]}')
    with pytest.raises(InputFileError, match="11 finite"):
        Calibration.load(p)
