"""Whole-take throughput: decode + detect + track + reconstruct + angles of a
two-camera 640 × 480 take, against just decoding the same two videos (the
floor, measured in the same run).  Goal: ≥ 0.75× the decode-only throughput.

Run:  python benchmarks/bench_pipeline.py
"""
from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

from app.core.demo_study import _detect_settings, calibrate_demo_cameras
from app.core.pipeline import process_trial
from app.core.runner import build_spec
from app.core.synthetic.demo import generate_demo
from app.core.video import open_video


def decode_only(videos, frames_per_cam) -> float:
    t0 = time.perf_counter()
    for v, n in zip(videos, frames_per_cam):
        s = open_video(v)
        for i in range(n):
            s.frame(i)
        s.close()
    return time.perf_counter() - t0


def main():
    with tempfile.TemporaryDirectory() as d:
        root = Path(d)
        generate_demo(root, n_subjects=1)
        raw = root / "raw"
        man = json.loads((raw / "demo.json").read_text())
        cals = calibrate_demo_cameras(raw, man)
        for take in [t for t in man["takes"] if t["task"] in ("drinking", "spoon")]:
            vids = [raw / v for v in take["videos"]]
            spec = build_spec(cals, vids, str(raw / take["seeds"]), offset=str(take["offset"]),
                              detect_settings=_detect_settings(man))
            n = len(open_video(vids[0]))
            dec = min(decode_only(vids, [n, n]) for _ in range(3))
            best = None
            for _ in range(3):
                t0 = time.perf_counter()
                res = process_trial(spec)
                t = time.perf_counter() - t0
                best = t if best is None else min(best, t)
            S = len(res.frames)
            print(f"{take['id']}: {S} samples × 2 cameras; decode-only {2 * n / dec:7.1f} frames/s, "
                  f"full processing {2 * S / best:7.1f} frames/s; ratio {(2 * S / best) / (2 * n / dec):.2f} "
                  f"(goal ≥ 0.75)")


if __name__ == "__main__":
    main()
