"""What each video view draws over a frame, computed from the trial's results (no Qt).

For camera ``c`` at common frame ``f`` (own frame ``k = f × ratios[c] + offsets[c]``, the timeline's):
the labelled markers and their status from that camera's tracks; the
thesis prediction for the frame from the three samples before it; the stick
3 → 4 → M → 7 in the image (M = (1 − r)·P5 + r·P6 of the tracked pixels);
and the 3-D points of frame ``f`` projected with the camera's calibration,
with each point's reprojection residual (RMS over the cameras, px) from
``points3d.csv``.  All positions are pixels ``(u, v)``.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.core.kinematics.markers import wrist_point

#: Marker colours 1..7 (cycled for larger sets): bright, distinct hues that read on dark video; on light
#: video every ring has a dark edge and every label a dark box, so the same colours read there too.
#: Each has a contrast ratio of at least 6 against black (WCAG relative luminance).
MARKER_COLOURS = ("#ff5c5c", "#3ddc84", "#5aaeff", "#ffa630", "#d08cff", "#2ee6d6", "#ffe14d")
#: the label boxes' and ring edges' colour (RGBA 0-255)
LABEL_BOX_RGBA = (0, 0, 0, 185)


def relative_luminance(hexcol: str) -> float:
    """WCAG 2 relative luminance (0 black .. 1 white) of ``#rrggbb``."""
    c = [int(hexcol.lstrip("#")[i:i + 2], 16) / 255.0 for i in (0, 2, 4)]
    lin = [x / 12.92 if x <= 0.03928 else ((x + 0.055) / 1.055) ** 2.4 for x in c]
    return 0.2126 * lin[0] + 0.7152 * lin[1] + 0.0722 * lin[2]


def contrast_ratio(a: str, b: str) -> float:
    """WCAG 2 contrast ratio (1 .. 21) of two ``#rrggbb`` colours."""
    la, lb = sorted((relative_luminance(a), relative_luminance(b)), reverse=True)
    return (la + 0.05) / (lb + 0.05)


@dataclass
class Overlay:
    uv: np.ndarray | None = None           # (M, 2) labelled markers, NaN where absent
    status: np.ndarray | None = None       # (M,) PointStatus codes
    predicted: np.ndarray | None = None    # (M, 2)
    stick: np.ndarray | None = None        # (4, 2) 3 → 4 → M → 7
    reprojected: np.ndarray | None = None  # (M, 2) 3-D points projected into this camera
    residual: np.ndarray | None = None     # (M,) px
    sample: int | None = None              # index of the results sample shown (None: frame not processed)


EMPTY = Overlay()


def overlay_for(trial, camera: int, frame: int) -> Overlay:
    """The overlay of ``camera`` (0-based) at common frame ``frame``."""
    if trial is None or trial.results is None:
        return EMPTY
    res = trial.results
    own = trial.timeline.own_frame(camera, frame)
    if own is None:
        return EMPTY
    out = Overlay()
    tracks = res.tracks[camera] if camera < len(res.tracks) else None
    if tracks is not None:
        got = tracks.at(own)
        if got is not None:
            out.uv, out.status = got
            if len(out.uv) >= 7:                  # the arm's stick; other marker sets have none
                out.stick = np.stack([out.uv[2], out.uv[3], wrist_point(out.uv, res.m_ratio), out.uv[6]])
        out.predicted = tracks.predicted(own)
    i = res.sample(frame)
    out.sample = i
    cal = trial.calibrations[camera] if camera < len(trial.calibrations) else None
    if i is not None and cal is not None:
        xyz = res.xyz[i]
        ok = np.isfinite(xyz).all(axis=1)
        rp = np.full((len(xyz), 2), np.nan)
        if ok.any():
            rp[ok] = cal.project(xyz[ok])
        out.reprojected = rp
        out.residual = res.residual[i]
    return out
