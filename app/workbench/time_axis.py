"""One time axis for every view (no Qt): the common frame (camera 1's numbering) or the seconds
from the trial's sync event, ``t = (frame − sync_frame) / fps``.

The scrubber, the quality strip and the angle graphs all place and label time through one
:class:`TimeAxis`; View ▸ Time axis switches it (and the choice is kept in the settings).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MODES = {"frames": "frames (camera 1)", "seconds": "seconds from sync"}
DEFAULT_MODE = "frames"


@dataclass(frozen=True)
class TimeAxis:
    """``mode`` "frames" or "seconds"; ``sync_frame`` the sync event's common frame; ``fps`` camera 1's
    frames/s."""
    mode: str = DEFAULT_MODE
    sync_frame: int = 0
    fps: float = 30.0

    @property
    def seconds(self) -> bool:
        return self.mode == "seconds"

    def x(self, frames):
        """Common frame(s) -> the axis value: the frame itself, or seconds from sync."""
        f = np.asarray(frames, float)
        out = (f - self.sync_frame) / self.fps if self.seconds and self.fps > 0 else f
        return float(out) if out.ndim == 0 else out

    def frame_at(self, x: float) -> int:
        """The common frame nearest axis value ``x``."""
        return int(round(x * self.fps + self.sync_frame)) if self.seconds and self.fps > 0 else int(round(x))

    @property
    def label(self) -> str:
        """The axis title."""
        return "t from sync (s)" if self.seconds else "frame (camera 1)"

    def text(self, frame: int) -> str:
        """The cursor's position in this axis first, the other in brackets."""
        t = (frame - self.sync_frame) / self.fps if self.fps > 0 else 0.0
        if self.seconds:
            return f"t = {t:+.3f} s from sync (frame {frame})"
        return f"frame {frame} (t = {t:+.3f} s from sync)"

    def span(self, first: int, last: int) -> tuple[float, float]:
        """The axis range of common frames first..last (half a frame either side)."""
        half = 0.5 / self.fps if self.seconds and self.fps > 0 else 0.5
        return self.x(first) - half, self.x(last) + half


def axis_for(timeline, mode: str) -> TimeAxis:
    """The axis of a :class:`~app.core.sync.timeline.Timeline` (None: frames from 0 at 30 frames/s)."""
    if timeline is None:
        return TimeAxis(mode if mode in MODES else DEFAULT_MODE)
    return TimeAxis(mode if mode in MODES else DEFAULT_MODE, int(timeline.sync_frame or 0),
                    float(timeline.fps or 30.0))
