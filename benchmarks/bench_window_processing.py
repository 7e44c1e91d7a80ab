"""A first processing in the window against the command line, on the same demo trial.

    python benchmarks/bench_window_processing.py [--rounds 3] [--study DIR] [--trial ID] [--think 3]

Each round, interleaved so that both see the same load on the machine:

* **command line**: ``armcap process`` of the trial in a fresh process, with the
  trial's own inputs (its calibrations, videos, seeds, first frame and detection
  settings), timed from the start of the process to its exit;
* **window**: a fresh process opens the study in the workbench (Qt's offscreen
  platform unless a display is given), shows the trial, waits ``--think``
  seconds (the operator looking at it), then triggers Process ▸ Process trial
  and is timed from that action to the results shown (processing finished, the
  final results on the plots).  The progress bar's values are sampled every
  10 ms of the event loop; the distinct values are counted.

Both write a copy of the study (the demo itself is left as it is).  Printed per
round: both times, the ratio window / command line, the samples and the bar's
distinct values; then the medians.  The command line's time is the floor.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def cli_command(study: Path, trial: str, out: Path) -> list[str]:
    """``armcap process`` with the trial's own inputs, as the window's :func:`trial_spec` takes them."""
    from app.workbench.project import Project
    p = Project.load(study)
    e = p.trial(trial)
    cals = [str(p.path(c)) for c in p.calibration_paths(e)]
    cmd = [sys.executable, "-m", "app", "process", "--calibration", *cals,
           "--video", *[str(v.resolve(p.root)) for v in e.videos], "--seeds", str(p.path(e.seeds)),
           "--out", str(out), "--every", str(e.every)]
    start = e.start_frame if e.start_frame is not None else e.sync_frame
    if start is not None:
        cmd += ["--start-frame", str(start)]
    if e.offset_mode != "auto":
        cmd += ["--offset", ",".join(str(o) for o in e.offsets[1:])]
    if e.detect_settings:
        d = e.detect_settings[0]
        cmd += ["--threshold", str(d["threshold"]), "--min-area", str(d["min_area"]),
                "--max-area", str(d["max_area"])]
    return cmd


def run_cli(study: Path, trial: str, work: Path) -> dict:
    out = work / "cli_out"
    cmd = cli_command(study, trial, out)
    t = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    s = time.perf_counter() - t
    if r.returncode != 0:
        raise SystemExit(f"armcap process failed ({r.returncode}): {r.stderr.strip()[-400:]}")
    first = r.stdout.splitlines()[0] if r.stdout else ""
    return {"seconds": s, "samples": int(first.split()[0]) if first[:1].isdigit() else None}


def run_window(study: Path, trial: str, work: Path, think: float) -> dict:
    env = dict(os.environ)
    if not env.get("DISPLAY"):
        env["QT_QPA_PLATFORM"] = "offscreen"
    env.setdefault("ARMCAP_LOG_DIR", str(work / "logs"))
    env["ARMCAP_RECOVERY_DIR"] = str(work / "recovery")
    r = subprocess.run([sys.executable, __file__, "--window-round", str(study), trial, str(think), str(work)],
                       capture_output=True, text=True, cwd=ROOT, env=env)
    lines = [x for x in r.stdout.splitlines() if x.startswith("{")]
    if r.returncode != 0 or not lines:
        raise SystemExit(f"window round failed ({r.returncode}): {r.stderr.strip()[-800:]}")
    return json.loads(lines[-1])


def window_round(study: Path, trial: str, think: float, work: Path) -> int:
    """In a fresh process: open the study, show the trial, wait ``think`` s, Process; print one JSON line."""
    from PySide6.QtCore import QSettings
    from PySide6.QtWidgets import QApplication
    app = QApplication.instance() or QApplication([])
    from app.widgets.main_window import MainWindow
    t_start = time.perf_counter()
    win = MainWindow(QSettings(str(work / "settings.ini"), QSettings.Format.IniFormat))
    errors: list[str] = []
    win.report_error = lambda *a: errors.append(" ".join(str(x) for x in a[:2]))
    win.ask_save = lambda: "discard"
    win.resize(1600, 960)
    win.show()

    def wait(cond, timeout_s, step=None):
        t = time.perf_counter()
        while not cond():
            app.processEvents()
            if step is not None:
                step()
            if time.perf_counter() - t > timeout_s:
                raise SystemExit(f"timed out; errors: {errors}")
            time.sleep(0.01)

    win.open_path(study, trial)
    wait(lambda: win.state.trial is not None and win.frames_ready(), 120)
    shown = time.perf_counter() - t_start
    t = time.perf_counter()
    wait(lambda: time.perf_counter() - t >= think, think + 5)
    done = {"v": None}
    win.processingFinished.connect(lambda c: done.__setitem__("v", c))
    values: list[int] = []

    def sample_bar():
        v = win.progress.value()
        if win.progress.isVisible() and (not values or values[-1] != v):
            values.append(v)

    t0 = time.perf_counter()
    marks: dict[str, float] = {}

    def mark(name):
        marks.setdefault(name, round(time.perf_counter() - t0, 3))

    win.actions_by_id["process"].trigger()
    w = win._worker
    if w is not None:
        w.trialStarted.connect(lambda *_: mark("engine started"))
        w.progress.connect(lambda _t, d, n: mark("first progress") if n else None)
        w.trialDone.connect(lambda *_: mark("trial done"))
        w.finishedAll.connect(lambda *_: mark("finished"))
    wait(lambda: done["v"] is not None and win.state.results is not None and not win.state.results.live, 600,
         sample_bar)
    app.processEvents()
    seconds = time.perf_counter() - t0
    res = win.state.results
    print(json.dumps({"seconds": seconds, "samples": int(res.n_samples), "bar_values": sorted(set(values)),
                      "shown_s": shown, "marks": marks, "errors": errors}))
    win.shutdown()
    return 0


def main(argv=None) -> int:
    if argv is None and len(sys.argv) > 1 and sys.argv[1] == "--window-round":
        study, trial, think, work = sys.argv[2:6]
        return window_round(Path(study), trial, float(think), Path(work))
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--study", default=None, help="a study folder (default: the demo's first trial, made if needed)")
    ap.add_argument("--trial", default="S01/drinking/1")
    ap.add_argument("--think", type=float, default=3.0,
                    help="seconds between the trial shown and Process pressed (default 3)")
    args = ap.parse_args(argv)
    if args.study:
        src = Path(args.study).expanduser()
    else:
        from app.core.pipeline.demo import ensure_first_trial
        src = ensure_first_trial()
    tmp = Path(tempfile.mkdtemp(prefix="bench_window_processing_"))
    print(f"study {src}, trial {args.trial}; {args.rounds} rounds, interleaved; think {args.think:g} s; "
          f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}")
    rows = []
    try:
        for k in range(args.rounds):
            work = tmp / f"round{k + 1}"
            study = work / "study"
            shutil.copytree(src, study)
            cli = run_cli(study, args.trial, work)
            win = run_window(study, args.trial, work, args.think)
            ratio = win["seconds"] / cli["seconds"]
            rows.append((cli["seconds"], win["seconds"], ratio))
            print(f"round {k + 1}: command line {cli['seconds']:6.2f} s ({cli['samples']} samples) | window "
                  f"{win['seconds']:6.2f} s from Process to the results shown ({win['samples']} samples; trial "
                  f"shown {win['shown_s']:.1f} s after start; bar took {len(win['bar_values'])} distinct values) "
                  f"| window / command line {ratio:.2f}\n         window: {win['marks']}" + (f" | errors: {win['errors']}" if win["errors"] else ""))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    c, w, r = (statistics.median(x) for x in zip(*rows))
    print(f"median: command line {c:.2f} s, window {w:.2f} s, window / command line {r:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
