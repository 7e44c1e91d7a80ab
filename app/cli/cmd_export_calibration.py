"""armcap export-calibration — armcap calibrations as DLTdv's DLT coefficient file."""
from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser(
        "export-calibration", help="write calibrations as a DLTdv / Argus DLT coefficient file",
        description="Writes the 11 DLT coefficients of each calibration (one column per camera, in the order "
        "given, no header) as DLTdv, Argus and easyWand read them: pixels counted from 1, Y up from the image's "
        "lower left (--y-origin top-left: down from the top). A calibration imported from such a file gives "
        "back the very numbers it was read from.")
    p.add_argument("calibrations", nargs="+", metavar="CAM.json", help="armcap calibration files, camera 1 first")
    p.add_argument("--out", required=True, help="coefficient file to write (e.g. wand_dltCoefs.csv)")
    p.add_argument("--y-origin", choices=["bottom-left", "top-left"], default="bottom-left",
                   help="where Y counts from (DLTdv, Argus: bottom-left); default bottom-left")
    p.add_argument("--image-height", type=int, default=None,
                   help="image height in pixels, for a calibration that does not record its image size")
    p.add_argument("--force", action="store_true", help="replace an existing file")
    p.set_defaults(func=run)


def run(args) -> int:
    from app.core.calib.calibration import Calibration
    from app.core.calib.imports import dlt_file_text
    from app.core.files.atomic import atomic_write_text
    from app.core.formats.export import check_targets
    cals = [Calibration.load(p) for p in args.calibrations]
    for c in cals:
        if c.distortion is not None:
            print(f"note: {c.camera_name or 'a camera'}: its lens distortion terms are not part of a DLT "
                  "coefficient file (the 11 coefficients only)")
    text = dlt_file_text(cals, args.y_origin, [args.image_height] * len(cals) if args.image_height else None)
    check_targets([args.out], args.force)
    atomic_write_text(args.out, text)
    print(f"written: {args.out} (11 rows x {len(cals)} camera(s), Y origin {args.y_origin})")
    return 0
