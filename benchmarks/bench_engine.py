"""Reconstruction + angles for 7 markers × 100,000 frames × 2 cameras.

Prints the time and its ratio to a bare numpy pass over the same arrays (a
floor measured in the same run: one elementwise multiply-add over the 2-D
input plus a reduction, i.e. touching every number once).  Goal: < 0.3 s on
one core.  Run:  python benchmarks/bench_engine.py [--frames N]
"""
from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from app.core.calib.triangulate import reconstruct  # noqa: E402
from app.core.kinematics.angles import joint_angles  # noqa: E402
from app.core.synthetic.arm import Subject, markers_from_angles  # noqa: E402
from app.core.synthetic.cameras import thesis_cameras  # noqa: E402
from app.core.synthetic.motions import task_motion  # noqa: E402


def best_of(fn, n=3):
    t = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        t.append(time.perf_counter() - t0)
    return min(t)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=100_000)
    a = ap.parse_args()
    subj = Subject()
    m = task_motion("drinking", subj)
    P0 = markers_from_angles(subj, m)
    reps = int(np.ceil(a.frames / len(P0)))
    P = np.tile(P0, (reps, 1, 1))[: a.frames]
    cams = thesis_cameras()
    uv = np.stack([c.project(P) for c in cams])
    uv += np.random.default_rng(0).normal(0, 0.1, uv.shape)
    L = [c.L for c in cams]

    floor = best_of(lambda: float((uv * 1.0001 + 0.5).sum()))
    t_rec = best_of(lambda: reconstruct(L, uv))
    rec = reconstruct(L, uv)
    t_ang = best_of(lambda: joint_angles(rec.xyz))
    total = t_rec + t_ang
    print(f"frames: {a.frames} × 7 markers × 2 cameras")
    print(f"bare numpy pass (floor):   {floor * 1e3:8.1f} ms")
    print(f"reconstruction:            {t_rec * 1e3:8.1f} ms")
    print(f"angles (8 rotations+flags):{t_ang * 1e3:8.1f} ms")
    print(f"total:                     {total * 1e3:8.1f} ms   ratio to floor {total / floor:.1f}×   "
          f"goal < 300 ms: {'met' if total < 0.3 else 'NOT met'}")


if __name__ == "__main__":
    main()
