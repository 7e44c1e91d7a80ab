"""Inputs that used to give a wrong number as a right one, now refused in one line (exit 2) or
made right: ``reconstruct`` with the cameras' files in different orders or one file twice; a
calibration image with the other camera's guesses or image; control pixels outside the image;
seeds whose two frames of one camera disagree; a camera that froze for a few frames; frames lost
without a gap in the time stamps.  The takes are rendered from the synthetic arm
(``tests/gui/make_trial.py``) and broken here (docs/CHECKS.md lists each check)."""
from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from app.cli import main

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    """A processed 30-frame take of the fixture (camera 2 three frames early)."""
    from tests.gui.make_trial import build_study
    root = build_study(tmp_path_factory.mktemp("sw"), n_frames=30)
    return {"root": root, "raw": root / "raw" / "S01" / "drinking" / "1", "cal": root / "raw" / "calibration",
            "trial": root / "results" / "S01" / "drinking" / "1"}


def _refused(capsys, argv, *words):
    code = main(argv)
    err = capsys.readouterr().err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for w in words:
        assert w in err, err
    return err


# --------------------------------------------------------------------------- reconstruct
def _reconstruct(t, out, cals=(1, 2), tracks=(1, 2)):
    return ["reconstruct", "--calibration", *[str(t["cal"] / f"camera{c}.json") for c in cals],
            "--points2d", *[str(t["trial"] / f"camera{c}_tracks.csv") for c in tracks], "--out", str(out)]


def test_reconstruct_in_the_right_order_is_written(take, tmp_path, capsys):
    assert main(_reconstruct(take, tmp_path / "p.csv")) == 0
    assert "written" in capsys.readouterr().out


@pytest.mark.parametrize("cals,tracks", [((2, 1), (1, 2)), ((1, 2), (2, 1))])
def test_reconstruct_refuses_cameras_in_different_orders(take, tmp_path, capsys, cals, tracks):
    out = tmp_path / "p.csv"
    _refused(capsys, _reconstruct(take, out, cals, tracks), "different camera orders", "median residual",
             "--calibration and --points2d in the same camera order")
    assert not out.exists()


def test_reconstruct_refuses_one_tracks_file_for_both_cameras(take, tmp_path, capsys):
    out = tmp_path / "p.csv"
    _refused(capsys, _reconstruct(take, out, (1, 2), (1, 1)), "cameras 1 and 2 are given the same 2-D points",
             "the same file twice")
    copy = tmp_path / "copy.csv"
    shutil.copy(take["trial"] / "camera1_tracks.csv", copy)
    argv = _reconstruct(take, out)
    argv[argv.index("--points2d") + 2] = str(copy)
    _refused(capsys, argv, "the same 2-D points as camera1_tracks.csv")
    assert not out.exists()
