"""Report speed: ``armcap report`` of a whole study (the study report and every
trial's report, PDF + HTML), beside the time of reading the study alone
(every trial folder read, nothing drawn) measured in the same run, and the
load average before and after (other programs take the cores from the report).

Three report runs, each a fresh ``armcap report`` process with its own figure
cache (``ARMCAP_FIGURE_CACHE``) in a temporary folder:

* cold — an empty cache: every figure drawn once (shared by the trial and
  the study reports and by the formats);
* again — nothing changed: every report comes from the cache;
* one trial changed — an operator's edit of one trial, saved as the
  window's Save writes it (:func:`app.core.pipeline.edited_trial.write_edited_trial`):
  the hand marker (7) taken out of the last quarter of its samples and the
  angles recomputed, so its ranges and every study table they enter change
  (the trial folder is restored afterwards).  That trial's figures and
  report are made again, and the study report's pages that show its numbers;
  the rest comes from the cache.

The goal is a lab's re-make, "again" and "one trial changed", under 15 s on
the thesis-sized demo study (``armcap demo --subjects 10``: 41 takes).

Run:  python benchmarks/bench_report.py [--study DIR]   (default: the 10-subject demo in /tmp/armcap-demo10,
      made there first when missing: minutes)

Each run's figure-cache size is printed too (the cache's limit: ``ARMCAP_FIGURE_CACHE_MB``), and each
run's line the 1-minute load average before and after it.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.core.formats.trial_folder import read_study  # noqa: E402
from app.core.report.study_report import load_study_trials  # noqa: E402

GOAL_S = 15.0
ARMCAP = [sys.executable, "-m", "app"]


LOADS: dict[str, tuple[float, float]] = {}      # run -> the 1-minute load average before and after it


def report_run(study: Path, out: Path, cache: Path, name: str) -> float:
    env = dict(os.environ, ARMCAP_FIGURE_CACHE=str(cache))
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    r = subprocess.run(ARMCAP + ["report", str(study), "--out", str(out), "--force"], env=env,
                       capture_output=True, text=True)
    dt = time.perf_counter() - t0
    LOADS[name] = (load0, os.getloadavg()[0])
    if r.returncode != 0:
        sys.exit(f"armcap report failed: {r.stderr.strip()}")
    return dt


def edit_trial(folder: Path) -> None:
    """The hand marker (7) out of the last quarter of the trial's samples, the
    angles recomputed from the points left, written back as the window's Save does."""
    import dataclasses

    import numpy as np

    from app.core.formats.trial_folder import read_trial
    from app.core.kinematics.angles import apply_deviation, joint_angles
    from app.core.pipeline.edited_trial import read_saved, write_edited_trial
    t = read_trial(folder, tracks=False, calibrations=False)
    saved = read_saved(folder)
    xyz = saved.rec.xyz.copy()
    xyz[len(xyz) - len(xyz) // 4:, 6] = np.nan
    rec = dataclasses.replace(saved.rec, xyz=xyz)
    ang = joint_angles(xyz, t.m_ratio, t.angles.convention)
    corr = apply_deviation(ang, saved.corrected.offset) if saved.corrected is not None else None
    write_edited_trial(folder, t.frames, t.fps, [None] * len(t.offsets),
                       dataclasses.replace(saved, rec=rec, angles=ang, corrected=corr),
                       note={"bench_report": "hand marker out of the last quarter"})


def cache_mb(cache: Path) -> float:
    return sum(p.stat().st_size for p in cache.rglob("*") if p.is_file()) / 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--study", default="/tmp/armcap-demo10", help="a processed study folder")
    args = ap.parse_args()
    study = Path(args.study)
    if not (study / "study.json").is_file():
        print(f"making the 10-subject demo study in {study} (minutes, once) …", flush=True)
        subprocess.run(ARMCAP + ["demo", "--subjects", "10", "--out", str(study)], check=True,
                       stdout=subprocess.DEVNULL)
    st = read_study(study)
    load_before = os.getloadavg()
    t0 = time.perf_counter()
    load_study_trials(st)
    read_s = time.perf_counter() - t0
    with tempfile.TemporaryDirectory(prefix="bench-report-") as tmp:
        tmp = Path(tmp)
        cache, out = tmp / "cache", tmp / "report"
        cold = report_run(study, out, cache, "cold")
        size_cold = cache_mb(cache)
        again = report_run(study, out, cache, "again")
        folder = Path(st.task_trials()[0].path)
        backup = tmp / "trial-backup"
        shutil.copytree(folder, backup)
        try:
            edit_trial(folder)
            changed = report_run(study, out, cache, "changed")
        finally:
            shutil.rmtree(folder)
            shutil.copytree(backup, folder)
        size_changed = cache_mb(cache)
    load_after = os.getloadavg()
    n = len(st.trials)
    print(f"study {st.name}: {n} trials, {os.cpu_count()} cores; load average (1 min) {load_before[0]:.2f} before, "
          f"{load_after[0]:.2f} after (other programs' share of the cores slows every line alike)")
    print(f"  reading the study alone         {read_s:7.2f} s   (1.00)")
    for name, run, t in (("report, cold (empty cache)", "cold", cold),
                         ("report again, nothing changed", "again", again),
                         ("report, one trial changed", "changed", changed)):
        before, after = LOADS[run]
        print(f"  {name:<32}{t:7.2f} s   ({t / read_s:5.2f} × reading)   load {before:.2f} → {after:.2f}")
    print(f"  figure cache: {size_cold:.0f} MB after the cold run, {size_changed:.0f} MB after the last "
          f"(edited trial: {st.task_trials()[0].id})")
    ok = again < GOAL_S and changed < GOAL_S
    print(f"re-make goal < {GOAL_S:.0f} s: {'met' if ok else 'NOT met'} (again {again:.1f} s, one changed "
          f"{changed:.1f} s)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
