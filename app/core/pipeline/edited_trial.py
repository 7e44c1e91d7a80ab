"""A processed trial after the operator edited its 2-D tracks: 3-D points and
angles recomputed from the tracks, and the trial folder written back (docs/FORMATS.md).

No Qt.  The 2-D tracks are primary (operator labels); everything here is
derived from them the way :mod:`app.core.pipeline.process` derives it, so an edited
trial's files read exactly like a freshly processed one's:

* :func:`tracks_on_grid` - a camera's track rows (its own frames) on the
  camera-1 sample grid;
* :func:`recompute` - ``reconstruct`` + ``joint_angles`` (+ the initial
  deviation) over all samples, with the ``filled`` flags of gap-filled points;
* :func:`write_edited_trial` - ``camera<k>_tracks.csv``, ``points3d.csv``
  (with the ``filled`` column), ``angles.csv``, ``angles_corrected.csv``,
  ``summary.csv`` and an ``edited`` note in ``trial.json``, the folder written
  as one transaction (the old one whole until the new one is complete);
* :func:`write_seeds` - the seeds CSV of a trial labelled from scratch.

Shapes: S samples (camera-1 frames ``frames1 (S,)``), M = 7 markers, C
cameras; pixels ``(u, v)``, mm, degrees.
"""
from __future__ import annotations

import datetime as _dt
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from app.core.calib.triangulate import Reconstruction, reconstruct
from app.core.ident.track_types import PointStatus, TrackResult
from app.core.kinematics.angles import JointAngles, apply_deviation, joint_angles
from app.core.sync.timeline import own_frames


@dataclass
class Recomputed:
    """rec over (S, M); angles raw; corrected (initial deviation subtracted) or None;
    filled (S, M) bool - a camera's point of that sample and marker is gap-filled."""
    rec: Reconstruction
    angles: JointAngles
    corrected: JointAngles | None
    filled: np.ndarray


def tracks_on_grid(frames1, track: TrackResult | None, offset: int, n_markers: int = 7, ratio: float = 1.0):
    """``(uv (S, M, 2), status (S, M))`` of ``track`` at camera-1 frames ``frames1``
    (the camera's own frame = camera-1 frame × ``ratio`` + ``offset``); NaN / MISSING where it has no row."""
    frames1 = np.asarray(frames1, np.int64)
    S = len(frames1)
    M = track.n_markers if track is not None else n_markers
    uv = np.full((S, M, 2), np.nan)
    status = np.zeros((S, M), np.int8)
    if track is None or not S:
        return uv, status
    pos = {int(f): i for i, f in enumerate(track.frames)}
    for j, f in enumerate(own_frames(frames1, ratio, offset)):
        i = pos.get(int(f))
        if i is not None:
            uv[j], status[j] = track.uv[i], track.status[i]
    return uv, status


def recompute(frames1, tracks, offsets, calibrations, m_ratio: float, convention: str = "thesis",
              standard_offset=None, ratios=None) -> Recomputed:
    """3-D points and angles of every sample from the cameras' ``tracks`` (TrackResult or None each);
    ``ratios``: the cameras' frames per camera-1 frame (None: all 1)."""
    rs = list(ratios) if ratios is not None else [1.0] * len(offsets)
    grids = [tracks_on_grid(frames1, t, off, ratio=r) for t, off, r in zip(tracks, offsets, rs)]
    uv = np.stack([g[0] for g in grids])
    filled = np.stack([g[1] == PointStatus.FILLED for g in grids]).any(axis=0)
    rec = reconstruct(list(calibrations), uv)
    ang = joint_angles(rec.xyz, m_ratio, convention, filled=filled)
    corr = apply_deviation(ang, np.asarray(standard_offset, float)) if standard_offset is not None else None
    return Recomputed(rec, ang, corr, filled)


def standard_offset(meta: dict, columns) -> np.ndarray | None:
    """The initial deviation (K,) deg a trial.json records (``standard.offset_deg``), in ``columns`` order."""
    std = (meta.get("standard") or {}).get("offset_deg") if isinstance(meta.get("standard"), dict) else None
    if not std:
        return None
    return np.array([float(std.get(c, 0.0)) for c in columns])


def _task_window(frames1, meta: dict) -> tuple[int, int]:
    fr = np.asarray(frames1)
    if not len(fr):
        return 0, -1
    a = 0 if meta.get("start_frame") is None else int(np.searchsorted(fr, int(meta["start_frame"])))
    b = len(fr) - 1 if meta.get("end_frame") is None else \
        int(np.searchsorted(fr, int(meta["end_frame"]), "right")) - 1
    a = min(max(a, 0), len(fr) - 1)
    return a, min(max(b, a), len(fr) - 1)


def write_edited_trial(folder, frames1, fps: float, tracks, result: Recomputed, meta: dict | None = None,
                       videos=(), note: dict | None = None) -> Path:
    """Write an edited trial back into its folder; returns the folder.

    ``tracks``: per camera a TrackResult on its own frames (None: that
    camera's file is left as it is); ``meta``: the folder's trial.json (read
    when None), which keeps its content and gains ``"edited": {"saved": ...,
    "software": ..., **note}``.
    """
    from app import __version__
    from app.core.formats.results import write_angles, write_points3d, write_summary, write_tracks
    from app.core.formats.trial_folder import write_trial_folder
    from app.core.study.ranges import trial_ranges

    out = Path(folder)
    if meta is None:
        tj = out / "trial.json"
        meta = json.loads(tj.read_text(encoding="utf-8")) if tj.is_file() else {}
    frames1 = np.asarray(frames1, np.int64)
    vids = list(videos) or list(meta.get("videos") or [])
    offs, rats = list(meta.get("offsets") or []), list(meta.get("ratios") or [])

    def _write_files(stage: Path) -> None:         # one transaction: the old folder stays whole until done
        for c, t in enumerate(tracks):
            if t is not None:
                write_tracks(stage / f"camera{c + 1}_tracks.csv", c + 1, t.frames, t.uv, t.status, t.confidence,
                             vids[c] if c < len(vids) else "", offset=offs[c] if c < len(offs) else None,
                             ratio=float(rats[c]) if c < len(rats) else 1.0)
        write_points3d(stage / "points3d.csv", frames1, result.rec, filled=result.filled, extra_comments=edited)
        write_angles(stage / "angles.csv", frames1, time_s, result.angles, edited)
        if result.corrected is not None:
            write_angles(stage / "angles_corrected.csv", frames1, time_s, result.corrected, edited)
        write_summary(stage / "summary.csv", trial_ranges(result.angles, s0, s1), result.angles.description,
                      [*edited, *window],
                      corrected=trial_ranges(result.corrected, s0, s1) if result.corrected is not None else None)

    src = f"subject {meta.get('subject', '')} task {meta.get('task', '')} trial {meta.get('trial', '')}".strip()
    edited = [src, "2-D tracks edited by the operator; 3-D points and angles recomputed from them"]
    time_s = (frames1 - frames1[0]) / float(fps) if len(frames1) else np.zeros(0)
    s0, s1 = _task_window(frames1, meta)
    window = [f"ranges over camera-1 frames {int(frames1[s0])}..{int(frames1[s1])} (the task)"] \
        if len(frames1) else []
    meta = dict(meta)
    meta["edited"] = {"saved": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                      "software": f"armcap {__version__}", **(note or {})}
    if len(frames1):
        meta["frames"] = frames1.tolist()
    out = write_trial_folder(out, _write_files, meta, keep_old=True)
    return out


def write_seeds(path, seeds) -> Path:
    """Seeds CSV ``camera,frame,marker,u_px,v_px`` (docs/FORMATS.md) from ``seeds``:
    per camera ``(frames (2,), uv (2, M, 2))`` - unlabelled (NaN) markers are left out."""
    from app.core.files.tables import write_csv

    rows = []
    for c, (frames, uv) in enumerate(seeds):
        for i, f in enumerate(frames):
            for m in range(uv.shape[1]):
                if np.isfinite(uv[i, m]).all():
                    rows.append([c + 1, int(f), m + 1, float(uv[i, m, 0]), float(uv[i, m, 1])])
    write_csv(path, ["camera", "frame", "marker", "u_px", "v_px"], rows,
              ["seeds: the operator's labels of the first two sampled frames of each camera",
               "units: pixels, u = column right, v = row down; frame = that camera's own index"], digits=3)
    return Path(path)


__all__ = ["Recomputed", "tracks_on_grid", "recompute", "standard_offset", "write_edited_trial", "write_seeds"]
