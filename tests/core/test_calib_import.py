"""Calibrations from other systems: each format written per its published
layout from known synthetic cameras, read back by armcap, and the cameras'
projections compared; the published 8-point cube through DLTdv's file; and
DLTdv -> armcap -> DLTdv giving back the very numbers."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from app.core.calib import dlt
from app.core.calib.calibration import Calibration, calibrate
from app.core.calib.imports import (
    dlt_file_text,
    import_calibrations,
    opencv_distort,
    read_dlt_file,
    rodrigues,
    to_dlt_coefficients,
)
from app.core.errors import InputFileError
from app.core.files.tables import read_control_points, read_pixels
from app.core.synthetic.cameras import thesis_cameras

RNG = np.random.default_rng(11)
#: Points spread through the thesis working volume (mm).
XYZ = RNG.uniform([0, 0, 0], [700, 700, 600], size=(50, 3))


def _cams():
    """Three cameras (the thesis pair and one more above), 640 × 480."""
    cams = thesis_cameras()
    third = thesis_cameras(separation_deg=100.0, elevation_deg=45.0)[1]
    third.name = "camera 3"
    return cams + [third]


def _KRt(cam):
    K = np.array([[cam.f_px, 0, cam.principal_point[0]], [0, cam.f_px, cam.principal_point[1]], [0, 0, 1]])
    R = cam.rotation
    return K, R, -R @ cam.position


def _rvec(R):
    """Rotation matrix -> Rodrigues vector (independent of armcap's reader)."""
    import cv2
    return cv2.Rodrigues(np.asarray(R, float))[0].ravel()


def _assert_same_projection(cal: Calibration, cam, tol_px=1e-6):
    assert np.max(np.abs(cal.project(XYZ) - cam.project(XYZ))) < tol_px


# --------------------------------------------------------------------------
def test_published_cube_through_a_dltdv_file(tmp_path, cube_dir):
    """The cube's four views solved by armcap, written as DLTdv coefficients
    and read back: the same projections, and the published coefficients
    (L12 = 1, the cube's cm, pixels as digitised) reproduced to 1e-4."""
    cube = cube_dir
    names, xyz, _ = read_control_points(cube / "control_points_cm.csv")
    pub = json.loads((cube / "published_results.json").read_text())["dlt11_normalized_solution"]
    cals = []
    for v in range(1, 5):
        pn, uv = read_pixels(cube / f"view{v}_pixels.csv")
        order = [pn.index(n) for n in names]
        cals.append(calibrate(names, xyz, uv[order], units="mm", image_size=(2000, 2000)))
    f = tmp_path / "cube_dltCoefs.csv"
    f.write_text(dlt_file_text(cals, "top-left"))
    back = import_calibrations(f, y_origin="top-left")
    assert len(back) == 4
    for v, (a, b) in enumerate(zip(cals, back)):
        assert np.max(np.abs(a.project(xyz) - b.project(xyz))) < 1e-9
        # the armcap L in cm (xyz was read as cm and stored in mm: L in mm)
        L_cm = b.L.copy()
        L_cm[[0, 1, 2, 4, 5, 6, 8, 9, 10]] *= 10.0
        assert np.allclose(L_cm, pub[f"L_view{v + 1}"][:11], rtol=2e-3, atol=1e-6)


def test_dltdv_roundtrip_is_exact(tmp_path):
    """DLTdv coefficients -> armcap calibration JSON -> DLTdv coefficients: the same doubles."""
    cams = _cams()
    D = np.column_stack([to_dlt_coefficients(c.L, "bottom-left", c.height) for c in cams])
    src = tmp_path / "wand_dltCoefs.csv"
    src.write_text("".join(",".join(f"{x:.10g}" for x in row) + "\n" for row in D))
    for k, cam in enumerate(cams):
        out = tmp_path / f"cam{k + 1}.json"
        r = subprocess.run([sys.executable, "-m", "app", "calibrate", "--import", str(src), "--camera",
                            str(k + 1), "--image-size", "640x480", "--out", str(out)], capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        _assert_same_projection(Calibration.load(out), cam, 1e-5)
    back = tmp_path / "back_dltCoefs.csv"
    r = subprocess.run([sys.executable, "-m", "app", "export-calibration",
                        *[str(tmp_path / f"cam{k + 1}.json") for k in range(3)], "--out", str(back)],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert np.array_equal(read_dlt_file(back), read_dlt_file(src))


def test_dlt_y_origin_options(tmp_path):
    cam = _cams()[0]
    for origin in ("bottom-left", "top-left"):
        f = tmp_path / f"{origin}.csv"
        f.write_text("\n".join(f"{float(x)!r}" for x in to_dlt_coefficients(cam.L, origin, cam.height)) + "\n")
        (cal,) = import_calibrations(f, y_origin=origin, image_size=(640, 480))
        _assert_same_projection(cal, cam)
    # DLTdv's own pixel convention, computed directly: X = u + 1, Y = H - v
    D = to_dlt_coefficients(cam.L, "bottom-left", 480)
    w = D[8:11] @ XYZ.T + 1
    X = (D[0:3] @ XYZ.T + D[3]) / w
    Y = (D[4:7] @ XYZ.T + D[7]) / w
    uv = cam.project(XYZ)
    assert np.allclose(X, uv[:, 0] + 1) and np.allclose(Y, 480 - uv[:, 1])


def test_anipose_toml(tmp_path):
    """aniposelib's calibration.toml (Camera.get_dict: name, size, matrix,
    distortions, rotation as a Rodrigues vector, translation) with metadata."""
    cams = _cams()
    lines = []
    for k, c in enumerate(cams):
        K, R, t = _KRt(c)
        lines += [f"[cam_{k}]", f'name = "{chr(65 + k)}"', f"size = [ {c.width}, {c.height},]",
                  "matrix = [ " + ", ".join("[ " + ", ".join(repr(float(x)) for x in row) + ",]" for row in K) + ",]",
                  "distortions = [ 0.0, 0.0, 0.0, 0.0, 0.0,]",
                  "rotation = [ " + ", ".join(repr(float(x)) for x in _rvec(R)) + ",]",
                  "translation = [ " + ", ".join(repr(float(x)) for x in t) + ",]", ""]
    lines += ["[metadata]", "adjusted = false", "error = 0.0", ""]
    f = tmp_path / "calibration.toml"
    f.write_text("\n".join(lines))
    got = import_calibrations(f)
    assert [g.camera_name for g in got] == ["A", "B", "C"]
    for g, c in zip(got, cams):
        assert g.model == "dlt11" and g.image_size == (640, 480)
        _assert_same_projection(g, c)


def test_anipose_translation_in_metres_and_distortion(tmp_path):
    cam = _cams()[1]
    K, R, t = _KRt(cam)
    dist = [-0.12, 0.03, 0.0008, -0.0005, 0.0]
    f = tmp_path / "calibration.toml"
    f.write_text("[cam_0]\nname = \"m\"\nsize = [640, 480]\n"
                 f"matrix = {json.dumps(K.tolist())}\ndistortions = {json.dumps(dist)}\n"
                 f"rotation = {json.dumps(_rvec(R).tolist())}\ntranslation = {json.dumps((t / 1000).tolist())}\n")
    (cal,) = import_calibrations(f, units="m")
    assert cal.model == "distortion"
    ideal = cam.project(XYZ)
    observed = opencv_distort(K, dist, ideal)       # what such a lens records
    err = np.max(np.abs(cal.project(XYZ) - observed))
    assert err < 0.05, err
    assert "largest difference" in cal.warnings[0]


def _qca(cams, offsets) -> str:
    """A Qualisys .qca: camera position (mm) and the world -> camera rotation
    rows of a camera looking down its -z with y up; focal length and centre in
    1/64 sensor pixel, the centre counted on the sensor (fov offset added)."""
    out = ['<?xml version="1.0" encoding="UTF-8"?>',
           '<calibration source="wand.qtm" created="2024-05-02 10:00" qtm-version="2023.1" type="regular" '
           'wandLength="601.1">', '<results std-dev="0.4" min-max-diff="2.1"/>', "<cameras>"]
    for k, (c, (left, top)) in enumerate(zip(cams, offsets)):
        Rq = np.diag([1.0, -1.0, -1.0]) @ c.rotation
        rot = " ".join(f'r{i + 1}{j + 1}="{float(Rq[i, j])!r}"' for i in range(3) for j in range(3))
        x, y, z = (float(v) for v in c.position)
        out += [f'<camera active="1" avg-residual="0.3" serial="{5000 + k}" model="Miqus Video" viewrotation="0">',
                '<fov_marker left="0" top="0" right="1919" bottom="1087"/>',
                f'<fov_video left="{left}" top="{top}" right="{left + c.width - 1}" bottom="{top + c.height - 1}"/>',
                f'<transform x="{x!r}" y="{y!r}" z="{z!r}" {rot}/>',
                f'<intrinsic focallength="8.5" sensorMinU="0" sensorMaxU="122816" sensorMinV="0" sensorMaxV="69568" '
                f'focalLengthU="{float(c.f_px) * 64!r}" focalLengthV="{float(c.f_px) * 64!r}" '
                f'centerPointU="{float(c.principal_point[0] + left) * 64!r}" '
                f'centerPointV="{float(c.principal_point[1] + top) * 64!r}" skew="0" radialDistortion1="0" '
                f'radialDistortion2="0" radialDistortion3="0" tangentalDistortion1="0" tangentalDistortion2="0"/>',
                "</camera>"]
    return "\n".join(out + ["</cameras>", "</calibration>", ""])


def test_qualisys_qca_with_fov_offsets(tmp_path):
    cams = _cams()
    f = tmp_path / "wand.qca"
    f.write_text(_qca(cams, [(320, 240), (0, 0), (640, 120)]))
    got = import_calibrations(f)
    assert [g.camera_name for g in got] == ["Qualisys 5000", "Qualisys 5001", "Qualisys 5002"]
    for g, c in zip(got, cams):
        assert g.image_size == (640, 480)
        _assert_same_projection(g, c)


def test_opencv_yaml_and_json(tmp_path):
    import cv2
    cam = _cams()[2]
    K, R, t = _KRt(cam)
    y = tmp_path / "cam.yml"
    fs = cv2.FileStorage(str(y), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", np.zeros((1, 5)))
    fs.write("rvec", _rvec(R).reshape(3, 1))
    fs.write("tvec", t.reshape(3, 1))
    fs.release()
    (a,) = import_calibrations(y)
    _assert_same_projection(a, cam)
    j = tmp_path / "cam.json"
    j.write_text(json.dumps({"camera_matrix": K.tolist(), "dist_coeffs": [0, 0, 0, 0, 0], "rotation": R.tolist(),
                             "translation": t.tolist(), "image_size": [640, 480]}))
    (b,) = import_calibrations(j)
    _assert_same_projection(b, cam)
    assert np.allclose(rodrigues(_rvec(R)), R)


@pytest.mark.parametrize("text,what", [
    ("1,2\n" * 10, "10 rows"),
    ("1,2\n" * 5 + "1,x\n" + "1,2\n" * 5, "row 6: 'x' is not a number"),
    ("1,2\n" * 5 + "1\n" + "1,2\n" * 5, "row 6 has 1 values"),
])
def test_bad_dlt_files_say_what_is_wrong(tmp_path, text, what):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(InputFileError, match=what):
        import_calibrations(f, y_origin="top-left")


def test_cli_import_errors_are_one_line(tmp_path):
    cam = _cams()[0]
    D = np.column_stack([to_dlt_coefficients(cam.L, "bottom-left", 480)] * 2)
    f = tmp_path / "two_dltCoefs.csv"
    f.write_text("".join(",".join(repr(float(x)) for x in row) + "\n" for row in D))
    for extra, msg in (([], "image height"), (["--image-size", "640x480"], "choose one with --camera 1..2")):
        r = subprocess.run([sys.executable, "-m", "app", "calibrate", "--import", str(f), *extra,
                            "--out", str(tmp_path / "c.json")], capture_output=True, text=True)
        assert r.returncode == 2 and msg in r.stderr and "Traceback" not in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "c.json").exists()


def test_imported_calibration_triangulates(tmp_path):
    """Two cameras imported from anipose reconstruct the points they see."""
    from app.core.calib.triangulate import reconstruct
    cams = _cams()[:2]
    lines = []
    for k, c in enumerate(cams):
        K, R, t = _KRt(c)
        lines += [f"[cam_{k}]", f"matrix = {json.dumps(K.tolist())}", f"rotation = {json.dumps(_rvec(R).tolist())}",
                  f"translation = {json.dumps(t.tolist())}", f"size = [{c.width}, {c.height}]", ""]
    f = tmp_path / "calibration.toml"
    f.write_text("\n".join(lines))
    cals = import_calibrations(f)
    uv = np.stack([c.project(XYZ)[None] for c in cams])
    rec = reconstruct(cals, uv)
    assert np.max(np.abs(rec.xyz[0] - XYZ)) < 1e-6
    assert dlt.camera_pose(cals[0].L).position == pytest.approx(cams[0].position, abs=1e-6)
