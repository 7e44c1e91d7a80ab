"""``armcap frame VIDEO N --out F.png``: write frame N (0-based; -1 the last) as a grey image.

The frame is found by presentation timestamp, exactly as the workbench shows
it; the image is written atomically (PNG, TIFF or JPEG by the extension).
"""
from __future__ import annotations

import argparse
from pathlib import Path

import cv2

from app.core.errors import ArmcapError, InputFileError
from app.core.files.atomic import atomic_target
from app.core.video.source import IMAGE_SUFFIXES, open_video


def register(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "frame",
        help="write one frame of a video (0-based number) to an image file",
        description="Write frame N (0-based) of VIDEO to an image; the frame is found by "
        "presentation timestamp, so it is the exact frame the workbench shows.",
    )
    p.add_argument("video", metavar="VIDEO", help="video file, or a folder of PNG/TIFF/JPEG images")
    p.add_argument("number", metavar="N", type=int, help="frame number, 0-based (negative counts from the end)")
    p.add_argument("--out", required=True, metavar="F.png", help="output image (.png, .tif, .tiff, .jpg, .jpeg)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    out = Path(args.out)
    if out.suffix.lower() not in IMAGE_SUFFIXES:
        raise InputFileError(f"unsupported image type {out.suffix or '(none)'!r}; use one of "
                             f"{', '.join(sorted(IMAGE_SUFFIXES))}", path=out)
    from app.core.files.place import check_output_place
    from app.core.pipeline.preflight import check_frame_number
    check_output_place(out, kind="file")
    with open_video(args.video) as src:
        total = len(src)
        if args.number < -total:
            raise InputFileError(f"frame {args.number} is outside -{total}..{total - 1} (the video has {total} "
                                 "frames; a negative number counts from the end, -1 being the last)", args.video)
        n = check_frame_number(args.number + total if args.number < 0 else args.number, total, path=args.video)
        img = src.frame(n)
        with atomic_target(out) as tmp:
            if not cv2.imwrite(str(tmp), img):
                raise ArmcapError(f"{out}: OpenCV could not write the image")
        print(f"{out}: frame {n} of {len(src)} ({src.width}x{src.height}, t = {src.time_s(n):.6f} s)")
    return 0
