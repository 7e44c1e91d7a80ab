"""What a video really holds: frame counts from demuxing (or decoding), never
metadata; timing gaps and duplicates from the presentation timestamps; images
repeated with new time stamps (a camera that froze); and interlacing.  In: a
video file or image folder.  Out: a JSON-able dict."""
from __future__ import annotations

from app.core.video.fields import FIELD_FRAMES, field_report
from app.core.video.frozen import repeated_images
from app.core.video.source import open_video


def probe(path, decode: bool = False, fields: bool = True, field_frames: int = FIELD_FRAMES,
          repeats: bool = True) -> dict:
    """JSON-able facts about a source: counts are from demuxing (or decoding), never metadata.

    With ``repeats`` (default) every frame is decoded once and compared with the one before
    (:func:`app.core.video.frozen.repeated_images`): ``repeated_images`` lists the runs of frames
    whose image repeats the previous frame's - a camera that froze, its time stamps going on - with
    their frame numbers, and ``repeated_images_note`` says what they mean.  With ``decode=True``
    every frame is decoded: ``decoded`` counts the good ones and ``undecodable`` lists the others by
    frame number (one pass with the repeats).  With ``fields`` the first ``field_frames`` frames are
    decoded and looked at for interlacing (:func:`field_report`): ``fields`` holds what was found and
    what it means for synchronising the cameras.
    """
    with open_video(path) as src:
        info = {"path": str(src.path), "source": src.kind, "frames": src.n_frames, "fps": round(src.fps, 6),
                "width": src.width, "height": src.height, "codec": src.codec,
                "duration_s": round(src.time_s(src.n_frames - 1) + (1 / src.fps if src.fps else 0), 6)}
        info.update(src.findings())
        if src.kind == "video":
            info["metadata_frames"] = src.metadata_frames
        bad = None
        if repeats:
            runs, bad = repeated_images(src)
            info["repeated_images"] = [{k: r[k] for k in ("first", "last", "frames", "repeats_frame")} for r in runs]
            if runs:
                more = f" (and {len(runs) - 1} more run(s))" if len(runs) > 1 else ""
                info["repeated_images_note"] = (
                    f"{runs[0]['text']}{more}: the same image again with new time stamps - a camera that froze "
                    "(a real camera's noise alone changes every frame), so from there its frame numbers no longer "
                    "count time; processing refuses such a take when the other camera sees the markers move")
        if decode:
            info["undecodable"] = bad if bad is not None else src.scan()
            info["decoded"] = src.n_frames - len(info["undecodable"])
        if fields:
            info["fields"] = field_report(src, field_frames)
        return info
