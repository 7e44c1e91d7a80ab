"""Study throughput: trials per minute of ``armcap study process`` on one job, two jobs, one job
per core and a Dask LocalCluster (two worker processes), on a small freshly rendered study
(``--subjects`` subjects × a standard take and three tasks, ``--frames`` frames per take, the
automatic offset).  Each run processes the same study afresh; the files of every run are
checked to be those of the one-job run (one engine, one result).

The pool and the cluster pay a start-up (processes importing the engine) that a short study
does not amortise: the ratio against one job grows with the study.

Run:  python benchmarks/bench_study.py [--subjects 2] [--frames 30]
"""
from __future__ import annotations

import argparse
import filecmp
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.core.study.batch import default_workers  # noqa: E402
from app.workbench.project import Project  # noqa: E402
from app.workbench.study_ops import add_trial, calibrate_session, new_study  # noqa: E402
from app.workbench.study_process import process_trials  # noqa: E402
from tests.core.study_takes import make_calibration, make_take  # noqa: E402

SAME = ("points3d.csv", "angles.csv", "sync.json")


def build(root: Path, subjects: int, frames: int) -> Path:
    cal = make_calibration(root / "cal")
    takes = [make_take(root / k, k, frames=frames, offset=o, seed=o)
             for k, o in (("standard", 2), ("drinking", 3), ("fork", 6), ("spoon", 4))]
    p = new_study(root / "study")
    calibrate_session(p, "day1", 1, cal["images"][0], cal["points"], cal["guesses"][0])
    calibrate_session(p, "day1", 2, cal["images"][1], None, cal["guesses"][1])
    for s in range(1, subjects + 1):
        for t in takes:
            add_trial(p, f"S{s:02d}", t["task"], t["videos"], standard=t["task"] == "standard", session="day1",
                      seeds=t["seeds"])
    p.save()
    return root / "study"


def run(study: Path, **how) -> tuple[float, int]:
    shutil.rmtree(study / "results", ignore_errors=True)
    p = Project.load(study)
    for t in p.trials:
        t.results = None
    t0 = time.perf_counter()
    res = process_trials(p, p.trials, **how)
    dt = time.perf_counter() - t0
    bad = [f"{r.item}: {r.error}" for r in res if not r.ok]
    if bad:
        raise SystemExit("failed: " + "; ".join(bad))
    return dt, len(res)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", type=int, default=2)
    ap.add_argument("--frames", type=int, default=30)
    ap.add_argument("--no-cluster", action="store_true", help="skip the Dask LocalCluster")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        study = build(root, a.subjects, a.frames)
        cores = default_workers()
        runs = [("1 job", {"jobs": 1}), ("2 jobs", {"jobs": 2}), (f"all cores ({cores} jobs)", {"jobs": cores})]
        try:
            import distributed  # noqa: F401
            if not a.no_cluster:
                runs.append(("Dask LocalCluster (2 workers x 1 thread)", {"cluster": "local"}))
        except ImportError:
            print("Dask distributed not installed: pip install 'armcap[cluster]' for the cluster run")
        base = None
        for name, how in runs:
            dt, n = run(study, **how)
            same = ""
            if base is None:
                base = root / "first"
                shutil.copytree(study / "results", base)
                one = dt
            else:
                diff = [f for f in base.rglob("*") if f.name in SAME and not filecmp.cmp(
                    f, study / "results" / f.relative_to(base), shallow=False)]
                same = "  files as 1 job" if not diff else f"  {len(diff)} FILES DIFFER from 1 job"
            print(f"{name:<42} {n} trials in {dt:6.1f} s = {60.0 * n / dt:6.1f} trials/min "
                  f"({one / dt:4.2f}x 1 job){same}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
