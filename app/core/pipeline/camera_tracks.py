"""Each camera's markers tracked in 2-D on its own, from its own seeds, with no pairing.

What the offset search from the geometry (:mod:`app.core.sync.geometry`) needs
when the motion score cannot be trusted: the cameras cannot check one another
before it is known which frames belong together, so each video is tracked
alone with the identification's 2-D step (:func:`app.core.ident.take.track_step`:
windows around the predictions, a wide window for a marker with no blob in
its gate) forward from its last seed frame to its end and backward from its
first seed frame to its start, every frame.

In: a camera's video, its seeds and detection settings.  Out: ``uv (N, M, 2)``
px on every frame of that video (NaN where the marker was not found) and the
frame numbers ``0..N-1``; for interlaced (woven) footage, at field rate: every
field its own instant, ``uv (2N, M, 2)`` in full-frame px on field numbers
``0..2N-1``.
"""
from __future__ import annotations

import numpy as np

from app.core.errors import ArmcapError
from app.core.ident import take as tk
from app.core.ident.track_types import PointStatus, TrackResult, TrackSettings

#: the gates of one frame's motion (the tracker follows every frame)
FRAME_GATES = {"gate_px": 20.0, "gate_growth": 1.0, "max_gate_px": 60.0, "max_gap": 5}


def track_camera(source, cam_no: int, seed_frames, seeds, detect_settings, method: str = "assign",
                 should_stop=None) -> tuple[np.ndarray, np.ndarray]:
    """``(uv (N, M, 2), frames (N,))`` of one camera tracked on its own (see the module docstring).

    ``source``: an open video (frames by number, ``len``); ``seed_frames``
    (1 or 2 of its own frame numbers) and ``seeds (K, M, 2)`` px there.
    A stop (``should_stop()`` true) returns what was tracked so far."""
    n = len(source)
    sf = sorted(int(f) for f in seed_frames)
    for f in sf:
        if not 0 <= f < n:
            raise ArmcapError(f"camera {cam_no}'s seed frame {f} is outside its video (frames 0..{n - 1})")
    seeds = np.asarray(seeds, float)
    M = seeds.shape[1]
    settings = TrackSettings(method="assign" if method == "thesis" else method, **FRAME_GATES)
    imgs = {f: source.frame(f) for f in sf}
    snapped, radius, _ = tk.snap_seeds(cam_no, sf, seeds, [imgs[f] for f in sf], detect_settings)
    frames = np.arange(n, dtype=np.int64)
    res = TrackResult(np.full((n, M, 2), np.nan), np.zeros((n, M), np.int8), np.zeros((n, M)),
                      np.full((n, M, 2), np.nan), np.full((n, M), -1, np.int64), frames, settings)
    for i, f in enumerate(sf):
        res.uv[f], res.status[f] = snapped[i], PointStatus.SEEDED
    obs = [(f, snapped[i], np.full(M, PointStatus.SEEDED, np.int8)) for i, f in enumerate(sf)]
    before = [source.frame(f) for f in range(sf[0])]          # the backward sweep's frames, decoded in order
    tracker = tk.tracker_from(obs, +1, settings, radius)
    for f in range(sf[-1] + 1, n):
        if should_stop is not None and should_stop():
            return res.uv, frames
        tk.track_step(source.frame(f), detect_settings, res, tracker, f)
    if sf[0] > 0:
        tracker = tk.tracker_from(obs, -1, settings, radius)
        for f in range(sf[0] - 1, -1, -1):
            if should_stop is not None and should_stop():
                break
            tk.track_step(before[f], detect_settings, res, tracker, f)
    return res.uv, frames


def track_camera_fields(source, cam_no: int, seed_frames, seeds, detect_settings, method: str = "assign",
                        should_stop=None) -> tuple[np.ndarray, np.ndarray]:
    """``(uv (2N, M, 2), fields (2N,))`` of one interlaced camera tracked alone at field rate:
    each field of each frame its own image and its own instant
    (:class:`app.core.video.fields.FieldSource`; field ``2 n + p`` = field ``p`` of frame ``n``),
    seeded on both fields of the first seed frame, every row mapped back to the full frame's
    (:func:`app.core.video.fields.field_v_to_frame`)."""
    from app.core.video.fields import FieldSource, field_v_to_frame

    fields = FieldSource(source)
    f0 = min(int(f) for f in seed_frames)
    first = np.asarray(seeds, float)[[int(np.argmin(seed_frames))]]
    # both fields of the first seed frame, from its labels (the fields are half a frame apart: each
    # seed is snapped to its field's blob), tracked forward and backward from there
    uv, k = track_camera(fields, cam_no, [2 * f0, 2 * f0 + 1], np.concatenate([first, first]), detect_settings,
                         method, should_stop=should_stop)
    uv = uv.copy()
    uv[..., 1] = field_v_to_frame(uv[..., 1], (k % 2)[:, None])
    return uv, k


def track_cameras(spec, should_stop=None, progress=None, fields: bool = False) -> list[tuple[np.ndarray, np.ndarray]]:
    """Every camera of a :class:`~app.core.pipeline.process.TrialSpec` tracked on its own:
    per camera ``(uv (N, M, 2), frames (N,))`` on its own frame numbers (``fields``: at field
    rate, :func:`track_camera_fields`, on its own field numbers)."""
    from app.core.video.source import open_video

    out = []
    for c, cam in enumerate(spec.cameras):
        with open_video(cam.video) as src:
            track = track_camera_fields if fields else track_camera
            out.append(track(src, c + 1, cam.seed_frames, cam.seeds, cam.detect, spec.track.method,
                             should_stop=should_stop))
        if progress is not None:
            progress(c + 1, len(spec.cameras))
    return out
