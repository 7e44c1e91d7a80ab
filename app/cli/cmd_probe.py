"""``armcap probe VIDEO``: frame count, rate, size and timing problems as JSON.

Counts come from demuxing the file (``--decode``: from decoding every frame),
never from container metadata.  Dropped and duplicated frames are listed by
0-based frame number.
"""
from __future__ import annotations

import argparse
import json

from app.core.video import probe


def register(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "probe",
        help="describe a video or image folder (frames, fps, size, dropped/duplicated frames) as JSON",
        description="Print the frame count, frame rate, size, codec and timing problems "
        "(variable rate, dropped and duplicated frames, by 0-based frame number) of VIDEO as JSON. "
        "Counts come from demuxing the file, never from container metadata.",
    )
    p.add_argument("video", metavar="VIDEO", help="video file, or a folder of PNG/TIFF/JPEG images")
    p.add_argument("--decode", action="store_true",
                   help="decode every frame and list undecodable ones (slower)")
    p.add_argument("--compact", action="store_true", help="one line of JSON instead of indented")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    info = probe(args.video, decode=args.decode)
    print(json.dumps(info, indent=None if args.compact else 2))
    return 0
