"""armcap demo — generate the demo study and process it headless."""
from __future__ import annotations

import json
import sys
from pathlib import Path


def register(sub) -> None:
    p = sub.add_parser("demo", help="generate the bundled demo study and process it, printing the accuracy",
                       description="Renders the thesis set-up (two cameras 40° apart, calibration frame, "
                       "subjects performing the standard position and the three feeding tasks), processes every "
                       "take as an operator would and prints the errors against the generator's truth.")
    p.add_argument("--out", default=None, help="folder (default: the user data folder cache)")
    p.add_argument("--subjects", type=int, default=3,
                   help="number of synthetic subjects, each with a standard-position take and the task takes "
                        "(default 3)")
    p.add_argument("--seed", type=int, default=0,
                   help="random seed of the subjects' body sizes, motions and image noise: the same seed "
                        "makes the same study (default 0)")
    p.add_argument("--compare-thesis", action="store_true",
                   help="also run the thesis detector and predictor on the same takes")
    p.set_defaults(func=run)


def run(args) -> int:
    from app.core.pipeline.demo import process_demo, summarise_accuracy
    from app.core.synthetic.demo import ensure_demo, generate_demo

    def progress(done, total):
        if sys.stderr.isatty():
            print(f"\r{done}/{total}", end="", file=sys.stderr)

    if args.out:
        root = Path(generate_demo(args.out, n_subjects=args.subjects, seed=args.seed, progress=progress))
    else:
        root = Path(ensure_demo(n_subjects=args.subjects, seed=args.seed, progress=progress))
    print(f"demo raw data: {root / 'raw'}")

    def on_take(take_id, acc):
        a = max(acc["angle_rms_deg"].values()) if acc.get("angle_rms_deg") else float("nan")
        line = (f"  {take_id:<18} 3-D RMS {acc['rms_3d_mm']:.3f} mm  5-6 RMS {acc['ruler_rms_pct']:.3f}% "
                f"(max {acc['ruler_max_abs_pct']:.3f}%)  worst angle RMS {a:.3f} deg  gaps {acc['gaps']}  "
                f"offset {acc['offset_found']} (true {acc['offset_true']})")
        if "thesis_method" in acc and acc["thesis_method"].get("rms_3d_mm") is not None:
            t = acc["thesis_method"]
            line += f"\n  {'':<18} thesis method: 3-D RMS {t['rms_3d_mm']:.3f} mm, gaps {t['gaps']}"
        print(line, flush=True)

    study = process_demo(root, root, progress=progress, compare_thesis=args.compare_thesis, on_take=on_take)
    acc = json.loads((study / "accuracy.json").read_text())
    s = summarise_accuracy(acc)
    print(f"worst over the {s['takes']} takes: 3-D RMS {s['rms_3d_mm_worst']:.3f} mm, 5-6 distance RMS "
          f"{s['ruler_rms_pct_worst']:.3f}% (max {s['ruler_max_abs_pct_worst']:.3f}%), angle RMS "
          f"{max(s['angle_rms_deg_worst'].values()):.3f} deg; 3-D points in frames a camera did not record: "
          f"{s['points_without_camera_frame']}; offsets found: {s['offsets_right']}/{s['takes']}")
    print(f"study: {study / 'study.json'}; results: {study / 'results'}; accuracy: {study / 'accuracy.json'}")
    return 0
