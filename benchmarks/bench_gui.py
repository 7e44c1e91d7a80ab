"""Workbench responsiveness, offscreen (QT_QPA_PLATFORM=offscreen).

    python benchmarks/bench_gui.py [--study DIR] [--steps 200]

1. Frame-step latency: a key press (→) to both 640 × 480 views showing the
   new frame *and* repainted, p50 / p95 — cached (the loaders' prefetch had
   time to fill the frames around the cursor) and uncached (caches cleared
   before every press, so each step decodes two frames).  Floor: decoding
   one frame with a bare ``VideoSource.frame`` in this run (sequential and
   after a seek); the ratios are printed.
2. Largest event-loop stall while a trial is processed (live plots on): a
   QTimer ticking every 5 ms records the gaps; floor: the same timer with
   the window idle.
3. Start-up time to a shown frame: ``armcap gui STUDY --screenshot`` in a
   fresh process (imports, window, trial, both frames, PNG), and in-process
   from ``MainWindow()`` to both frames shown.

Goals (issue): step p95 < 30 ms; stall < 50 ms.  ``--study`` defaults to a
study built here with the GUI tests' fixture (one take, 117 + 115 frames);
the demo study works too (``--study ~/.local/share/armcap/demo-v1-0-3``; it is
copied first, since processing writes results).
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402


def pct(a, q):
    return float(np.percentile(np.asarray(a, float), q)) if len(a) else float("nan")


def wait(app, cond, timeout_s=10.0):
    t0 = time.perf_counter()
    while not cond():
        app.processEvents()
        if time.perf_counter() - t0 > timeout_s:
            raise TimeoutError("condition not met")
        time.sleep(0.0005)


def decode_floor(video: Path, n: int = 60):
    from app.core.video.source import open_video
    src = open_video(video, cache_size=2)
    seq = []
    for i in range(1, min(n, src.n_frames - 1)):
        t = time.perf_counter()
        src.frame(i)
        seq.append(time.perf_counter() - t)
    rng = np.random.default_rng(0)
    jump = []
    for i in rng.integers(0, src.n_frames, n):
        t = time.perf_counter()
        src.frame(int(i))
        jump.append(time.perf_counter() - t)
    src.close()
    return 1000 * float(np.median(seq)), 1000 * float(np.median(jump))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--study", default=None)
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--no-startup", action="store_true", help="skip the fresh-process start-up measurement")
    args = ap.parse_args(argv)

    tmp = tempfile.TemporaryDirectory(prefix="bench_gui_")
    os.environ.setdefault("ARMCAP_LOG_DIR", tmp.name)
    if args.study:                                  # a copy: processing writes its results
        import shutil
        study = Path(tmp.name) / "study"
        shutil.copytree(Path(args.study).expanduser(), study)
    else:
        from tests.gui.make_trial import build_study
        t = time.perf_counter()
        study = build_study(Path(tmp.name) / "study")
        print(f"fixture study built in {time.perf_counter() - t:.1f} s: {study}")

    from PySide6.QtCore import QElapsedTimer, QSettings, Qt, QTimer
    from PySide6.QtTest import QTest
    from PySide6.QtWidgets import QApplication

    app = QApplication.instance() or QApplication([])
    from app.widgets.main_window import MainWindow

    settings = QSettings(str(Path(tmp.name) / "settings.ini"), QSettings.Format.IniFormat)
    t0 = time.perf_counter()
    win = MainWindow(settings)
    win.report_error = lambda *a: print("error:", *a[:2], file=sys.stderr)
    win.ask_save = lambda: "discard"
    win.resize(1600, 960)
    win.show()
    win.open_path(study)
    wait(app, lambda: win.state.trial is not None and win.frames_ready(), 60)
    startup_inproc = time.perf_counter() - t0
    trial = win.state.trial
    tl = trial.timeline
    w, h = trial.sources[0].width, trial.sources[0].height
    print(f"trial {trial.id}: {tl.n_frames} frames, {w}x{h}, offsets {tl.offsets}")

    def repaint():
        for v in win.views:
            v.graphics.viewport().repaint()

    def step_latency(clear: bool, n: int):
        lat = []
        lo, hi = max(tl.first, 0), tl.last - tl.offsets[1] - 2
        win.state.set_frame(lo)
        wait(app, win.frames_ready)
        for k in range(n):
            if win.state.frame >= hi:
                win.state.set_frame(lo)
                wait(app, win.frames_ready)
            if clear:
                for ld in win.loaders:
                    ld.clear_cache()
            else:                                   # let the prefetch fill the frames ahead
                f1 = win.state.frame + 1
                wait(app, lambda: all(ld.cached(tl.own_frame(c, f1)) for c, ld in enumerate(win.loaders)))
            target = win.state.frame + 1
            t = time.perf_counter()
            QTest.keyClick(win, Qt.Key.Key_Right)
            wait(app, lambda: win.state.frame == target and win.frames_ready())
            repaint()
            lat.append(1000 * (time.perf_counter() - t))
        return lat

    step_latency(False, 10)                         # warm up
    cached = step_latency(False, args.steps)
    uncached = step_latency(True, max(30, args.steps // 3))
    seq_ms, jump_ms = decode_floor(trial.videos[0])
    print("\n1. frame step (key press -> both views updated and repainted)")
    print(f"   floor: bare decode of one {w}x{h} frame {seq_ms:.2f} ms sequential, {jump_ms:.2f} ms after a seek")
    for name, lat in (("cached", cached), ("uncached", uncached)):
        p50, p95 = pct(lat, 50), pct(lat, 95)
        print(f"   {name:<8} p50 {p50:6.2f} ms  p95 {p95:6.2f} ms  max {max(lat):6.2f} ms  "
              f"(p95 = {p95 / seq_ms:.1f}x one sequential decode; goal p95 < 30 ms: "
              f"{'met' if p95 < 30 else 'NOT met'})")

    # 2. stalls
    def gaps_during(seconds=None, until=None):
        gaps, et = [], QElapsedTimer()
        tick = QTimer()
        tick.setTimerType(Qt.TimerType.PreciseTimer)
        tick.setInterval(5)
        et.start()
        tick.timeout.connect(lambda: gaps.append(et.restart()))
        tick.start()
        t = time.perf_counter()
        while True:
            app.processEvents()
            time.sleep(0.001)
            if seconds is not None and time.perf_counter() - t > seconds:
                break
            if until is not None and until():
                break
        tick.stop()
        return np.asarray(gaps[1:], float)

    idle = gaps_during(seconds=1.5)
    done = {"v": False}
    win.processingFinished.connect(lambda _c: done.__setitem__("v", True))
    t = time.perf_counter()
    win.process_current()
    busy = gaps_during(until=lambda: done["v"])
    proc_s = time.perf_counter() - t
    n_samples = win.state.results.n_samples if win.state.results is not None else 0
    print("\n2. event-loop gaps (QTimer every 5 ms)")
    print(f"   idle window:        max {idle.max():5.1f} ms  p99 {pct(idle, 99):5.1f} ms")
    print(f"   while processing:   max {busy.max():5.1f} ms  p99 {pct(busy, 99):5.1f} ms  "
          f"({n_samples} samples in {proc_s:.2f} s, live plots on; max/idle max = {busy.max() / idle.max():.1f}; "
          f"goal < 50 ms: {'met' if busy.max() < 50 else 'NOT met'})")
    if win.errors:
        print("   errors:", win.errors)
    win.shutdown()
    win.close()

    # 3. start-up
    print("\n3. start-up to a shown frame")
    print(f"   in-process (MainWindow() -> both frames shown): {startup_inproc:.2f} s")
    if not args.no_startup:
        env = {**os.environ, "QT_QPA_PLATFORM": "offscreen"}
        floor_t = time.perf_counter()
        subprocess.run([sys.executable, "-c", "import PySide6.QtWidgets, pyqtgraph, numpy, av, cv2"], env=env,
                       check=True)
        floor = time.perf_counter() - floor_t
        t = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "app", "gui", str(study), "--screenshot",
                            str(Path(tmp.name) / "startup.png")], env=env, capture_output=True, text=True)
        total = time.perf_counter() - t
        ok = "ok" if r.returncode == 0 else f"failed: {r.stderr.strip()[-200:]}"
        print(f"   fresh process 'armcap gui STUDY --screenshot': {total:.2f} s ({ok}); floor: importing Qt, "
              f"pyqtgraph, numpy, PyAV, OpenCV alone {floor:.2f} s (ratio {total / floor:.1f})")
    tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
