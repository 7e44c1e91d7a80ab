"""Time stamps of a recording: frame numbers on the camera's nominal frame grid, the frames the
camera dropped (gaps in its time stamps), the side file written beside each video, and the camera
offset the host's time stamps give.

A camera's time stamp is its own (device) clock where it has one, else the host's arrival time.
Frame ``k`` delivered at ``t_k`` gets the presentation time ``pts_k = round((t_k − t_0) · fps)``
(in frames, strictly increasing), so a camera's drop is a gap in the video's time stamps too
(:func:`app.core.video.source.timing_findings` finds it; ``armcap probe`` shows it) while the
recorded frames keep their numbers 0, 1, 2 ... in the file.
"""
from __future__ import annotations

import math

import numpy as np

from app.core.files.tables import parse_float, parse_int, read_table
from app.core.video.source import GAP_FACTOR

TIMESTAMP_COLUMNS = ["frame", "pts", "host_s", "device_s", "dropped_before", "lost_before"]


class FrameClock:
    """The presentation time, the camera's drops and armcap's own losses, frame by frame, as the
    frames arrive.  A frame armcap lost (its writer behind: :meth:`lost_frame`) moves the clock on
    like a recorded one, so the gap it leaves is not counted as the camera's."""

    def __init__(self, fps: float):
        self.fps = float(fps)
        self._t0: float | None = None
        self._last_t: float | None = None
        self.last_pts = -1
        self.frames = 0
        self.dropped: list[dict] = []         # {"after_frame": n, "missing": k}: recorded frame numbers
        self.lost: list[dict] = []            # {"after_frame": n, "lost": k}: frames armcap itself lost
        self._missing = 0
        self._lost = 0

    @property
    def n_dropped(self) -> int:
        return sum(d["missing"] for d in self.dropped)

    def _step(self, t: float) -> int:
        """Frames the camera dropped between the last frame that arrived and one at ``t``."""
        if self._t0 is None:
            self._t0 = self._last_t = t
            return 0
        step = (t - self._last_t) * self.fps
        self._last_t = t
        return max(1, int(round(step)) - 1) if step > GAP_FACTOR else 0

    def lost_frame(self, t: float) -> None:
        """A frame that arrived at ``t`` and was not recorded (armcap's loss, not the camera's)."""
        self._missing += self._step(t)
        self._lost += 1

    def next(self, t: float) -> tuple[int, int, int]:
        """``(pts, missing, lost)`` of the next recorded frame, time-stamped ``t`` seconds (its camera's
        clock): its presentation time in frames, the frames the camera dropped and the frames armcap
        lost since the last recorded frame."""
        missing, lost = self._missing + self._step(t), self._lost
        self._missing = self._lost = 0
        if missing:
            self.dropped.append({"after_frame": self.frames - 1, "missing": missing})
        if lost:
            self.lost.append({"after_frame": self.frames - 1, "lost": lost})
        pts = max(int(round((t - self._t0) * self.fps)), self.last_pts + 1)
        self.last_pts = pts
        self.frames += 1
        return pts, missing, lost


class TimestampFile:
    """The side file ``camera<N>_timestamps.csv``: a row per recorded frame, written (and flushed)
    as each frame is written, so a killed recording keeps the rows of its frames."""

    def __init__(self, path, camera: int, info_line: str, clock_name: str, open_file=open):
        self.path = path
        self._f = open_file(path, "wb")
        head = [f"# armcap capture time stamps: camera {camera}, {info_line}",
                "# frame = the video's frame number (0-based); pts = its presentation time in frames "
                "(1/fps s ticks; a gap = frames the camera dropped)",
                f"# host_s = seconds on the host's monotonic clock from the recording's start (both cameras "
                f"alike); device_s = seconds on the camera's own clock ({clock_name}), NaN when it has none",
                "# dropped_before = frames the camera dropped just before this one; lost_before = frames armcap "
                "itself lost just before this one (its writer fell behind); both are gaps in pts",
                ",".join(TIMESTAMP_COLUMNS)]
        self._write("\n".join(head) + "\n")

    def _write(self, text: str) -> None:
        self._f.write(text.encode())
        self._f.flush()

    def row(self, frame: int, pts: int, host_s: float, device_s: float | None, dropped_before: int,
            lost_before: int = 0) -> None:
        dev = "NaN" if device_s is None else f"{device_s:.6f}"
        self._write(f"{frame},{pts},{host_s:.6f},{dev},{dropped_before},{lost_before}\n")

    def close(self) -> None:
        try:
            self._f.close()
        except OSError:
            pass


def read_timestamps(path) -> dict:
    """The side file as arrays: ``frame``, ``pts``, ``host_s``, ``device_s`` (NaN: none), ``dropped_before``,
    ``lost_before``."""
    t = read_table(path, TIMESTAMP_COLUMNS, what="time-stamp")
    cols = {c: [] for c in TIMESTAMP_COLUMNS}
    for row, no in zip(t.rows, t.row_numbers):
        for c, v in zip(TIMESTAMP_COLUMNS, row):
            cols[c].append(parse_int(v, path, no, c) if c in ("frame", "pts", "dropped_before", "lost_before")
                           else parse_float(v, path, no, c, allow_missing=True))
    return {c: np.asarray(v, dtype=np.int64 if c in ("frame", "pts", "dropped_before", "lost_before") else float)
            for c, v in cols.items()}


def start_time(host_s, pts, fps: float, n: int = 30) -> float:
    """When the camera's frame 0 was on the host's clock, from the first ``n`` frames (median of
    ``host_s − pts / fps``: one late arrival does not move it)."""
    host_s, pts = np.asarray(host_s, float)[:n], np.asarray(pts, float)[:n]
    if not host_s.size:
        return math.nan
    return float(np.median(host_s - pts / float(fps)))


def offset_from_timestamps(host1, pts1, fps1: float, host2, pts2, fps2: float) -> int | None:
    """Camera 2's offset (its frame = camera-1 frame + offset, the :mod:`app.core.sync.offset`
    convention) from the two cameras' host time stamps; None when a camera has no frame."""
    a1, a2 = start_time(host1, pts1, fps1), start_time(host2, pts2, fps2)
    if not (math.isfinite(a1) and math.isfinite(a2)):
        return None
    return int(round((a1 - a2) * float(fps2)))
