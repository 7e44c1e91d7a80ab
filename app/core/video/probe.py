"""What a video really holds: frame counts from demuxing (or decoding), never
metadata; timing gaps and duplicates from the presentation timestamps; and
interlacing.  In: a video file or image folder.  Out: a JSON-able dict."""
from __future__ import annotations

from app.core.video.fields import FIELD_FRAMES, field_report
from app.core.video.source import open_video


def probe(path, decode: bool = False, fields: bool = True, field_frames: int = FIELD_FRAMES) -> dict:
    """JSON-able facts about a source: counts are from demuxing (or decoding), never metadata.

    With ``decode=True`` every frame is decoded: ``decoded`` counts the good
    ones and ``undecodable`` lists the others by frame number.  With
    ``fields`` the first ``field_frames`` frames are decoded and looked at for
    interlacing (:func:`field_report`): ``fields`` holds what was found and
    what it means for synchronising the cameras.
    """
    with open_video(path) as src:
        info = {"path": str(src.path), "source": src.kind, "frames": src.n_frames, "fps": round(src.fps, 6),
                "width": src.width, "height": src.height, "codec": src.codec,
                "duration_s": round(src.time_s(src.n_frames - 1) + (1 / src.fps if src.fps else 0), 6)}
        info.update(src.findings())
        if src.kind == "video":
            info["metadata_frames"] = src.metadata_frames
        if decode:
            info["undecodable"] = src.scan()
            info["decoded"] = src.n_frames - len(info["undecodable"])
        if fields:
            info["fields"] = field_report(src, field_frames)
        return info
