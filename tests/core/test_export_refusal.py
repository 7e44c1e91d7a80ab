"""An export over an existing export is refused once for the folder, before any trial is exported."""
from __future__ import annotations

import subprocess
import sys

from tests.core.fixtures_results import build_study


def test_export_over_an_export_says_the_refusal_once(tmp_path):
    study = tmp_path / "study"
    build_study(study, n_subjects=2, tasks=("drinking",))
    out = tmp_path / "export"
    cmd = [sys.executable, "-m", "app", "export", str(study), "--format", "csv", "--out", str(out)]
    assert subprocess.run(cmd, capture_output=True, text=True).returncode == 0
    before = {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()}
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "already exists; add --force to replace the earlier export" in lines[0]
    assert "[1/" not in r.stdout                      # no trial was exported (nor said to be)
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*") if p.is_file()} == before
    # another format is not refused: the earlier export's csv files are kept beside it
    r = subprocess.run(cmd[:-4] + ["--format", "c3d", "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
