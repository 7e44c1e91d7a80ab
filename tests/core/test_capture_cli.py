"""armcap capture: a take recorded from a rendered scene with --simulate processes to the scene's own
3-D points; bad input is one line each (exit 2)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from app.cli import main
from tests.core.study_takes import make_calibration, make_take
from tests.core.test_capture import FillingDisk


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    root = tmp_path_factory.mktemp("capture_lab")
    cal = make_calibration(root / "in")
    take = make_take(root / "take", frames=30)
    study = root / "lab"
    assert main(["study", "new", str(study)]) == 0
    for c in (1, 2):
        assert main(["study", "calibrate", str(study), "--session", "day1", "--camera", str(c), "--image",
                     str(cal["images"][c - 1]), "--points", str(cal["points"]), "--guess",
                     str(cal["guesses"][c - 1])]) == 0
    return {"study": study, "take": take, "root": root}


def points(folder):
    from app.core.files.tables import read_table
    return np.array([[float(x) for x in r] for r in read_table(folder / "points3d.csv").rows])


def test_a_simulated_take_processes_to_the_scenes_own_points(lab, capsys):
    study, take = lab["study"], lab["take"]
    v1, v2 = (str(v) for v in take["videos"])
    assert main(["study", "add", str(study), "--subject", "S01", "--task", "drinking", "--video", v1, v2,
                 "--session", "day1", "--seeds", str(take["seeds"])]) == 0
    code = main(["capture", "--simulate", v1, v2, "--study", str(study), "--subject", "S01", "--task", "drinking",
                 "--session", "day1", "--seeds", str(take["seeds"]), "--codec", "ffv1", "--no-process"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "recorded S01/drinking/2" in out and "dropped by the camera: 0; by armcap: 0" in out
    folder = study / "recordings" / "S01" / "drinking" / "2"
    t = json.loads((folder / "take.json").read_text())
    assert [c["frames"] for c in t["cameras"]] == [30, 31] and t["offset"]["from_hand_jerk"] == take["offset"]
    assert main(["study", "process", str(study)]) == 0
    own, recorded = points(study / "results" / "S01/drinking/1"), points(study / "results" / "S01/drinking/2")
    assert own.shape == recorded.shape and own.shape[0] > 100
    assert np.array_equal(np.isnan(own), np.isnan(recorded))
    assert np.allclose(own, recorded, equal_nan=True, atol=1e-9)


def one_line(capsys, argv) -> str:
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def test_a_camera_that_is_not_there(lab, capsys):
    err = one_line(capsys, ["capture", "--camera", "57", "58", "--study", str(lab["study"]), "--subject", "S01",
                            "--task", "fork", "--add-subject"])
    assert "camera 57: not there" in err and "--list" in err


def test_the_same_camera_named_twice(lab, capsys):
    err = one_line(capsys, ["capture", "--camera", "0", "0", "--study", str(lab["study"]), "--subject", "S01",
                            "--task", "fork", "--add-subject"])
    assert "camera 0: named twice" in err
    v = str(lab["take"]["videos"][0])
    err = one_line(capsys, ["capture", "--simulate", v, v, "--study", str(lab["study"]), "--subject", "S01",
                            "--task", "fork", "--add-subject"])
    assert "named twice" in err


def test_a_subject_or_task_the_study_does_not_have(lab, capsys):
    v1, v2 = (str(v) for v in lab["take"]["videos"])
    err = one_line(capsys, ["capture", "--simulate", v1, v2, "--study", str(lab["study"]), "--subject", "S99",
                            "--task", "drinking"])
    assert "subject 'S99' is not in the study" in err and "--add-subject" in err
    err = one_line(capsys, ["capture", "--simulate", v1, v2, "--study", str(lab["study"]), "--subject", "S99",
                            "--task", "juggling", "--add-subject"])
    assert "task 'juggling' is not one of the study's tasks" in err and "--add-task" in err
    assert not (lab["study"] / "recordings" / "S99").exists()


class FakeCapture:
    """A device that gives 640x480 at 30 frames/s whatever it is asked."""

    def isOpened(self):
        return True

    def set(self, *_):
        return True

    def read(self):
        return True, np.zeros((480, 640, 3), np.uint8)

    def get(self, prop):
        import cv2
        return {cv2.CAP_PROP_FPS: 30.0, cv2.CAP_PROP_EXPOSURE: -1}.get(prop, 0.0)

    def getBackendName(self):
        return "FAKE"

    def release(self):
        pass


def test_a_camera_that_cannot_give_the_size_or_rate(lab, capsys, monkeypatch):
    import app.core.capture.opencv_camera as oc
    monkeypatch.setattr(oc, "_open", lambda dev: FakeCapture())
    base = ["capture", "--camera", "0", "1", "--study", str(lab["study"]), "--subject", "S01", "--task", "fork",
            "--add-subject"]
    err = one_line(capsys, base + ["--size", "1280x1024"])
    assert "camera 0: cannot give 1280x1024 (it gives 640x480 at 30 frames/s)" in err
    err = one_line(capsys, base + ["--fps", "60"])
    assert "camera 0: cannot give 60 frames/s at 640x480 (it gives 30)" in err
    err = one_line(capsys, base + ["--size", "big"])
    assert "--size 'big'" in err


def test_a_disk_that_fills_mid_take(lab, capsys):
    from app.cli.cmd_capture import record
    from app.core.capture.simulated import SimulatedCamera
    from app.workbench.capture_session import CaptureTake
    from app.workbench.project import Project
    p = Project.load(lab["study"])
    take = CaptureTake(p, "S01", "spoon", session="day1", codec="ffv1")
    srcs = [SimulatedCamera(v) for v in lab["take"]["videos"]]
    for s in srcs:
        s.open()
    assert record(take, srcs, None, process=True, open_file=FillingDisk(150_000)) == 2
    cap = capsys.readouterr()
    err = cap.err.strip()
    assert len(err.splitlines()) == 1 and "No space left on device" in err and "the frames written are kept" in err
    assert "recorded S01/spoon/1" in cap.out
    p = Project.load(lab["study"])
    e = p.trial("S01/spoon/1")                          # what was written is in the study
    t = json.loads((lab["study"] / "recordings/S01/spoon/1/take.json").read_text())
    assert t["stopped"].startswith("error:") and 0 < min(c["frames"] for c in t["cameras"]) < 30
    assert e.results is None


def test_list_says_plainly_when_there_are_no_cameras(capsys, monkeypatch):
    import app.core.capture.opencv_camera as oc
    monkeypatch.setattr(oc, "list_cameras", lambda max_index=8: [])
    assert main(["capture", "--list"]) == 0
    assert capsys.readouterr().out.startswith("no cameras found")


def test_the_reference_marker_is_stored_with_the_sessions_calibration_and_checked_by_default(lab, capsys):
    from app.core.calib.calibration import Calibration
    from app.workbench.capture_session import session_checkers
    from app.workbench.project import Project
    study = lab["study"]
    cal_paths = [study / "calibration" / "day1" / f"camera{c}.json" for c in (1, 2)]
    cals = [Calibration.load(p) for p in cal_paths]
    k = len(cals[0].point_names) - 1                   # a control marker stands in for the room's fixed marker
    at = [c.uv[k] for c in cals]
    near = [f"{u + 4:.1f},{v - 3:.1f}" for u, v in at]  # the operator's click, a few pixels off
    base = ["capture", "--study", str(study), "--session", "day1"]
    assert main(base + ["--reference-marker", *near]) == 0
    out = capsys.readouterr().out
    assert "camera 1: reference marker at" in out and "stored in camera1.json" in out
    for p, uv in zip(cal_paths, at):
        ref = Calibration.load(p).reference_marker
        assert np.hypot(*(np.array(ref["uv_px"]) - uv)) < 0.3 and ref["image"].startswith("calib")
    chk = session_checkers(Project.load(study), "day1", 2, 7)
    assert [c.reference_uv for c in chk] == [tuple(Calibration.load(p).reference_marker["uv_px"]) for p in cal_paths]
    import cv2
    img = cv2.imread(str(lab["root"] / "in" / "calib1.png"), cv2.IMREAD_GRAYSCALE)
    assert chk[0].check(img).reference_ok
    moved = chk[0].check(np.roll(img, 5, axis=1))        # the camera bumped 5 px
    assert not moved.reference_ok and "5.0 px from its place at calibration" in moved.reference_line
    assert "bumped" in moved.reference_line
    # bad input: one line each, the calibrations unchanged
    before = [p.read_bytes() for p in cal_paths]
    err = one_line(capsys, base + ["--reference-marker", "3,3", "5,5"])
    assert "camera 1: no marker within 24 px of (3, 3) in calib1.png" in err
    err = one_line(capsys, base + ["--reference-marker", "12;4"])
    assert "--reference-marker '12;4': give U,V pixels" in err
    err = one_line(capsys, base[:3] + ["--reference-marker", *near])
    assert "give --session" in err
    err = one_line(capsys, ["capture", "--study", str(study), "--session", "day9", "--reference-marker", *near])
    assert "camera 1: session 'day9' has no calibration of this camera yet" in err
    v1, v2 = (str(v) for v in lab["take"]["videos"])
    err = one_line(capsys, base + ["--simulate", v1, v2, "--subject", "S01", "--task", "fork", "--reference-marker", *near])
    assert "give it with --still" in err
    assert [p.read_bytes() for p in cal_paths] == before


def test_still_frames_calibrate_the_session_and_keep_the_reference_marker(lab, capsys):
    from app.core.calib.calibration import Calibration
    study, cal = lab["study"], make_calibration(lab["root"] / "in2", seed=1)
    first = Calibration.load(study / "calibration" / "day1" / "camera1.json")
    near = []
    for c in (1, 2):
        u, v = Calibration.load(study / "calibration" / "day1" / f"camera{c}.json").uv[0]
        near.append(f"{u - 2:.1f},{v + 2:.1f}")
    argv = ["capture", "--simulate", *(str(v) for v in cal["videos"]), "--study", str(study), "--session", "day2",
            "--still", "--guess", *(str(g) for g in cal["guesses"]), "--points", str(cal["points"])]
    err = one_line(capsys, argv + ["--reference-marker", near[0]])
    assert "--reference-marker: 1 given for 2 cameras" in err
    assert main(argv + ["--reference-marker", *near]) == 0
    out = capsys.readouterr().out
    assert "calibration image" in out and "(calibrated)" in out and "stored in camera2.json" in out
    for c in (1, 2):
        now = Calibration.load(study / "calibration" / "day2" / f"camera{c}.json")
        assert now.reference_marker["image"] == f"still_camera{c}.png"
        assert np.hypot(*(np.array(now.reference_marker["uv_px"]) - now.uv[0])) < 0.3
    again = Calibration.load(study / "calibration" / "day2" / "camera1.json")   # the same camera, from its still
    assert np.abs(again.project(first.xyz) - first.project(first.xyz)).max() < 0.2
