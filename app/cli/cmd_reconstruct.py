"""armcap reconstruct — 3-D points from two or more calibrated cameras."""
from __future__ import annotations

import numpy as np

from app.core.calib.calibration import Calibration
from app.core.calib.triangulate import reconstruct
from app.core.errors import ArmcapError
from app.core.files.tables import read_points2d
from app.core.formats.results import write_points3d


def register(sub) -> None:
    p = sub.add_parser("reconstruct", help="3-D marker positions from 2-D points of N >= 2 cameras",
                       description="Least-squares 3-D reconstruction (SPEC §3). Each 2-D file has "
                       "frame,marker,u_px,v_px; frames are matched by number.")
    p.add_argument("--calibration", nargs="+", required=True, help="one calibration JSON per camera")
    p.add_argument("--points2d", nargs="+", required=True, help="one 2-D CSV per camera, same order")
    p.add_argument("--markers", type=int, default=None,
                   help="number of markers (default: the highest marker number in the 2-D files)")
    p.add_argument("--out", required=True, help="points3d.csv to write")
    p.set_defaults(func=run)


def run(args) -> int:
    if len(args.calibration) != len(args.points2d):
        raise ArmcapError(f"{len(args.calibration)} calibrations but {len(args.points2d)} 2-D files: "
                          "give one of each per camera, in the same order")
    if len(args.calibration) < 2:
        raise ArmcapError("reconstruction needs at least two cameras")
    cals = [Calibration.load(p) for p in args.calibration]
    units = {c.units for c in cals}
    if len(units) > 1:
        raise ArmcapError(f"calibrations use different units ({', '.join(sorted(units))})")
    if args.markers is None:
        args.markers = max(_highest_marker(p) for p in args.points2d)
    elif args.markers < 1:
        raise ArmcapError(f"--markers {args.markers}: give a number of markers >= 1")
    from app.core.files.tables import points2d_on_camera1_frames
    from app.core.files.place import check_output_place
    from app.core.pipeline.preflight import check_calibrations
    check_output_place(args.out, kind="file")
    check_calibrations(cals, args.calibration)
    data = [read_points2d(p, args.markers) for p in args.points2d]
    # track files carry their pairing (offset, ratio): rows pair by camera-1 frame, not by own frame number
    f1 = points2d_on_camera1_frames(args.points2d, data)
    frames = np.array(sorted(set().union(*[set(f[f >= 0].tolist()) for f in f1])), dtype=np.int64)
    C = len(cals)
    uv = np.full((C, len(frames), args.markers, 2), np.nan)
    pos = {f: i for i, f in enumerate(frames)}
    for c, ((_, u), f) in enumerate(zip(data, f1)):
        keep = f >= 0
        idx = np.array([pos[x] for x in f[keep]], dtype=int)
        uv[c, idx] = u[keep]
    from app.core.pipeline.preflight import check_reconstruct_pairing
    check_reconstruct_pairing(cals, args.calibration, uv, args.points2d)
    rec = reconstruct(cals, uv)
    write_points3d(args.out, frames, rec, units=cals[0].units,
                   extra_comments=[f"calibrations: {', '.join(args.calibration)}"])
    ok = np.isfinite(rec.xyz[..., 0])
    print(f"{len(frames)} frames × {args.markers} markers: {int(ok.sum())} points reconstructed, "
          f"{int((~ok).sum())} gaps; median residual {np.nanmedian(rec.residual_px) if ok.any() else float('nan'):.3f} px")
    print(f"written: {args.out}")
    return 0


def _highest_marker(path) -> int:
    """The highest marker number a 2-D file names (at least 1)."""
    from app.core.files.tables import parse_int, read_table

    t = read_table(path, ["frame", "marker", "u_px", "v_px"], allow_extra=True, what="2-D points")
    hi = 1
    for cells, no in zip(t.rows, t.row_numbers):
        hi = max(hi, parse_int(cells[1], path, no, "marker"))
    if hi > 64:
        raise ArmcapError(f"{path}: marker number {hi} is above 64; is the marker column right?")
    return hi
