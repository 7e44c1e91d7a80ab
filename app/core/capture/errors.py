"""The capture station's user-facing error."""
from __future__ import annotations

from app.core.errors import ArmcapError


class CaptureError(ArmcapError):
    """A camera that is not there, cannot give what was asked, is named twice, or a recording that
    could not be written: one line naming the camera and what to do."""
