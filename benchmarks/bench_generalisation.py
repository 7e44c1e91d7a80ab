"""The generalisation set (issue 10): takes the tracker was never tuned on.

Renders the fixed set (one take per variant of
:data:`app.core.synthetic.generalisation.VARIANTS`, fixed seeds) plus
``--fresh N`` takes with random seeds, processes each with the true camera
offset and sampling step from its take.json, once with the default tracker
and once with the thesis tracker, and prints one row per take: label
exchanges left, 3-D RMS (mm), worst angle RMS (°), missing 3-D points (%),
3-D points without a camera frame.  A take the pipeline refuses shows the
refusal in its row.

Run:  python benchmarks/bench_generalisation.py [--variants a,b] [--fresh N] [--out DIR]
                                                [--paired-seeds] [--detail] [--json FILE]

``--seeds auto``: no operator seeds - the markers are identified on the first frames both cameras
recorded (app/core/ident/auto.py, no template), each take's row says identified / refused / wrong
(a seed more than 3 px from its marker's true projection, or nearer another's) and the
identification's time, then the accuracy figures as with the operator's seeds.

``--paired-seeds`` (diagnostic) seeds on the frames that pair with camera 1's
first frames (seeds_paired.csv) instead of each video's own first two frames.
"""
from __future__ import annotations

import argparse
import json
import secrets
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from app.core.errors import ArmcapError  # noqa: E402
from app.core.ident.auto import IdentificationRefused  # noqa: E402
from app.core.pipeline.runner import run_take  # noqa: E402
from app.core.synthetic.generalisation import VARIANTS, fixed_set, make_take, take_inputs
from app.core.synthetic.generalisation_score import BARS, evaluate, failures


def auto_verdict(folder: Path, res) -> str:
    """identified / wrong: the automatic seeds against the true projections."""
    import numpy as np
    t = np.load(folder / "truth.npz")
    for f in res.ident["seeds"]["frames"]:
        for c, own in enumerate(f["own_frames"]):
            tr = t[f"uv{c + 1}_px"][own]
            uv = np.asarray(res.spec.cameras[c].seeds)[list(res.spec.cameras[c].seed_frames).index(own)]
            d = np.linalg.norm(uv[:, None] - tr[None], axis=-1)
            if (d.argmin(axis=1) != np.arange(len(uv))).any() or (np.diag(d) > 3.0).any():
                return "wrong"
    return "identified"


def identify_time(folder: Path) -> float:
    """Seconds to identify the take's first frames (the offset known)."""
    from app.core.calib.calibration import Calibration
    from app.core.ident.auto import first_paired_frame, identify_take
    from app.core.ident.markerset import default_set
    kw = take_inputs(folder)
    k = int(kw["offset"])
    cals = [Calibration.load(c) for c in kw["calibrations"]]
    g0 = first_paired_frame([0, k])
    t0 = time.perf_counter()
    identify_take(cals, kw["videos"], default_set(), [0, k], [g0, g0 + int(kw["every"])], m_ratio=kw["m_ratio"])
    return time.perf_counter() - t0


def score_take(folder: Path, tracker: str, paired: bool, auto: bool = False) -> dict:
    kw = take_inputs(folder, paired=paired)
    if auto:
        kw["seeds"] = "auto"
    t0 = time.perf_counter()
    try:
        res = run_take(kw.pop("calibrations"), kw.pop("videos"), kw.pop("seeds"), tracker=tracker, **kw)
    except IdentificationRefused as err:
        return {"error": str(err), "auto": "refused", "process_s": time.perf_counter() - t0}
    except ArmcapError as err:
        return {"error": str(err), "process_s": time.perf_counter() - t0}
    except Exception as err:  # a crash of the pipeline is reported, not fatal to the benchmark
        return {"error": f"{type(err).__name__}: {err}", "process_s": time.perf_counter() - t0}
    s = evaluate(folder, res)
    s["process_s"] = time.perf_counter() - t0
    if auto:
        s["auto"] = auto_verdict(folder, res)
    s["fails"] = failures(s)
    return s


def _cells(s: dict) -> str:
    if "error" in s:
        return f"REFUSED: {s['error']}"
    if "auto" in s:
        return f"{s['auto']:<10} " + _plain(s)
    return _plain(s)


def _plain(s: dict) -> str:
    f = lambda x, d: "-" if x is None else f"{x:.{d}f}"  # noqa: E731
    mark = "ok" if not s["fails"] else "FAIL"
    return (f"{s['exchanges']:5d} {f(s['rms_3d_mm'], 3):>7} {f(s['worst_angle_rms_deg'], 3):>7} "
            f"{s['missing_pct']:6.2f} {s['points_without_frame']:5d} {mark:>4}")


HEAD = f"{'exch':>5} {'3D mm':>7} {'ang °':>7} {'miss%':>6} {'nofr':>5} {'bar':>4}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--variants", help="comma-separated variants (default: all)")
    ap.add_argument("--fresh", type=int, default=0, help="also N takes with random seeds (random variants)")
    ap.add_argument("--no-fixed", action="store_true", help="only the fresh takes")
    ap.add_argument("--take", action="append", default=[], metavar="VARIANT:SEED",
                    help="also this take (repeatable): run a fresh seed of an earlier run again")
    ap.add_argument("--out", help="keep the takes in this folder (default: a temporary one)")
    ap.add_argument("--paired-seeds", action="store_true",
                    help="diagnostic: seeds on the frames that pair with camera 1's first frames")
    ap.add_argument("--seeds", choices=["natural", "auto"], default="natural",
                    help="auto: no operator seeds, the markers identified on the first frames")
    ap.add_argument("--trackers", default="assign,thesis", help="trackers to compare (default assign,thesis)")
    ap.add_argument("--detail", action="store_true", help="print where the exchanges are")
    ap.add_argument("--json", help="write every score to this file")
    a = ap.parse_args(argv)
    names = a.variants.split(",") if a.variants else list(VARIANTS)
    unknown = [n for n in names if n not in VARIANTS]
    if unknown:
        ap.error(f"unknown variant(s) {', '.join(unknown)}; choose from {', '.join(VARIANTS)}")
    takes = [] if a.no_fixed else [(v, s) for v, s in fixed_set() if v in names]
    for _ in range(a.fresh):
        seed = secrets.randbelow(2 ** 31)
        takes.append((names[seed % len(names)], seed))
    for t in a.take:
        variant, _, seed = t.partition(":")
        if variant not in VARIANTS or not seed.isdigit():
            ap.error(f"--take {t}: give VARIANT:SEED, VARIANT one of {', '.join(VARIANTS)}")
        takes.append((variant, int(seed)))
    trackers = a.trackers.split(",")
    tmp = None
    if a.out:
        root = Path(a.out)
    else:
        tmp = tempfile.TemporaryDirectory(prefix="armcap-gen-")
        root = Path(tmp.name)
    print(f"generalisation set: {len(takes)} takes, seeds {'paired (diagnostic)' if a.paired_seeds else 'natural'}"
          f"; bars: exchanges {BARS['exchanges']}, 3-D <= {BARS['rms_3d_mm']} mm, angles <= "
          f"{BARS['angle_rms_deg']}°, missing <= {BARS['missing_pct']} %, points without frame 0")
    print("(cal: the 3-D RMS of the true projections through the take's calibrations, the floor no tracker "
          "removes; exch: label exchanges left; nofr: 3-D points without a camera frame)")
    print(f"{'variant':<14} {'seed':>10} {'off':>4} {'rend s':>6} {'cal mm':>6} | "
          + " | ".join(f"{t:^38}" for t in trackers))
    print(f"{'':<14} {'':>10} {'':>4} {'':>6} {'':>6} | " + " | ".join(f"{HEAD:<38}" for _ in trackers))
    all_scores = []
    try:
        for variant, seed in takes:
            folder = root / f"{variant}-{seed}"
            t0 = time.perf_counter()
            take = make_take(variant, seed, folder)
            rend = time.perf_counter() - t0
            scores = {t: score_take(folder, t, a.paired_seeds, a.seeds == "auto") for t in trackers}
            ident_s = identify_time(folder) if a.seeds == "auto" else None
            floors = [s.get("rms_3d_floor_mm") for s in scores.values() if s.get("rms_3d_floor_mm") is not None]
            floor = f"{floors[0]:6.3f}" if floors else f"{'-':>6}"
            print(f"{variant:<14} {seed:>10} {take['offset']:>4} {rend:6.1f} {floor} | "
                  + " | ".join(f"{_cells(scores[t]):<38}" for t in trackers), flush=True)
            if ident_s is not None:
                print(f"    identification of the first frames: {ident_s:.3f} s "
                      f"({'under' if ident_s < 0.5 else 'OVER'} 0.5 s)", flush=True)
            if a.detail:
                for t in trackers:
                    s = scores[t]
                    if "error" not in s and s["fails"]:
                        print(f"    {t}: {'; '.join(s['fails'])}")
                        for d in s["exchange_detail"][:6]:
                            print(f"      camera {d['camera']} frame {d['frame']} (cam-1 {d['frame1']}): marker "
                                  f"{d['marker']} labelled {d['d_own_px']} px from its own, "
                                  f"{d['d_nearest_px']} px from marker {d['nearest']}")
            all_scores.append({"variant": variant, "seed": seed, "offset": take["offset"], "render_s": rend,
                               "scores": scores})
    finally:
        if tmp is not None:
            tmp.cleanup()
    if a.json:
        Path(a.json).write_text(json.dumps(all_scores, indent=1, default=str) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
