"""armcap angles — the eight joint rotations from a C3D recording."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from app.core.formats.c3d import map_markers, parse_marker_map, read_c3d
from app.core.formats.results import write_angles, write_summary
from app.core.kinematics.angles import apply_deviation, initial_deviation, joint_angles
from app.core.study.ranges import trial_ranges


def register(sub) -> None:
    p = sub.add_parser("angles", help="joint angles from 3-D markers in a C3D file",
                       description="Shoulder (3), elbow (2) and wrist (3) rotations, thesis convention "
                       "by default, from the seven mapped markers.")
    p.add_argument("--c3d", required=True, help="C3D file with 3-D markers")
    p.add_argument("--map", required=True, help="which file label is each marker: 1=LABEL,2=LABEL,...,7=LABEL")
    p.add_argument("--m-ratio", type=float, default=1.0 / 3.0,
                   help="wrist point M = (1-r)*P5 + r*P6 (default r = 1/3)")
    p.add_argument("--standard", default=None, help="C3D of the standard position, for the initial deviation")
    p.add_argument("--convention", choices=["thesis", "isb"], default="thesis",
                   help="thesis: the 1987 z-x-y Euler angles (phi, theta, psi per joint); isb: Wu et al. 2005 "
                        "sequences (shoulder Y-X-Y, elbow and wrist Z-X-Y); default thesis")
    p.add_argument("--out", required=True, help="output folder (angles.csv, summary.csv)")
    p.set_defaults(func=run)


def run(args) -> int:
    from app.core.files.transaction import write_outputs
    from app.core.files.place import check_output_place
    from app.core.pipeline.preflight import check_c3d_complete, check_positive
    mapping = parse_marker_map(args.map)
    out = Path(args.out)
    check_output_place(out)                             # every input read and checked before a file is written
    check_positive("--m-ratio", args.m_ratio)
    check_c3d_complete(args.c3d)
    c3d = read_c3d(args.c3d)
    P = map_markers(c3d, mapping)
    ang = joint_angles(P, args.m_ratio, args.convention)
    frames = np.arange(P.shape[0]) + c3d.first_frame
    time_s = np.arange(P.shape[0]) / c3d.rate_hz
    comments = [f"source: {args.c3d}; markers: " + ", ".join(f"{k}={v}" for k, v in sorted(mapping.items()))]
    corr = None
    if args.standard:
        check_c3d_complete(args.standard)
        std = read_c3d(args.standard)
        std_ang = joint_angles(map_markers(std, mapping), args.m_ratio, args.convention)
        corr = apply_deviation(ang, initial_deviation(std_ang))

    def _write(d: Path):                                # one transaction: old results or new, never a mixture
        write_angles(d / "angles.csv", frames, time_s, ang, comments)
        if corr is not None:
            write_angles(d / "angles_corrected.csv", frames, time_s, corr,
                         comments + [f"standard position: {args.standard}"])
        write_summary(d / "summary.csv", trial_ranges(ang), ang.description, comments,
                      corrected=trial_ranges(corr) if corr is not None else None)
        return [d / n for n in ("angles.csv", "angles_corrected.csv", "summary.csv") if (d / n).exists()], False
    write_outputs(out, True, _write)
    n_missing = int(ang.missing.sum())
    print(f"{ang.n_frames} frames at {c3d.rate_hz:.3f} Hz; {n_missing} frames with a mapped marker missing (gaps kept)")
    for r in trial_ranges(ang):
        print(f"  {r.column:>15}: min {r.minimum:8.2f}  max {r.maximum:8.2f}  arc {r.arc:8.2f} deg"
              + ("  (outside normal ROM)" if r.outside_normal else ""))
    print(f"written: {out / 'angles.csv'}, {out / 'summary.csv'}")
    return 0
