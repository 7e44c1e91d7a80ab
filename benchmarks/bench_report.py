"""Report speed: ``armcap report`` of a whole study (the study report and every
trial's report, PDF + HTML), beside the time of reading the study alone
(every trial folder read, nothing drawn) measured in the same run, and the
load average before and after (other programs take the cores from the report).

Three report runs, each a fresh ``armcap report`` process with its own figure
cache (``ARMCAP_FIGURE_CACHE``) in a temporary folder:

* cold — an empty cache: every figure drawn once (shared by the trial and
  the study reports and by the formats);
* again — nothing changed: every report comes from the cache;
* one trial changed — one trial's trial.json rewritten (the same content
  plus a trailing newline, restored afterwards): that trial's figures and
  report and the study report are made again, the rest comes from the cache.

The goal is a lab's re-make, "again" and "one trial changed", under 15 s on
the thesis-sized demo study (``armcap demo --subjects 10``: 41 takes).

Run:  python benchmarks/bench_report.py [--study DIR]   (default: the 10-subject demo in /tmp/armcap-demo10,
      made there first when missing: minutes)
"""
from __future__ import annotations

import argparse
import os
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


def report_run(study: Path, out: Path, cache: Path) -> float:
    env = dict(os.environ, ARMCAP_FIGURE_CACHE=str(cache))
    t0 = time.perf_counter()
    r = subprocess.run(ARMCAP + ["report", str(study), "--out", str(out), "--force"], env=env,
                       capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        sys.exit(f"armcap report failed: {r.stderr.strip()}")
    return dt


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
        cold = report_run(study, out, cache)
        again = report_run(study, out, cache)
        tj = Path(st.task_trials()[0].path) / "trial.json"
        original = tj.read_bytes()
        try:
            tj.write_bytes(original + b"\n")
            changed = report_run(study, out, cache)
        finally:
            tj.write_bytes(original)
    load_after = os.getloadavg()
    n = len(st.trials)
    print(f"study {st.name}: {n} trials, {os.cpu_count()} cores; load average (1 min) {load_before[0]:.2f} before, "
          f"{load_after[0]:.2f} after (other programs' share of the cores slows every line alike)")
    print(f"  reading the study alone         {read_s:7.2f} s   (1.00)")
    for name, t in (("report, cold (empty cache)", cold), ("report again, nothing changed", again),
                    ("report, one trial changed", changed)):
        print(f"  {name:<32}{t:7.2f} s   ({t / read_s:5.2f} × reading)")
    ok = again < GOAL_S and changed < GOAL_S
    print(f"re-make goal < {GOAL_S:.0f} s: {'met' if ok else 'NOT met'} (again {again:.1f} s, one changed "
          f"{changed:.1f} s)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
