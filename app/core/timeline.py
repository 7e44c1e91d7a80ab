"""One timeline for several cameras: common frame → each camera's own frame.

The common frame is camera 1's frame number (the numbering of
``points3d.csv`` and ``angles.csv``).  Camera ``c`` shows common frame ``f``
in its own frame ``f + offsets[c]`` (``offsets[0] == 0``), the same relation
as :class:`app.core.pipeline.TrialSpec`.  The timeline spans every frame any
camera has, so it may begin before camera 1's frame 0 (a camera that started
recording earlier) — there camera 1 answers "outside this video".

Nothing here knows about Qt; the workbench's scrubber, views and plots all
ask this one mapping, so two views can never drift apart.
"""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class CameraFrame:
    """One camera's answer for a common frame.

    ``frame`` is the camera's own 0-based frame number, or None when the
    common frame lies outside this camera's video (``inside`` False);
    ``time_s`` is that frame's time in seconds from the camera's first frame
    (None outside).
    """
    camera: int            # 0-based camera index
    frame: int | None
    time_s: float | None = None

    @property
    def inside(self) -> bool:
        return self.frame is not None


@dataclass
class Timeline:
    """Common timeline of C cameras.

    ``n_frames[c]``: frame count of camera c; ``offsets[c]``: own frame of
    camera c = common frame + offsets[c]; ``fps``: nominal rate (frames/s) used
    for time codes when no per-frame times are given; ``times_s[c]``: optional
    presentation times of camera c's frames (seconds, from the video).
    ``every``: sampling step of the processing (frames); ``sync_frame``: the
    common frame of the sync event (frame 0 of the take by default).
    """
    n_frames: list[int]
    offsets: list[int]
    fps: float = 30.0
    every: int = 1
    sync_frame: int = 0
    times_s: list | None = field(default=None, repr=False)
    labels: list[str] = field(default_factory=list)

    def __post_init__(self):
        if len(self.n_frames) != len(self.offsets) or not self.n_frames:
            raise ValueError(f"{len(self.n_frames)} frame counts for {len(self.offsets)} offsets")
        self.n_frames = [int(n) for n in self.n_frames]
        self.offsets = [int(o) for o in self.offsets]
        self.every = max(1, int(self.every))
        if not self.labels:
            self.labels = [f"camera {c + 1}" for c in range(len(self.n_frames))]

    # -- extent -------------------------------------------------------------
    @property
    def n_cameras(self) -> int:
        return len(self.n_frames)

    @property
    def first(self) -> int:
        """Smallest common frame any camera shows."""
        return min(-o for o in self.offsets)

    @property
    def last(self) -> int:
        """Largest common frame any camera shows."""
        return max(n - 1 - o for n, o in zip(self.n_frames, self.offsets))

    def __len__(self) -> int:
        return max(0, self.last - self.first + 1)

    def clamp(self, f: int) -> int:
        return min(max(int(f), self.first), self.last)

    # -- mapping ------------------------------------------------------------
    def own_frame(self, camera: int, f: int) -> int | None:
        """Camera ``camera``'s own frame for common frame ``f``, None outside its video."""
        k = int(f) + self.offsets[camera]
        return k if 0 <= k < self.n_frames[camera] else None

    def common_frame(self, camera: int, own: int) -> int:
        """Inverse mapping: the common frame showing camera's own frame ``own``."""
        return int(own) - self.offsets[camera]

    def time_s(self, camera: int, own: int) -> float:
        if self.times_s is not None and self.times_s[camera] is not None and 0 <= own < len(self.times_s[camera]):
            return float(self.times_s[camera][own])
        return own / self.fps if self.fps > 0 else 0.0

    def at(self, f: int) -> list[CameraFrame]:
        """Every camera's answer for common frame ``f``."""
        out = []
        for c in range(self.n_cameras):
            k = self.own_frame(c, f)
            out.append(CameraFrame(c, k, None if k is None else self.time_s(c, k)))
        return out

    def paired(self, f: int) -> bool:
        """True when every camera has a frame at common frame ``f``."""
        return all(self.own_frame(c, f) is not None for c in range(self.n_cameras))

    def common_time_s(self, f: int) -> float:
        """Time of common frame ``f`` from the sync frame, seconds (nominal rate)."""
        return (int(f) - self.sync_frame) / self.fps if self.fps > 0 else 0.0


def time_code(seconds: float | None) -> str:
    """``mm:ss.mmm`` (negative times get a leading minus); '—' for None."""
    if seconds is None:
        return "—"
    sign = "-" if seconds < 0 else ""
    s = abs(seconds)
    m, rest = divmod(s, 60.0)
    return f"{sign}{int(m):02d}:{rest:06.3f}"
