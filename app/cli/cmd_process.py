"""armcap process — a whole take from two videos to trajectories and angles."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def register(sub) -> None:
    p = sub.add_parser("process", help="videos + calibrations + seeds -> 2-D tracks, 3-D points, angles",
                       description="Detect, track (seeded by the operator's labels of the first two sampled "
                       "frames), reconstruct and compute the joint angles of one take.")
    p.add_argument("--calibration", nargs="+", required=True, help="calibration JSON per camera")
    p.add_argument("--video", nargs="+", required=True, help="video per camera, same order")
    p.add_argument("--seeds", required=True, help="seeds CSV camera,frame,marker,u_px,v_px")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--offset", default="auto",
                   help="camera 2 frame = camera 1 frame × RATIO + OFFSET; 'auto' finds it from the start event")
    p.add_argument("--ratio", default=None,
                   help="cameras at different frame rates: camera-2 frames per camera-1 frame (e.g. 2 for 60 "
                        "against 30 frames/s; comma-separated for more cameras); without it they are refused")
    p.add_argument("--every", type=int, default=None, help="process every k-th frame (default: the seeds' spacing)")
    p.add_argument("--threshold", type=int, default=None, help="detection grey threshold 0-255")
    p.add_argument("--detector", choices=["modern", "thesis"], default="modern")
    p.add_argument("--tracker", choices=["assign", "thesis"], default="assign")
    p.add_argument("--m-ratio", type=float, default=1.0 / 3.0)
    p.add_argument("--ruler-mm", type=float, default=None, help="known 5-6 distance, mm")
    p.add_argument("--task-start", type=int, default=None, help="camera-1 frame where the task starts")
    p.add_argument("--task-end", type=int, default=None, help="camera-1 frame where the task ends")
    p.add_argument("--standard", nargs="*", default=None, help="standard-position videos, one per camera")
    p.add_argument("--standard-seeds", default=None)
    p.add_argument("--standard-offset", default=None, help="offset for the standard take (default: as --offset)")
    p.set_defaults(func=run)


def run(args) -> int:
    from app.core.errors import ArmcapError
    from app.core.pipeline import write_trial
    from app.core.runner import run_take, standard_deviation_offset

    if len(args.video) != len(args.calibration):
        raise ArmcapError(f"{len(args.video)} videos but {len(args.calibration)} calibrations")
    offset_std = None
    if args.standard:
        if not args.standard_seeds:
            raise ArmcapError("--standard needs --standard-seeds")
        offset_std = standard_deviation_offset(args.calibration, args.standard, args.standard_seeds,
                                               offset=args.standard_offset or args.offset, every=None,
                                               threshold=args.threshold, m_ratio=args.m_ratio, ratio=args.ratio)
    last = [-1]

    def progress(done, total):
        pct = int(100 * done / max(total, 1))
        if pct != last[0] and sys.stderr.isatty():
            print(f"\rprocessing {done}/{total} samples", end="", file=sys.stderr)
            last[0] = pct

    res = run_take(args.calibration, args.video, args.seeds, offset=args.offset, every=args.every,
                   threshold=args.threshold, detector=args.detector, tracker=args.tracker, m_ratio=args.m_ratio,
                   ruler_mm=args.ruler_mm, standard_offset=offset_std, progress=progress,
                   task_start=args.task_start, task_end=args.task_end, ratio=args.ratio)
    out = write_trial(res, args.out)
    n = len(res.frames)
    ok = np.isfinite(res.rec.xyz[..., 0])
    ratios = f", frame ratios {res.spec.ratios}" if res.spec.ratios else ""
    print(f"{n} samples (camera-1 frames {res.frames[0]}..{res.frames[-1]}, every {res.spec.every}); offsets "
          f"{res.spec.offsets} ({res.spec.sync.get('method', 'manual')}){ratios}")
    print(f"3-D points: {int(ok.sum())} of {ok.size}; median residual "
          f"{np.nanmedian(res.rec.residual_px):.3f} px; label swaps fixed: {len(res.swaps_fixed)}")
    for k, v in res.unpaired.items():
        if v:
            print(f"{k}: {len(v)} frame(s) with no partner in the other camera: {v[:10]}{' ...' if len(v) > 10 else ''}")
    print(f"written: {Path(out)}/ (trial.json, camera*_tracks.csv, points3d.csv, angles.csv, summary.csv, sync.json)")
    return 0
