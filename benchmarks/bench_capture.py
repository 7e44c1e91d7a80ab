"""Recording two simulated cameras: frames dropped by armcap, preview rate, CPU per camera, write
throughput against the disk's (measured in the same run).

    python benchmarks/bench_capture.py                 # 60 s per case (the issue's figure)
    python benchmarks/bench_capture.py --seconds 10    # shorter, on a shared machine

For 640 × 480 and 1280 × 1024, at 30 and 60 frames/s, each codec (FFV1 in MKV, MJPG in AVI): two
simulated cameras (frames in memory: grey noise with bright markers, looped) are recorded through
:class:`app.core.capture.recorder.Recorder` while a preview thread runs the live checks on each
camera's newest frame.  Each camera is written by its own process (frames handed through shared
memory); "CPU/cam" counts this program and the writer processes.  "dropped" = frames armcap lost:
"full" its ring full (the writer fell 2 s behind) plus "late" frames the simulated camera dropped
because its reading thread was starved for longer than the driver's 4-frame buffer (a real camera
would drop those too).  Other programs running on the machine take CPU from the writers: the load
average is printed before and after.
"""
from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import threading
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.core.capture.checks import LiveChecker  # noqa: E402
from app.core.capture.recorder import Recorder  # noqa: E402
from app.core.capture.simulated import SimulatedCamera  # noqa: E402


def clip(w: int, h: int, n: int = 30, seed: int = 0) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        img = np.clip(rng.normal(35, 3, (h, w)), 0, 255).astype(np.uint8)
        for m in range(7):
            cv2.circle(img, (int(w * (0.2 + 0.1 * m)), int(h * (0.3 + 0.02 * ((i + m) % 10)))), max(4, w // 80), 235, -1)
        out.append(img)
    return out


def cpu_s() -> float:
    """CPU seconds of this program and of its writer processes that have ended (each case's end
    waits for them), user + system."""
    return sum(r.ru_utime + r.ru_stime for r in (resource.getrusage(resource.RUSAGE_SELF),
                                                  resource.getrusage(resource.RUSAGE_CHILDREN)))


def disk_mb_s(folder: Path, seconds: float = 1.5) -> float:
    """The disk's sequential write rate (fsync'd), the floor the recording is compared with."""
    block = os.urandom(8 << 20)
    p = folder / "disk_probe.bin"
    t0, n = time.perf_counter(), 0
    with open(p, "wb") as f:
        while time.perf_counter() - t0 < seconds:
            f.write(block)
            n += len(block)
        f.flush()
        os.fsync(f.fileno())
    dt = time.perf_counter() - t0
    p.unlink()
    return n / dt / 1e6


def case(w, h, fps, codec, seconds, folder) -> dict:
    frames = [clip(w, h, seed=0), clip(w, h, seed=1)]
    srcs = [SimulatedCamera(frames=f, fps=fps, loop=True) for f in frames]
    for s in srcs:
        s.open()
    checkers = [LiveChecker(c + 1, 7) for c in range(2)]
    previews = [0]
    stop = threading.Event()

    def preview():
        while not stop.is_set():
            for s, ch in zip(srcs, checkers):
                if s.latest is not None:
                    ch.check(s.latest.image)
            previews[0] += 1
            stop.wait(1 / 7.0)
    ru0, t0 = cpu_s(), time.perf_counter()
    rec = Recorder(srcs, folder, codec=codec)
    th = threading.Thread(target=preview, daemon=True)
    th.start()
    while rec.elapsed_s < seconds and not rec.error:
        time.sleep(0.1)
    rec.stop()
    stop.set()
    th.join()
    for s in srcs:
        s.stop()
    dt = time.perf_counter() - t0
    cpu = (cpu_s() - ru0) / dt
    expect = int(seconds * fps)
    got = [c.stats.frames for c in rec.cameras]
    return {"frames": got, "expected": expect,
            "armcap_dropped": sum(c.stats.armcap_dropped + c.stats.n_camera_dropped for c in rec.cameras),
            "ring_full": sum(c.stats.armcap_dropped for c in rec.cameras),
            "reader_late": sum(s.late_dropped for s in srcs),
            "preview_hz": previews[0] / dt, "cpu_per_camera": cpu / 2,
            "mb_s": sum(c.stats.bytes for c in rec.cameras) / dt / 1e6, "error": rec.error}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=60.0, help="seconds per case (default 60)")
    ap.add_argument("--sizes", nargs="+", default=["640x480", "1280x1024"])
    ap.add_argument("--fps", nargs="+", type=float, default=[30.0, 60.0])
    ap.add_argument("--codecs", nargs="+", default=["mjpg", "ffv1"])
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_capture_") as tmp:
        tmp = Path(tmp)
        disk = disk_mb_s(tmp)
        print(f"disk: {disk:.0f} MB/s sequential (fsync'd); {os.cpu_count()} cores; {args.seconds:g} s per case; "
              f"load average {os.getloadavg()[0]:.1f}")
        print(f"{'case':<28}{'frames/cam':>12}{'dropped':>9}{'(full':>6}{'late)':>6}{'preview/s':>11}{'CPU/cam':>9}"
              f"{'MB/s':>8}{'of disk':>9}")
        for size in args.sizes:
            w, h = (int(x) for x in size.split("x"))
            for fps in args.fps:
                for codec in args.codecs:
                    r = case(w, h, fps, codec, args.seconds, tmp / f"{size}_{fps:g}_{codec}")
                    name = f"2 x {size} @ {fps:g} {codec}"
                    print(f"{name:<28}{min(r['frames']):>7}/{r['expected']:<4}{r['armcap_dropped']:>9}{r['ring_full']:>6}{r['reader_late']:>6}"
                          f"{r['preview_hz']:>11.1f}{r['cpu_per_camera']:>8.0%}{r['mb_s']:>8.1f}"
                          f"{r['mb_s'] / disk:>9.1%}" + (f"  {r['error']}" if r["error"] else ""), flush=True)
                    for p in (tmp / f"{size}_{fps:g}_{codec}").glob("*"):
                        p.unlink()
    print(f"load average at the end {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
