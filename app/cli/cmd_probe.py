"""``armcap probe VIDEO``: frame count, rate, size, timing problems and interlacing as JSON.

Counts come from demuxing the file, never from container metadata.  Every
frame is decoded once and compared with the one before, so a camera that froze
(the same image again with new time stamps) is listed in ``repeated_images``;
``--decode`` also lists the frames that would not decode (same pass), and
``--no-repeats`` skips the decoding for a quick demux-only look at a long file.
Dropped and duplicated frames are listed by 0-based frame number.  ``fields`` describes the first frames' line structure:
one field per frame with its lines doubled, two fields woven (comb teeth),
a field-parity pattern in the motion, and what that means for synchronising
the cameras (``fields.note``).
"""
from __future__ import annotations

import argparse
import json

from app.core.video.fields import FIELD_FRAMES
from app.core.video.probe import probe


def _positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}': not a whole number of frames") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"{text}: give at least 1 frame")
    return n


def register(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "probe",
        help="describe a video or image folder (frames, fps, size, dropped/duplicated frames, interlacing) as JSON",
        description="Print the frame count, frame rate, size, codec and timing problems "
        "(variable rate, dropped and duplicated frames, by 0-based frame number) of VIDEO as JSON. "
        "Counts come from demuxing the file, never from container metadata. "
        "Every frame is decoded once to find repeated images (a camera that froze). "
        "'fields' reports line-doubled frames (one field per frame), interlaced frames (two fields "
        "woven, comb teeth), a field-parity pattern in the motion and what it means for the camera sync.",
    )
    p.add_argument("video", metavar="VIDEO", help="video file, or a folder of PNG/TIFF/JPEG images")
    p.add_argument("--decode", action="store_true",
                   help="also list the frames that do not decode (in the same pass that looks for repeated images)")
    p.add_argument("--no-repeats", action="store_true",
                   help="do not decode every frame: skip the repeated-image (frozen camera) check; "
                   "counts from demuxing only, fast on long files")
    p.add_argument("--field-frames", type=_positive_int, default=FIELD_FRAMES, metavar="N",
                   help=f"frames from the start to look at for interlacing (default {FIELD_FRAMES})")
    p.add_argument("--no-fields", action="store_true", help="do not decode frames to look for interlacing")
    p.add_argument("--compact", action="store_true", help="one line of JSON instead of indented")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    info = probe(args.video, decode=args.decode, fields=not args.no_fields, field_frames=args.field_frames,
                 repeats=not args.no_repeats)
    print(json.dumps(info, indent=None if args.compact else 2))
    return 0
