"""The engine's sub-commands: calibrate, reconstruct, angles; and their errors."""
from __future__ import annotations

import json

import numpy as np
import pytest

from app.cli import main
from app.core.calib.calibration import Calibration, calibrate
from app.core.files.tables import match_names, read_control_points, read_pixels, read_table
from app.core.synthetic.arm import Subject, markers_from_angles
from app.core.synthetic.cameras import thesis_cameras
from app.core.synthetic.motions import task_motion


def test_calibrate_cube(cube_dir, tmp_path, capsys):
    out = tmp_path / "cam1.json"
    rc = main(["calibrate", "--points", str(cube_dir / "control_points_cm.csv"),
               "--pixels", str(cube_dir / "view1_pixels.csv"), "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0 and "RMS reprojection error: 2.5798 px" in text and "leave-one-out" in text
    assert "c4" in text and "camera position" in text
    cal = Calibration.load(out)
    names, xyz, _ = read_control_points(cube_dir / "control_points_cm.csv")
    pn, uv = read_pixels(cube_dir / "view1_pixels.csv")
    ref = calibrate(names, xyz, uv[match_names(names, pn, "a", "b")])
    np.testing.assert_array_equal(cal.L, ref.L)
    rc = main(["calibrate", "--points", str(cube_dir / "control_points_cm.csv"), "--pixels",
               str(cube_dir / "view1_pixels.csv"), "--model", "distortion", "--terms", "k1",
               "--out", str(tmp_path / "d.json")])
    assert rc == 0 and json.loads((tmp_path / "d.json").read_text())["model"] == "distortion"


def _write(p, text):
    p.write_text(text)
    return p


@pytest.mark.parametrize("content,units,message", [
    ("name,X,Y,Z\na,1,2\n", None, "row 2: 3 fields, the header has 4"),
    ("name,X,Y,Z\na,1,2,abc\n", None, "row 2, column 'Z': 'abc' is not a number"),
    ("name;X;Y;Z\na;1,5;2;3\n", None, "separated by ';'"),
    ('name,X,Y,Z\na,"1,5",2,3\n', None, "comma as decimal mark"),
    ("name,X,Y,Z\na,1,5,2,3\n", None, "comma used as decimal mark"),
    ("name,X,Y,Z\na,0,0,0\nb,10000,0,0\nc,0,5000,0\n", "mm", "spans 10.0 m"),
    ("name,X_cm,Y_cm,Z_cm\na,0,0,0\nb,10,0,0\n", "mm", "header says cm"),
    ("name,U,V,W\na,0,0,0\n", None, "should be X, Y, Z"),
])
def test_bad_control_files(tmp_path, capsys, content, units, message):
    cp = _write(tmp_path / "cp.csv", content)
    px = _write(tmp_path / "px.csv", "name,u_px,v_px\na,1,2\n")
    out = tmp_path / "out.json"
    argv = ["calibrate", "--points", str(cp), "--pixels", str(px), "--out", str(out)]
    if units:
        argv += ["--units", units]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "cp.csv" in err and "Traceback" not in err
    assert not out.exists()


def test_five_points_and_coplanar_refused(tmp_path, capsys):
    cam = thesis_cameras()[0]
    xyz = np.array([[0, 0, 0], [600, 0, 0], [0, 500, 0], [600, 500, 0], [300, 250, 0], [100, 400, 0]], float)
    uv = cam.project(xyz + [100, 100, 0])
    for n, msg in ((5, "5 control points given"), (6, "coplanar")):
        cp = _write(tmp_path / "cp.csv", "name,X,Y,Z\n" + "".join(f"p{i},{x},{y},{z}\n" for i, (x, y, z) in enumerate(xyz[:n])))
        px = _write(tmp_path / "px.csv", "name,u_px,v_px\n" + "".join(f"p{i},{u},{v}\n" for i, (u, v) in enumerate(uv[:n])))
        assert main(["calibrate", "--points", str(cp), "--pixels", str(px), "--out", str(tmp_path / "o.json")]) == 2
        assert msg in capsys.readouterr().err


def test_reconstruct_and_angles_round_trip(tmp_path):
    cams = thesis_cameras()
    subj = Subject()
    P = markers_from_angles(subj, task_motion("spoon", subj))
    names = [f"p{i}" for i in range(8)]
    ctrl = np.array([[x, y, z] for x in (80, 680) for y in (80, 620) for z in (20, 560)], float)
    cal_paths, pt_paths = [], []
    for c, cam in enumerate(cams):
        cal = calibrate(names, ctrl, cam.project(ctrl), image_size=(640, 480))
        cal_paths.append(tmp_path / f"cal{c}.json")
        cal.save(cal_paths[-1])
        uv = cam.project(P)
        rows = ["frame,marker,u_px,v_px"]
        for f in range(len(P)):
            for m in range(7):
                if c == 0 and f == 5 and m == 6:
                    rows.append(f"{f},{m + 1},NaN,NaN")     # a gap in one camera
                else:
                    rows.append(f"{f},{m + 1},{float(uv[f, m, 0])!r},{float(uv[f, m, 1])!r}")
        pt_paths.append(tmp_path / f"pts{c}.csv")
        pt_paths[-1].write_text("\n".join(rows) + "\n")
    out = tmp_path / "points3d.csv"
    assert main(["reconstruct", "--calibration", *map(str, cal_paths), "--points2d", *map(str, pt_paths),
                 "--out", str(out)]) == 0
    t = read_table(out, ["frame", "marker", "X", "Y", "Z", "residual_px", "n_cameras"])
    assert any("units: X, Y, Z in mm" in c for c in t.comments)
    arr = {(int(r[0]), int(r[1])): r for r in t.rows}
    assert arr[(5, 7)][2] == "NaN" and arr[(5, 7)][6] == "1"
    assert float(arr[(10, 4)][2]) == pytest.approx(P[10, 3, 0], abs=1e-3)


def test_angles_cli_racing(racing_c3d, tmp_path, capsys):
    mapping = "1=ScapulaR2,2=ScapulaR3,3=AcromionR,4=LateralEpicondyleR,5=RadialStyloidR,6=UlnarStyloidR,7=GloveR1"
    assert main(["angles", "--c3d", str(racing_c3d), "--map", mapping, "--out", str(tmp_path)]) == 0
    t = read_table(tmp_path / "angles.csv")
    assert t.header[:10] == ["frame", "time_s", "shoulder_phi", "shoulder_theta", "shoulder_psi", "elbow_phi",
                             "elbow_psi", "wrist_phi", "wrist_theta", "wrist_psi"]
    assert "missing" in t.header and len(t.rows) == 700
    assert any("z-x-y" in c for c in t.comments)
    s = read_table(tmp_path / "summary.csv")
    assert s.header[0] == "angles" and len(s.rows) == 8
    assert main(["angles", "--c3d", str(racing_c3d), "--map", mapping.replace("GloveR1", "Nope"),
                 "--out", str(tmp_path / "x")]) == 2
    assert "Nope" in capsys.readouterr().err
