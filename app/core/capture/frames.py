"""One frame as a camera delivered it, and what a camera was asked for and really gives."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np


@dataclass(frozen=True)
class CapturedFrame:
    """A delivered frame: ``image`` grey ``(H, W)`` uint8; ``index`` counts the frames this source
    delivered (0-based, from its start); ``host_s`` the host's ``time.monotonic()`` when it arrived;
    ``device_s`` the camera's own time stamp in seconds (None when the device gives none)."""
    image: np.ndarray
    index: int
    host_s: float
    device_s: float | None = None


@dataclass
class CameraInfo:
    """A camera as opened: ``name`` (device index, path or video file), the size, frame rate and
    exposure really given (read back from the device), and ``asked`` (what was asked for)."""
    name: str
    kind: str                      # "opencv" or "simulated"
    width: int
    height: int
    fps: float
    exposure: float | None = None
    backend: str = ""
    asked: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return asdict(self)

    def describe(self) -> str:
        exp = f", exposure {self.exposure:g}" if self.exposure is not None else ""
        return f"{self.name}: {self.width}x{self.height} at {self.fps:g} frames/s{exp}"
