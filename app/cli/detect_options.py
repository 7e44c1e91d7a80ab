"""Marker-detection options shared by the sub-commands that detect markers.

``add_detect_arguments(parser)`` adds, in a "marker detection" group::

    --threshold T            grey level 0-255 a marker pixel reaches (with --background local:
                             grey levels above the local background)
    --background global|local
    --background-px K        side of the local-background square (default: from the marker size)
    --min-area A, --max-area A   blob size limits in pixels
    --marker-diameter D | LO-HI  sets both size limits from the markers' diameter in pixels
    --min-roundness R        minor/major axis ratio 0-1

``detect_settings_from_args(args, base)`` returns ``base`` with what was
given replaced (explicit ``--min-area``/``--max-area`` win over
``--marker-diameter``); a bad combination is one line naming the options.
Options the parser already has (e.g. a command's own ``--threshold``) are
left to it and still read here.
"""
from __future__ import annotations

import argparse
import math
from dataclasses import replace

from app.core.detect.settings import BACKGROUNDS, DetectSettings
from app.core.errors import ArmcapError

#: fraction of the smallest marker's disc a blob must have, and multiple of the largest's it may have
MIN_AREA_FRACTION = 0.25
MAX_AREA_FACTOR = 4.0

_OPTS = ("threshold", "background", "background_px", "min_area", "max_area", "marker_diameter", "min_roundness")


def _number(kind, lo=None, hi=None, what=""):
    def parse(text):
        rng = f"{lo}-{hi}" if hi is not None else f">= {lo}"
        try:
            x = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"'{text}': not a {'whole ' if kind is int else ''}number; "
                                             f"{what} takes {rng}") from None
        if not math.isfinite(x) or (lo is not None and x < lo) or (hi is not None and x > hi):
            raise argparse.ArgumentTypeError(f"{text}: {what} must be {rng}")
        return x
    return parse


def parse_diameter(text: str) -> tuple[float, float]:
    """``"5"`` -> (5, 5); ``"2-8"`` -> (2, 8) pixels; a reversed range (``"8-2"``) is refused."""
    parts = str(text).replace("..", "-").split("-")
    try:
        vals = [float(p) for p in parts if p.strip() != ""]
    except ValueError:
        vals = []
    if len(vals) not in (1, 2) or len(parts) != len(vals) or not all(math.isfinite(v) and v > 0 for v in vals):
        raise argparse.ArgumentTypeError(f"'{text}': not a diameter in pixels (e.g. 5) or a range (e.g. 2-8)")
    lo, hi = (vals[0], vals[0]) if len(vals) == 1 else (vals[0], vals[1])
    if hi < lo:
        raise argparse.ArgumentTypeError(f"{text}: the range is reversed (the smallest diameter comes first); "
                                         f"give {vals[1]:g}-{vals[0]:g}")
    return lo, hi


def area_limits(d_lo: float, d_hi: float) -> tuple[float, float]:
    """(min_area, max_area) px for markers ``d_lo``..``d_hi`` px across: a quarter
    of the smallest disc (at least 1 px: the threshold cuts a blurred marker's
    rim, and a line-doubled field halves what a small one shows) up to four
    times the largest (blur and bloom widen a bright one)."""
    a_lo, a_hi = math.pi * d_lo ** 2 / 4, math.pi * d_hi ** 2 / 4
    return float(max(1, math.floor(MIN_AREA_FRACTION * a_lo))), float(math.ceil(MAX_AREA_FACTOR * a_hi))


def add_detect_arguments(parser, title: str = "marker detection"):
    """Add the detection options to ``parser`` (an options group); returns the group."""
    have = getattr(parser, "_option_string_actions", {})
    g = parser.add_argument_group(title, "what counts as a marker (blob) in a frame")

    def add(flag, **kw):
        if flag not in have:
            g.add_argument(flag, **kw)

    add("--threshold", type=_number(int, 0, 255, "the threshold"), default=None, metavar="T",
        help="grey level 0-255 a marker pixel reaches (with --background local: levels above the local background); "
        "default 128 - with no detection option given, process takes a camera's settings from its seeds where "
        "128 does not give each seed a blob of its own")
    add("--background", choices=BACKGROUNDS, default=None,
        help="global: compare grey levels with the threshold; local: compare how far each pixel is above its "
        "local background (white top-hat) - for grey, unevenly lit scenes")
    add("--background-px", type=_number(int, 3, 1001, "the background square"), default=None, metavar="K",
        help="with --background local: side of the square that counts as background (default: from the marker size)")
    add("--min-area", type=_number(float, 0, None, "the area"), default=None, metavar="PX",
        help="smallest blob taken as a marker, in pixels")
    add("--max-area", type=_number(float, 0, None, "the area"), default=None, metavar="PX",
        help="largest blob taken as a marker, in pixels")
    add("--marker-diameter", type=parse_diameter, default=None, metavar="D|LO-HI",
        help="markers' diameter in pixels (e.g. 5, or 2-8): sets --min-area and --max-area to match")
    add("--min-roundness", type=_number(float, 0, 1, "the roundness"), default=None, metavar="R",
        help="least minor/major axis ratio of a marker blob (0-1)")
    return g


def detection_options_given(args) -> bool:
    """True when any detection option was given on the command line."""
    return any(getattr(args, k, None) is not None for k in _OPTS)


def detect_settings_from_args(args, base: DetectSettings) -> DetectSettings:
    """``base`` with the detection options given in ``args`` applied."""
    ch = {}
    if getattr(args, "marker_diameter", None) is not None:
        ch["min_area"], ch["max_area"] = area_limits(*args.marker_diameter)
    for k in ("threshold", "background", "background_px", "min_area", "max_area", "min_roundness"):
        v = getattr(args, k, None)
        if v is not None:
            ch[k] = v
    lo, hi = ch.get("min_area", base.min_area), ch.get("max_area", base.max_area)
    if hi < lo:
        given = "--max-area" if getattr(args, "max_area", None) is not None else "--marker-diameter"
        raise ArmcapError(f"{given}: the largest blob ({hi:g} px) is smaller than the smallest ({lo:g} px, "
                          f"{'--min-area' if getattr(args, 'min_area', None) is not None else 'the default'}); "
                          "give --min-area and --max-area that fit")
    try:
        return replace(base, **ch)
    except ArmcapError as err:
        raise ArmcapError(f"detection options: {err}") from None
