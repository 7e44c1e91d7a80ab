"""Reading processed trial / study folders back, and every export format's round trip."""
from __future__ import annotations

import csv
import shutil
from pathlib import Path

import numpy as np
import pytest

from app.core.calib.triangulate import reconstruct
from app.core.errors import ArmcapError, InputFileError
from app.core.formats import export as X
from app.core.formats.trial_folder import open_input, read_angles, read_points3d, read_study, read_tracks, read_trial
from tests.core.fixtures_results import FILL_MARKER7, GAP_MARKER4, build_study

CSV_TOL = 6e-5          # 4 decimals in the CSVs


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("study")
    built = build_study(d, n_subjects=2, tasks=("drinking", "fork"))
    return d, built


@pytest.fixture(scope="module")
def trial(study_dir):
    d, _ = study_dir
    return read_trial(d / "results" / "S01" / "drinking" / "1")


@pytest.fixture
def trial_copy(study_dir, tmp_path):
    d, _ = study_dir
    dst = tmp_path / "trial"
    shutil.copytree(d / "results" / "S01" / "drinking" / "1", dst)
    return dst


# --------------------------------------------------------------------------
# reading back
# --------------------------------------------------------------------------
def test_read_trial_matches_the_source(study_dir, trial):
    _, built = study_dir
    b = built["S01/drinking/1"]
    assert np.array_equal(trial.frames, b.frames)
    assert np.array_equal(np.isnan(trial.points), np.isnan(b.P))
    np.testing.assert_allclose(trial.points, b.P, atol=CSV_TOL, equal_nan=True)
    assert np.array_equal(trial.filled, b.filled)
    assert b.gap_samples == GAP_MARKER4 and b.fill_samples == FILL_MARKER7
    for i in b.gap_samples:                          # camera 1 lost marker 4: no 3-D point, one camera
        assert np.isnan(trial.points[i, 3]).all() and trial.n_cameras[i, 3] == 1
        assert trial.angles.missing[i] and np.isnan(trial.angles["elbow_phi"][i])
    assert trial.filled[list(FILL_MARKER7), 6].all() and trial.angles.filled[list(FILL_MARKER7)].all()
    assert trial.angles.convention == "thesis" and trial.angles.columns[4] == "elbow_psi"
    assert abs(trial.angles.m_ratio - 1 / 3) < 1e-9
    assert trial.angles_corrected is not None and trial.angles_corrected.offset.shape == (8,)
    ok = ~trial.angles.missing
    np.testing.assert_allclose((trial.angles.values - trial.angles_corrected.values)[ok],
                               np.broadcast_to(trial.angles_corrected.offset, (ok.sum(), 8)),
                               atol=2e-3)                   # offsets are given to 3 decimals
    assert len(trial.tracks) == 2 and trial.offsets == [0, 3]
    assert np.array_equal(trial.tracks[1].frames, trial.frames + 3)
    assert trial.tracks[1].status[FILL_MARKER7[0], 6] == "filled"
    assert trial.sync["method"] == "auto" and len(trial.calibrations) == 2
    assert trial.summary and trial.summary[0]["angles"] == "raw"
    s, e = trial.window()
    assert trial.angle_frames[s] >= trial.meta["start_frame"] and trial.angle_frames[e] <= trial.meta["end_frame"]


def test_read_study(study_dir):
    d, built = study_dir
    st = read_study(d)
    assert [t.id for t in st.trials] == list(built)
    assert st.tasks == ["drinking", "fork"] and st.subjects == ["S01", "S02"]
    assert st.ref("S02/fork/1").standard == "S02/standard/1"
    assert [t.task for t in st.task_trials()] == ["drinking", "fork", "drinking", "fork"]
    kind, obj = open_input(d / "study.json")
    assert kind == "study" and obj.path == d
    kind, obj = open_input(d / "results" / "S01" / "fork" / "1")
    assert kind == "trial" and obj.id == "S01/fork/1"
    with pytest.raises(InputFileError, match="no trial 'S09/fork/1'"):
        st.ref("S09/fork/1")


def test_optional_files_may_be_absent(trial_copy, tmp_path):
    for name in ("camera1_tracks.csv", "camera2_tracks.csv", "sync.json", "angles_corrected.csv", "summary.csv",
                 "calibration1.json", "calibration2.json"):
        (trial_copy / name).unlink()
    t = read_trial(trial_copy)
    assert t.tracks == [] and t.sync is None and t.angles_corrected is None and t.summary is None
    assert t.calibrations == [] and t.offsets == [0, 3]        # offsets from trial.json
    out = tmp_path / "out"
    written = X.export_trial(t, out, ["csv", "c3d", "trc", "dltdv"])
    names = {p.name for p in written}
    assert "camera1_points2d.csv" not in names and "angles_corrected.csv" not in names
    assert "S01_drinking_1_dltcoefs.csv" not in names and "S01_drinking_1_xypts.csv" in names


def test_truncated_angles_named(trial_copy):
    p = trial_copy / "angles.csv"
    text = p.read_text()
    p.write_text(text[: len(text) - 40])            # cut inside the last row
    with pytest.raises(InputFileError) as e:
        read_trial(trial_copy)
    assert str(p) in str(e.value) and "fields" in str(e.value)
    lines = text.splitlines(keepends=True)
    p.write_text("".join(lines[:-5]))               # cut at a row boundary
    with pytest.raises(InputFileError, match="trial.json lists") as e:
        read_trial(trial_copy)
    assert str(p) in str(e.value)
    p.write_text("".join(ln for ln in lines if ln.startswith("#")))
    with pytest.raises(InputFileError, match="no header line") as e:
        read_trial(trial_copy)


def test_truncated_points_and_json_named(trial_copy):
    p = trial_copy / "points3d.csv"
    lines = p.read_text().splitlines(keepends=True)
    p.write_text("".join(lines[:-3]))               # the last frame lacks 3 of its 7 markers
    with pytest.raises(InputFileError, match="marker rows") as e:
        read_trial(trial_copy)
    assert str(p) in str(e.value)
    tj = trial_copy / "trial.json"
    tj.write_text(tj.read_text()[:50])
    with pytest.raises(InputFileError, match="not valid JSON") as e:
        read_trial(trial_copy)
    assert str(tj) in str(e.value)


def test_missing_files_named(tmp_path, trial_copy):
    with pytest.raises(InputFileError, match="no study.json here: not a study folder") as e:
        read_study(tmp_path)
    assert str(e.value).startswith(str(tmp_path))
    with pytest.raises(InputFileError, match="no study.json"):
        open_input(tmp_path)
    (trial_copy / "angles.csv").unlink()
    with pytest.raises(InputFileError, match="angles file not found") as e:
        read_trial(trial_copy)
    assert str(trial_copy / "angles.csv") in str(e.value)


# --------------------------------------------------------------------------
# exports: round trips
# --------------------------------------------------------------------------
def test_csv_round_trip(trial, tmp_path):
    written = X.export_csv(trial, tmp_path)
    assert {p.name for p in written} >= {"camera1_points2d.csv", "camera2_points2d.csv", "points3d.csv",
                                          "angles.csv", "angles_corrected.csv", "ranges.csv"}
    fr, xyz, res, ncam, filled, comments = read_points3d(tmp_path / "points3d.csv")
    assert np.array_equal(fr, trial.frames) and np.array_equal(filled, trial.filled)
    np.testing.assert_allclose(xyz, trial.points, atol=CSV_TOL, equal_nan=True)
    assert np.array_equal(ncam, trial.n_cameras)
    assert any("units: X, Y, Z in mm" in c for c in comments)
    af, ts, ang, comments = read_angles(tmp_path / "angles.csv")
    np.testing.assert_allclose(ang.values, trial.angles.values, atol=CSV_TOL, equal_nan=True)
    assert np.array_equal(ang.flags_table(), trial.angles.flags_table())
    assert any(c.startswith("convention: thesis") for c in comments)
    _, _, corr, _ = read_angles(tmp_path / "angles_corrected.csv")
    np.testing.assert_allclose(corr.offset, trial.angles_corrected.offset)
    for t in trial.tracks:
        back = read_tracks(tmp_path / f"camera{t.camera}_points2d.csv", t.camera)
        assert np.array_equal(back.frames, t.frames)
        np.testing.assert_allclose(back.uv, t.uv, atol=6e-4, equal_nan=True)
        assert np.array_equal(back.status, t.status)
    assert "camera-1 frame + 3" in (tmp_path / "camera2_points2d.csv").read_text()
    rows = list(csv.reader([ln for ln in (tmp_path / "ranges.csv").read_text().splitlines()
                            if not ln.startswith("#")]))
    assert rows[0][:2] == ["angles", "rotation"] and {r[0] for r in rows[1:]} == {"raw", "corrected"}


def test_c3d_round_trip(trial, tmp_path):
    import ezc3d

    from app.core.formats.c3d import read_c3d
    p = X.export_c3d(trial, tmp_path / "t.c3d")
    c = ezc3d.c3d(str(p))
    pt = c["parameters"]["POINT"]
    assert [s.strip() for s in pt["LABELS"]["value"]] == [str(k) for k in range(1, 8)]
    assert pt["DESCRIPTIONS"]["value"][2].strip() == "shoulder"
    assert pt["UNITS"]["value"][0].strip() == "mm"
    assert float(pt["RATE"]["value"][0]) == pytest.approx(trial.fps / trial.every)
    assert c["data"]["analogs"].size == 0
    back = read_c3d(p)
    np.testing.assert_allclose(back.points_mm, trial.points, atol=1e-3, equal_nan=True)   # float32
    res = np.asarray(c["data"]["meta_points"]["residuals"])[0].T               # (F, 7)
    gap = np.isnan(trial.points[..., 0])
    assert np.all(res[gap] == -1)
    assert np.all(res[trial.filled] == 0)
    meas = ~gap & ~trial.filled
    scale = abs(float(pt["SCALE"]["value"][0]))
    assert np.all(res[meas] > 0)
    np.testing.assert_allclose(res[meas], np.maximum(trial.residual_px[meas], scale), atol=scale / 2 + 1e-6)
    fi, fm = X.read_c3d_filled(p)
    ti, tm = np.nonzero(trial.filled)
    assert np.array_equal(fi, ti) and np.array_equal(fm, tm + 1)
    frames = np.asarray(c["parameters"]["ARMCAP"]["FRAMES"]["value"]).astype(int)
    assert np.array_equal(frames, trial.frames)


def _drop_sample(trial, k):
    """A trial with sample k unprocessed (as if that frame was skipped)."""
    import copy
    from dataclasses import replace
    keep = np.arange(len(trial.frames)) != k
    a = trial.angles
    ang = replace(a, values=a.values[keep], gimbal=a.gimbal[keep], degenerate=a.degenerate[keep],
                  missing=a.missing[keep], filled=a.filled[keep])
    t = copy.copy(trial)
    t.frames, t.points, t.residual_px = trial.frames[keep], trial.points[keep], trial.residual_px[keep]
    t.n_cameras, t.filled = trial.n_cameras[keep], trial.filled[keep]
    t.angle_frames, t.time_s, t.angles = trial.angle_frames[keep], trial.time_s[keep], ang
    t.angles_corrected = None
    return t


def test_trc_round_trip_and_uniform_grid(trial, tmp_path):
    p = X.export_trc(trial, tmp_path / "t.trc")
    lines = p.read_text().splitlines()
    assert lines[0].split("\t")[:3] == ["PathFileType", "4", "(X/Y/Z)"]
    assert lines[1].split("\t") == ["DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units", "OrigDataRate",
                                    "OrigDataStartFrame", "OrigNumFrames"]
    d = X.read_trc(p)
    assert float(d.header["DataRate"]) == pytest.approx(trial.fps / trial.every)
    assert float(d.header["CameraRate"]) == pytest.approx(trial.fps)
    assert d.header["Units"] == "mm" and int(d.header["NumMarkers"]) == 7
    assert d.markers == X.TRC_NAMES and " " not in "".join(d.markers)
    assert np.array_equal(d.frame_numbers, np.arange(1, len(trial.frames) + 1))
    np.testing.assert_allclose(d.xyz, trial.points, atol=1e-5, equal_nan=True)
    np.testing.assert_allclose(d.time_s, trial.time_s, atol=1e-4)    # angles.csv: 4 decimals
    assert "NaN" in p.read_text()
    # a skipped frame stays a row of the uniform grid, with no data
    t2 = _drop_sample(trial, 10)
    d2 = X.read_trc(X.export_trc(t2, tmp_path / "t2.trc"))
    assert len(d2.frame_numbers) == len(trial.frames) and np.isnan(d2.xyz[10]).all()
    np.testing.assert_allclose(d2.xyz[11], trial.points[11], atol=1e-5)
    m = X.read_mot(X.export_mot(t2, tmp_path / "t2.mot"))
    assert m.data[10, m.columns.index("missing")] == 1 and np.isnan(m.data[10, 1])


def test_mot_round_trip(trial, tmp_path):
    p = X.export_mot(trial, tmp_path / "a.mot")
    lines = p.read_text().splitlines()
    assert lines[0] == "a" and "endheader" in lines
    m = X.read_mot(p)
    assert m.header["inDegrees"] == "yes" and m.header["version"] == "1"
    assert int(m.header["nRows"]) == len(trial.frames) and int(m.header["nColumns"]) == len(m.columns)
    assert m.columns[0] == "time" and m.columns[1:9] == trial.angles.columns
    np.testing.assert_allclose(m.data[:, 1:9], trial.angles.values, atol=1e-5, equal_nan=True)
    np.testing.assert_array_equal(m.data[:, 9:].astype(int), trial.angles.flags_table())
    mc = X.read_mot(X.export_mot(trial, tmp_path / "c.mot", corrected=True))
    np.testing.assert_allclose(mc.data[:, 1:9], trial.angles_corrected.values, atol=1e-5, equal_nan=True)


def _read_plain_csv(path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return rows[0], np.array([[float(c) for c in r] for r in rows[1:]])


def test_dltdv_round_trip(trial, tmp_path):
    written = X.export_dltdv(trial, tmp_path)
    pre = tmp_path / "S01_drinking_1_"
    h, xy = _read_plain_csv(f"{pre}xypts.csv")
    assert h[:4] == ["pt1_cam1_X", "pt1_cam1_Y", "pt1_cam2_X", "pt1_cam2_Y"] and len(h) == 28
    N = int(trial.frames.max()) + 1
    assert xy.shape == (N, 28)                              # one row per video frame
    h3, xyz = _read_plain_csv(f"{pre}xyzpts.csv")
    assert h3[:3] == ["pt1_X", "pt1_Y", "pt1_Z"] and xyz.shape == (N, 21)
    hr, res = _read_plain_csv(f"{pre}xyzres.csv")
    assert hr[0] == "pt1_dltres" and res.shape == (N, 7)
    ho, offs = _read_plain_csv(f"{pre}offsets.csv")
    assert ho == ["cam1_offset", "cam2_offset"] and offs.shape == (N, 2) and np.all(offs == [0, 3])
    assert "NaN" in Path(f"{pre}xypts.csv").read_text()
    coefs = np.loadtxt(f"{pre}dltcoefs.csv", delimiter=",")
    assert coefs.shape == (11, 2)
    # 3-D rows = camera-1 frames; unprocessed frames NaN
    np.testing.assert_allclose(xyz[trial.frames].reshape(-1, 7, 3), trial.points, atol=1e-5, equal_nan=True)
    others = np.setdiff1d(np.arange(N), trial.frames)
    assert np.isnan(xyz[others]).all() and np.isnan(xy[others]).all()
    # 2-D back to armcap pixels: u = X - 1, v = H - Y
    H = trial.image_sizes[0][1]
    xy4 = xy.reshape(N, 7, 2, 2)
    for t in trial.tracks:
        c = t.camera - 1
        uv = t.at_camera1_frames(trial.frames, trial.offsets[c])
        back = np.stack([xy4[trial.frames, :, c, 0] - 1.0, H - xy4[trial.frames, :, c, 1]], axis=-1)
        np.testing.assert_allclose(back, uv, atol=1e-5, equal_nan=True)
    # DLTdv's own reconstruction from its pixels and coefficients gives xyzpts
    uvd = np.stack([xy4[trial.frames, :, 0], xy4[trial.frames, :, 1]])        # (C, F, 7, 2)
    rec = reconstruct([coefs[:, 0], coefs[:, 1]], uvd)
    np.testing.assert_allclose(rec.xyz, trial.points, atol=5e-3, equal_nan=True)   # 2-D files: 3 decimals
    assert len(written) == 6


def test_overwrite_needs_permission(trial, tmp_path):
    X.export_trial(trial, tmp_path, ["c3d", "trc"])
    before = (tmp_path / "S01_drinking_1.trc").read_bytes()
    with pytest.raises(ArmcapError, match="S01_drinking_1.c3d already exists") as e:
        X.export_trial(trial, tmp_path, ["c3d", "trc"])
    assert "overwrite" in str(e.value)
    X.export_csv(trial, tmp_path / "csv")
    with pytest.raises(ArmcapError, match="camera1_points2d.csv already exists"):
        X.export_csv(trial, tmp_path / "csv")
    X.export_trial(trial, tmp_path, ["c3d", "trc"], overwrite=True)
    assert (tmp_path / "S01_drinking_1.trc").read_bytes() == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")        # no temp files left
                and p.name != ".armcap-run.json"]                               # (the run's manifest)
    with pytest.raises(ArmcapError, match="unknown export format"):
        X.export_trial(trial, tmp_path, ["xls"])


def test_cli_export_study_in_parallel(study_dir, tmp_path, capsys):
    from app.cli import main
    d, built = study_dir
    out = tmp_path / "exp"
    assert main(["export", str(d), "--format", "c3d,csv", "--out", str(out), "--jobs", "2"]) == 0
    for tid in built:
        s, task, k = tid.split("/")
        assert (out / s / task / k / f"{s}_{task}_{k}.c3d").exists()
    assert (out / "tables" / "table_4_1_task_ranges_raw.csv").exists()
    # again: the whole export refused (exit 2) in one line naming a file, the folder as it was
    before = {q: q.read_bytes() for q in out.rglob("*") if q.is_file()}
    assert main(["export", str(d), "--format", "c3d", "--out", str(out), "--jobs", "1"]) == 2
    err = capsys.readouterr().err
    assert ".c3d already exists; add --force" in err and len(err.strip().splitlines()) == 1
    assert {q: q.read_bytes() for q in out.rglob("*") if q.is_file()} == before
    one = tmp_path / "one"
    args = ["export", str(d), "--format", "trc", "--out", str(one), "--trial", "S01/fork/1"]
    assert main(args) == 0 and (one / "S01_fork_1.trc").exists() and (one / "S01_fork_1.mot").exists()
    assert main(args + ["--force"]) == 0
    assert main(["export", str(d / "nope"), "--format", "c3d", "--out", str(out)]) == 2
