"""The demo's first trial on a fresh install is processed with the compiled kernels run as
plain Python (app/cli/demo_first.py: compiling them costs ~20 s, a short take runs in seconds
without): the files must be the same bytes as with the compiled kernels."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_plain_python_kernels_give_the_same_files(tmp_path):
    sys.path.insert(0, str(ROOT))
    from app.cli.demo_first import child_env
    from tests.gui.make_trial import build_study

    root = build_study(tmp_path / "s", n_frames=45, process=False)
    raw = root / "raw" / "S01" / "drinking" / "1"
    cal = root / "raw" / "calibration"
    outs = {}
    for jit in ("0", "1"):
        env = child_env() if jit == "1" else {k: v for k, v in os.environ.items() if k != "NUMBA_DISABLE_JIT"}
        out = tmp_path / f"out{jit}"
        cmd = [sys.executable, "-m", "app", "process", "--calibration", str(cal / "camera1.json"),
               str(cal / "camera2.json"), "--video", str(raw / "camera1.avi"), str(raw / "camera2.avi"),
               "--seeds", str(raw / "seeds.csv"), "--out", str(out)]
        r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr
        outs[jit] = out
    assert child_env()["NUMBA_DISABLE_JIT"] == "1" or "NUMBA_DISABLE_JIT" in os.environ
    for name in ("points3d.csv", "angles.csv", "camera1_tracks.csv", "camera2_tracks.csv"):
        assert (outs["0"] / name).read_bytes() == (outs["1"] / name).read_bytes(), name
