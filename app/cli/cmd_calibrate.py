"""armcap calibrate — solve one camera's DLT from control points."""
from __future__ import annotations

from pathlib import Path

from app.core.calib.calibration import calibrate
from app.core.calib.distortion import parse_terms
from app.core.files.tables import match_names, read_control_points, read_pixels


def register(sub) -> None:
    p = sub.add_parser("calibrate", help="solve a camera's 11-parameter DLT (optionally with lens distortion)",
                       description="Solve one camera from control points: prints every point's residual, "
                       "the RMS, the leave-one-out figures and the recovered camera pose.")
    p.add_argument("--points", help="control points CSV: name,X,Y,Z (or X_mm,Y_mm,Z_mm)")
    p.add_argument("--import", dest="import_file", metavar="FILE", default=None,
                   help="take the camera from another system's calibration instead of solving it: DLT "
                        "coefficients of DLTdv / Argus / easyWand (11 rows x cameras), anipose calibration.toml, "
                        "Qualisys .qca, OpenCV camera matrix + distortion + rotation + translation (.yml/.json)")
    p.add_argument("--camera", type=int, default=None, help="with --import: which camera of the file (1-based)")
    p.add_argument("--format", dest="import_format", choices=["auto", "dlt", "anipose", "qca", "opencv"],
                   default="auto", help="with --import: the file's format (default: from its name and content)")
    p.add_argument("--y-origin", choices=["bottom-left", "top-left"], default="bottom-left",
                   help="with --import of DLT coefficients: where the file's pixel Y counts from (DLTdv and "
                        "Argus: bottom-left, which needs --image-size); default bottom-left")
    p.add_argument("--pixels", help="pixel coordinates CSV: name,u_px,v_px")
    p.add_argument("--units", choices=["mm", "cm", "m"], default=None,
                   help="units of X,Y,Z when the header does not say (default mm)")
    p.add_argument("--model", choices=["dlt11", "distortion"], default="dlt11",
                   help="dlt11: the thesis's 11-parameter DLT (no lens distortion); distortion: DLT plus "
                        "radial lens distortion k1, k2 (needs more, well spread control points); default dlt11")
    p.add_argument("--terms", default=None, help="distortion terms, e.g. k1,k2,p1,p2 (default all: k1,k2,k3,p1,p2)")
    p.add_argument("--image-size", default=None, help="WIDTHxHEIGHT of the calibration image, e.g. 640x480")
    p.add_argument("--image", default=None, help="calibration image: find the control markers in it")
    p.add_argument("--guess", default=None, help="with --image: approximate pixels name,u_px,v_px")
    p.add_argument("--name", default="", help="camera name stored in the file")
    p.add_argument("--out", required=True, help="calibration JSON to write")
    from app.cli.detect_options import add_detect_arguments
    add_detect_arguments(p, "marker detection (with --image; default: Otsu's threshold, and when that finds "
                            "no marker at a guess, settings suggested from the guesses)")
    p.set_defaults(func=run)


def run(args) -> int:
    from app.core.errors import ArmcapError
    from app.core.files.place import check_output_place
    check_output_place(args.out, kind="file")          # before the control points are read and solved
    image_size = None
    if args.image_size:
        try:
            w, h = (int(x) for x in args.image_size.lower().split("x"))
            image_size = (w, h)
        except ValueError:
            raise ArmcapError(f"--image-size '{args.image_size}' is not WIDTHxHEIGHT (e.g. 640x480)") from None
    if args.import_file:
        return run_import(args, image_size)
    if not args.points:
        raise ArmcapError("give --points CP.csv (with --pixels or --image), or --import FILE")
    names, xyz, src_units = read_control_points(args.points, args.units)
    if args.image:
        if not args.guess:
            raise ArmcapError("--image needs --guess GUESS.csv (approximate pixel position of each control point)")
        from app.cli.detect_options import detect_settings_from_args, detection_options_given
        from app.core.detect.control_points import default_settings, find_control_markers
        notes = []
        given = detection_options_given(args)
        px_names, uv, image_size = find_control_markers(
            args.image, args.guess, notes=notes, suggest=not given,
            settings=(lambda img: detect_settings_from_args(args, default_settings(img))) if given else None)
        for line in notes:
            print(line)
    elif args.pixels:
        px_names, uv = read_pixels(args.pixels)
    else:
        raise ArmcapError("give --pixels PX.csv, or --image CALIB.png with --guess GUESS.csv")
    order = match_names(names, px_names, args.points, args.pixels or args.guess)
    uv = uv[order]
    if image_size is not None:
        from app.core.calib.checks import check_pixels_inside
        check_pixels_inside(list(names), uv, image_size, args.pixels or args.guess)
    terms = parse_terms(args.terms) if args.model == "distortion" else ()
    cal = calibrate(names, xyz, uv, model=args.model, terms=terms, image_size=image_size, units="mm",
                    camera_name=args.name or Path(args.out).stem)
    cal.save(args.out)
    print(f"control points: {args.points} (read as {src_units}, stored in mm)")
    print(cal.report())
    print(f"written: {args.out}")
    return 0


def run_import(args, image_size) -> int:
    """``--import FILE``: one camera of another system's calibration written as armcap's JSON."""
    from app.core.calib.imports import import_calibrations, pick_camera
    cals = import_calibrations(args.import_file, args.import_format, args.y_origin, image_size, args.units or "mm")
    cal = pick_camera(cals, args.camera, args.import_file)
    if args.name:
        cal.camera_name = args.name
    cal.save(args.out)
    imp = cal.imported
    print(f"imported: {args.import_file} ({imp['format']}, camera {imp['camera']} of {len(cals)}): "
          f"{cal.model_label}, units {cal.units}"
          + (f", image {cal.image_size[0]}x{cal.image_size[1]}" if cal.image_size else ""))
    p = cal.pose
    print("camera position ({}): {:.2f} {:.2f} {:.2f}; optical axis {:.4f} {:.4f} {:.4f}".format(
        cal.units, *p.position, *p.rotation[2]))
    print("principal distance: {:.2f} px (u), {:.2f} px (v); principal point: {:.2f}, {:.2f} px".format(
        *p.principal_distance_px, *p.principal_point_px))
    for w in cal.warnings:
        print(f"note: {w}")
    print(f"written: {args.out}")
    return 0
