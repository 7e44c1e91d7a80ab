"""A whole take: video → detect → track → triangulate → angles, with progress and stop.

The cameras are processed in lock-step on camera 1's sampling grid (every
``every``-th frame from camera 1's first seed frame): for grid frame ``f``,
camera ``c`` reads its own frame ``f × ratios[c] + offsets[c]`` (ratio 1
unless the cameras record at different rates; outside its video → that
camera has no data there, and the frame is reported unpaired), detects the
markers in windows around the tracker's predictions
(:mod:`app.core.detect.windows`; a wide window where a marker has no blob in its
gate), assigns them, and the frame's 3-D points and angles are computed at
once, so a caller sees results "live" through ``on_sample``.

After each sample's 2-D step the cameras check one another
(:mod:`app.core.ident.crosscheck`): lost markers are re-acquired through the other
camera or in 3-D, points inconsistent between cameras become gaps, and label
exchanges shared by both cameras are undone by the segment lengths.  After
the run, pairwise swaps in one camera are fixed and that camera re-tracked.

The frames are decoded ahead on a thread of :mod:`app.core.video.prefetch`; the
caller's side knows nothing about threads: ``progress(done, total)`` reports
and ``should_stop()`` is polled once per sample (a stop returns what was
done, marked ``stopped``).
"""
from __future__ import annotations

import datetime as _dt
import gc
import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from app import __version__
from app.core.calib.calibration import Calibration
from app.core.calib.triangulate import Reconstruction, reconstruct
from app.core.detect.settings import DetectSettings
from app.core.errors import ArmcapError, InputFileError
from app.core.files.tables import parse_float, parse_int, read_table
from app.core.ident.markerset import MarkerSet, default_set
from app.core.ident.track_types import PointStatus, TrackResult, TrackSettings
from app.core.kinematics.angles import JointAngles, apply_deviation, joint_angles
from app.core.kinematics.markers import N_MARKERS


@dataclass
class CameraInput:
    video: Path
    calibration: Calibration
    seeds: np.ndarray                  # (K, M, 2) px at the camera's own seed frames (K = 1 or 2)
    seed_frames: tuple[int, ...]       # that camera's own frame numbers, anywhere in its video
    detect: DetectSettings = field(default_factory=DetectSettings)


@dataclass
class TrialSpec:
    cameras: list[CameraInput]
    offsets: list[int]                 # own frame of camera c = camera-1 frame × ratios[c] + offsets[c]
    every: int = 1
    track: TrackSettings = field(default_factory=TrackSettings)
    m_ratio: float = 1.0 / 3.0
    ruler_mm: float | None = None
    convention: str = "thesis"
    end_frame: int | None = None       # last camera-1 frame to process
    task_start: int | None = None      # camera-1 frame where the task starts (performance time, tables)
    task_end: int | None = None        # ... and ends
    standard_offset_deg: np.ndarray | None = None
    subject: str = ""
    task: str = ""
    trial: str = ""
    sync: dict = field(default_factory=dict)
    ratios: list[float] | None = None  # camera-c frames per camera-1 frame (None: all 1, same frame rate)
    start_frame: int | None = None     # first camera-1 frame to output (None: as far back as the seeds track)
    markers: MarkerSet = field(default_factory=default_set)
    gate_px: float = 2.0               # a 3-D point reprojecting worse than this is never used for angles
    gate_mm: float = 3.0               # ... or whose rays miss each other by more than this (QTM's 3 mm)
    dense: bool = False                # track on every frame even when the output is every k-th
    sync_result: object = None         # the automatic offset's SyncResult (verified by the tracks after the run)
    detect_source: list[str] | None = None   # per camera: how its detection settings were chosen
    seed_labels: dict = field(default_factory=lambda: {"source": "operator"})   # or the automatic identification
    gate_source: str = ""              # where gate_mm came from (--gate-mm, or the calibration's own error)
    geometry: object = None            # the offset's GeometryResult when the tracks' geometry decided it
    subframe: float | None = None      # camera 2 lags a further fraction of a frame: its 2-D points are
                                       # interpolated to camera 1's instants for the 3-D (flagged interpolated)
    field_offset: int | None = None    # interlaced footage: camera 2's offset in fields, found at field rate
    woven: bool | None = None          # camera 1 weaves two fields per frame (judged beside the motion
                                       # score; None: not looked at)

    def track_step(self) -> int:
        """Camera-1 frames between tracked samples (1 with dense tracking)."""
        return 1 if self.dense else int(self.every)

    def ratio(self, c: int) -> float:
        return 1.0 if not self.ratios else float(self.ratios[c])


@dataclass
class TrialResult:
    spec: TrialSpec
    frames: np.ndarray                 # (S,) camera-1 frame numbers of the samples
    fps: float
    tracks: list[TrackResult]      # per camera, on its own frames
    own_frames: np.ndarray             # (C, S) each camera's own frame per sample, −1 = no frame
    rec: Reconstruction
    angles: JointAngles
    corrected: JointAngles | None
    swaps_fixed: list[dict]
    unpaired: dict
    stopped: bool = False
    ident: dict = field(default_factory=dict)          # exchanges corrected, ambiguous points, gates, events
    over_gate: np.ndarray | None = None                 # (S, M) points over a residual gate (not used for angles)
    residual_mm: np.ndarray | None = None               # (S, M) the residual at the point, mm
    frames_tracked: int = 0            # video frames (all cameras) decoded, detected and labelled, output or not
    interpolated: np.ndarray | None = None              # (S, M) 3-D points made with camera 2 interpolated in time

    @property
    def time_s(self) -> np.ndarray:
        return (self.frames - self.frames[0]) / self.fps if len(self.frames) else np.zeros(0)


# --------------------------------------------------------------------------- seeds
def read_seeds(path, n_cameras: int, n_markers: int = N_MARKERS):
    """Seeds CSV ``camera,frame,marker,u_px,v_px`` -> per camera (frames (K,), uv (K, M, 2)).

    Each camera is labelled on its own frames: one frame, or two (e.g. the
    first two of its video), anywhere in the take; every marker in each."""
    t = read_table(path, ["camera", "frame", "marker", "u_px", "v_px"], what="seeds")
    per: dict[int, dict[int, dict[int, tuple]]] = {}
    for cells, no in zip(t.rows, t.row_numbers):
        c = parse_int(cells[0], path, no, "camera")
        if not 1 <= c <= n_cameras:
            raise InputFileError(f"camera {c} outside 1..{n_cameras}", path, row=no, column="camera")
        f = parse_int(cells[1], path, no, "frame")
        if f < 0:
            raise InputFileError(f"frame {f} is negative; frames are numbered from 0", path, row=no, column="frame")
        m = parse_int(cells[2], path, no, "marker")
        if not 1 <= m <= n_markers:
            raise InputFileError(f"marker {m} outside 1..{n_markers} (the marker set has {n_markers} markers; "
                                 "--markers N or --marker-set FILE for another set)", path, row=no, column="marker")
        if m in per.get(c, {}).get(f, {}):
            raise InputFileError(f"camera {c} frame {f} marker {m} is labelled twice; keep one row", path, row=no)
        per.setdefault(c, {}).setdefault(f, {})[m] = (parse_float(cells[3], path, no, "u_px"),
                                                     parse_float(cells[4], path, no, "v_px"))
    out = []
    for c in range(1, n_cameras + 1):
        frames = sorted(per.get(c, {}))
        if len(frames) not in (1, 2):
            raise InputFileError(f"camera {c} has seeds in {len(frames)} frame(s); label markers 1-{n_markers} "
                                 "in one or two frames of each camera (its own frame numbers, e.g. the first "
                                 "two of its video)", path)
        uv = np.full((len(frames), n_markers, 2), np.nan)
        for i, f in enumerate(frames):
            for m in range(1, n_markers + 1):
                if m not in per[c][f]:
                    raise InputFileError(f"camera {c} frame {f}: marker {m} is not labelled", path)
                uv[i, m - 1] = per[c][f][m]
        out.append((tuple(frames), uv))
    from app.core.pipeline.preflight import check_seed_frames
    check_seed_frames(out, path)             # a camera's two seed frames agree (no exchange in one of them)
    return out


# --------------------------------------------------------------------------- the run
def _open(video):
    """The video, reading the frames each camera's tracking alone already decoded from them."""
    from app.core.pipeline.camera_tracks import with_kept_frames
    from app.core.video.source import open_video
    return with_kept_frames(open_video(video), video)


def process_trial(spec: TrialSpec, progress=None, should_stop=None, on_sample=None) -> TrialResult:
    """Process one take.  ``on_sample(j, frame, xyz (M, 3), angles (K,))`` is
    called after each output sample is labelled (for live plots; the order
    follows the sweeps, forward from the seeds, then backward)."""
    C = len(spec.cameras)
    if C < 2:
        raise ArmcapError("a take needs at least two cameras")
    if len(spec.offsets) != C or spec.offsets[0] != 0:
        raise ArmcapError("offsets: one per camera, camera 1's being 0")
    M = spec.markers.n
    for c, cam in enumerate(spec.cameras):
        if np.asarray(cam.seeds).shape[1] != M:
            raise ArmcapError(f"camera {c + 1}'s seeds label {np.asarray(cam.seeds).shape[1]} markers but the "
                              f"marker set '{spec.markers.name}' has {M}; give --markers or --marker-set to match")
    sources = []
    try:
        for c, cam in enumerate(spec.cameras):
            try:
                src = _open(cam.video)
            except ArmcapError as err:
                raise ArmcapError(f"camera {c + 1} is unreadable: {err}") from None
            from app.core.pipeline.preflight import (
                check_timing,  # dropped/duplicated frames: refused, with their numbers
            )
            check_timing(src, c + 1)
            size = cam.calibration.image_size
            if size and tuple(size) != (src.width, src.height):
                raise ArmcapError(f"camera {c + 1}: calibration image size {size[0]}×{size[1]} differs from the "
                                  f"video's {src.width}×{src.height} ({cam.video}); recalibrate this camera")
            sources.append(src)
        _check_rates(spec, sources)
        # The loop makes no reference cycles, but its many small arrays trigger the cyclic
        # collector, whose full passes over the heap (numpy, scipy, numba: ~10^5 objects)
        # cost ~10 % of a take: it is paused for the take and resumed after.
        paused = gc.isenabled()
        gc.disable()
        try:
            return _run(spec, sources, progress, should_stop, on_sample)
        finally:
            if paused:
                gc.enable()
    finally:
        for s in sources:
            s.close()


def _check_rates(spec: TrialSpec, sources) -> None:
    """Cameras at different frame rates pair only with a stated ratio that agrees with the rates,
    and one that puts every sample of every camera on a whole frame."""
    from app.core.sync.offset import check_rates

    if spec.ratios is not None and (len(spec.ratios) != len(sources) or spec.ratio(0) != 1.0):
        raise ArmcapError("pairing ratios: one per camera, camera 1's being 1")
    f0 = spec.cameras[0].seed_frames[0]
    for c in range(1, len(sources)):
        r = spec.ratio(c)
        if not r > 0:
            raise ArmcapError(f"camera {c + 1}: the pairing ratio must be positive (got {r:g})")
        try:
            check_rates(sources[0].fps, sources[c].fps, None if spec.ratios is None else r)
        except ArmcapError as err:
            raise ArmcapError(f"camera {c + 1}: {err}") from None
        step = spec.every * r
        if abs(step - round(step)) > 1e-9 or abs(f0 * r - round(f0 * r)) > 1e-9:
            raise ArmcapError(f"camera {c + 1} records {r:g} frames per camera-1 frame, so sampling every "
                              f"{spec.every} camera-1 frames from frame {f0} falls between its frames; choose a "
                              f"step and a first camera-1 seed frame that make frame × {r:g} whole numbers")


def _own_frame(spec: TrialSpec, c: int, f):
    """Camera c's own frame(s) for camera-1 frame(s) ``f``."""
    return np.rint(np.asarray(f) * spec.ratio(c)).astype(np.int64) + spec.offsets[c]


def _run(spec, sources, progress, should_stop, on_sample) -> TrialResult:
    from app.core.ident import crosscheck, exchange, merges
    from app.core.ident import take as tk

    lengths = [len(s) for s in sources]
    frames, own = tk.make_grid(spec, lengths)
    if not len(frames):
        raise ArmcapError("no sample to process: the videos and the offset leave no frame on the sampling grid")
    plan = tk.seed_plan(spec, frames, own, lengths)
    S, C, M = len(frames), len(spec.cameras), spec.markers.n
    cals = [cam.calibration for cam in spec.cameras]
    results = [tk._new_result(S, M, _own_frame(spec, c, frames), spec.track) for c in range(C)]
    st = tk.TakeState(spec, spec.markers, cals, frames, own, results, [[np.zeros((0, 2))] * S for _ in range(C)],
                      [None] * C, fps=float(sources[0].fps))
    st.rigid_pairs = np.array([(a - 1, b - 1) for a, b in spec.markers.rigid_pairs()], int).reshape(-1, 2)
    # output samples: where camera 1 has a frame (and from the start frame on, if one is set)
    out = own[0] >= 0
    if spec.start_frame is not None:
        out &= frames >= spec.start_frame
    if spec.track_step() != spec.every:              # tracked on every frame, output every k-th
        out &= (frames - int(spec.cameras[0].seed_frames[0])) % spec.every == 0
    o = np.flatnonzero(out)
    if not len(o):
        raise ArmcapError("camera 1 has no frame on the sampling grid")
    index = {int(j): i for i, j in enumerate(o)}
    prefix, last = [], []
    for c, cam in enumerate(spec.cameras):
        dense, (a, b) = plan[c]
        need = {int(f) for f in own[c, :b + 1] if f >= 0} | set(dense or ()) | {int(f) for f in cam.seed_frames}
        prefix += [(c, f) for f in sorted(need)]
        last.append(b)
    stream_own = own.copy()
    for c, b in enumerate(last):
        stream_own[c, :b + 1] = -1
    from app.core.video import prefetch
    store = tk.FrameStore(sources, prefix, prefetch.frame_order(stream_own))
    live = on_sample is not None
    stopped = False
    try:
        obs = tk.start(st, store, plan)
        anchors = st.anchors

        def permute(c, mapping, j):                      # the camera's seeded samples too
            _permute_camera(st, c, mapping, max(j, anchors[c][1]))

        def after(j, moved):
            if st.rigid_ref is None and sum(np.isfinite(r.uv[j]).all() for r in st.results) >= 2:
                exchange.check_seeds(st, j, permute)
            if moved:
                rec = crosscheck.check_sample(st, j, moved)
                exchange.check(st, j, moved, *(rec or (None, None)))
                merges.check_merges(st, j, moved)
            elif st.rigid_ref is not None:
                exchange.remember(st, j)
            exchange.window_step(st, j)
            if live and j in index:
                xyz = reconstruct(cals, st.uv(j)[:, None]).xyz[0]
                aj = _angles(spec, xyz[None])
                on_sample(index[j], int(frames[j]), xyz.copy(), aj.values[0].copy())

        J0 = min(a for a, _ in anchors)
        J1 = max(a for a, _ in anchors)
        total = (S - J0) + J1
        for c in range(C):
            st.trackers[c] = tk.tracker_from(obs[c], +1, spec.track, st.radius_px[c])
        done, stopped = tk.sweep(st, store, range(J0, S), +1, [lambda j, b=b: j > b for _, b in anchors], after,
                                 should_stop, progress, 0, total)
        exchange.window_flush(st)
        if not stopped and J1 > 0:
            st.normals = {}
            for j in range(J1, S):                      # the backward sweep's trusted start
                if st.rigid_ref is not None and np.isfinite(st.uv(j)).all():
                    exchange.remember(st, j)
                    break
            for c, (a, b) in enumerate(anchors):
                st.trackers[c] = None if a == 0 else tk.tracker_from(
                    tk.observations(st.results[c], a, min(a + 2, S - 1), -1), -1, spec.track, st.radius_px[c])
            _, stopped = tk.sweep(st, store, range(J1 - 1, -1, -1), -1, [lambda j, a=a: j < a for a, _ in anchors],
                                  after, should_stop, progress, done, total)
            exchange.window_flush(st)
    finally:
        store.close()
    if stopped and st.visited is not None:             # a stopped run returns the samples labelled so far
        o = o[st.visited[o]]
    return _finish(spec, sources, st, o, stopped)


def _permute_camera(st, c, mapping: dict, j: int) -> None:
    """Relabel camera c at samples 0..j (new label m takes old label mapping[m]) and its tracker."""
    r = st.results[c]
    new = np.arange(st.M)
    for m, p in mapping.items():
        new[m] = p
    for k in ("uv", "status", "confidence", "predicted", "det_index"):
        a = getattr(r, k)
        a[:j + 1] = a[:j + 1][:, new]
    if st.trackers[c] is not None:
        st.trackers[c].relabel(new)
    old_to_new = {int(o): m for m, o in enumerate(new)}
    st.followed = {(cc, k, old_to_new[m] if cc == c and k <= j else m) for cc, k, m in st.followed}


def _angles(spec, xyz, filled=None):
    """Joint angles where the marker set defines them (the arm's seven), else none."""
    if spec.markers.has_angles:
        return joint_angles(xyz, spec.m_ratio, spec.convention, filled=filled)
    F = xyz.shape[0]
    z = np.zeros((F, 0))
    return JointAngles(values=z, columns=[], convention=spec.convention, gimbal=np.zeros((F, 3), bool),
                       degenerate=np.zeros((F, 4), bool), missing=~np.isfinite(xyz).all(axis=(1, 2)),
                       filled=np.zeros(F, bool) if filled is None else np.asarray(filled, bool).any(axis=1),
                       m_ratio=spec.m_ratio, notes=[f"marker set '{spec.markers.name}' defines no joint angles"])


def points_and_angles(spec, cals, uv, filled):
    """The 3-D points of labelled pixels ``uv (C, S, M, 2)``, their residual gates and the angles
    (raw, and corrected when ``spec`` has an initial deviation): ``(rec, gated, angles, corrected)``.
    Points over a gate are left out of the angles.  Used for a processed take and for an edited one."""
    from app.core.ident.gates import apply_gates

    rec = reconstruct(cals, uv)
    gated = apply_gates(spec, cals, rec)
    return (rec, gated, *gated_angles(spec, rec.xyz, gated["over"], filled))


def gated_angles(spec, xyz, over, filled):
    """``(angles, corrected or None)`` of 3-D points ``xyz (S, M, 3)`` with the points ``over (S, M)``
    a residual gate left out."""
    ang = _angles(spec, np.where(np.asarray(over, bool)[..., None], np.nan, xyz), filled=filled)
    corr = apply_deviation(ang, spec.standard_offset_deg) \
        if spec.standard_offset_deg is not None and spec.markers.has_angles else None
    return ang, corr


def _finish(spec, sources, st, keep, stopped) -> TrialResult:
    from app.core.ident import crosscheck

    C = st.C
    if not stopped:                                  # a camera that froze pairs its frames with wrong instants
        from app.core.pipeline.preflight import check_frozen_cameras
        check_frozen_cameras([r.uv for r in st.results], st.own)
    frames, own = st.frames[keep].copy(), st.own[:, keep].copy()
    results = [_slice(r, keep) for r in st.results]
    dets = [[d[j] for j in keep] for d in st.dets]
    swaps = [] if stopped else crosscheck.fix_swaps(spec, results, dets)
    cals = [cam.calibration for cam in spec.cameras]
    filled = np.stack([r.status == PointStatus.FILLED for r in results]).any(axis=0)
    uv = np.stack([r.uv for r in results])
    interp = None
    if spec.subframe and C == 2:
        # camera 2 at camera 1's instants, from all its tracked samples (every frame) before the slicing
        full = st.results[1]
        uv[1], interp = subframe_points(full.uv, full.frames, own[1], float(spec.subframe), int(spec.track_step()))
    rec, gated, ang, corr = points_and_angles(spec, cals, uv, filled)
    unpaired = {f"camera{c + 1}": _unpaired(c, spec, sources, frames, own) for c in range(C)}
    ident = _ident_summary(st, results, keep, gated, swaps)
    seen = st.visited if st.visited is not None else np.ones(len(st.frames), bool)
    return TrialResult(spec, frames, float(sources[0].fps), results, own, rec, ang, corr, swaps, unpaired,
                       stopped, ident=ident, over_gate=gated["over"], residual_mm=gated["residual_mm"],
                       frames_tracked=int((st.own[:, seen] >= 0).sum()), interpolated=interp)


def subframe_points(uv, frames, own, subframe: float, step: int = 1):
    """Camera 2's points at camera 1's instants: its track ``uv (F, M, 2)`` on its own ``frames``
    interpolated in time (:func:`app.core.sync.geometry.tracks_at`: the cubic through the four
    frames around, between tracked frames one frame apart) to ``own + subframe`` for each
    sample's own frame ``own (S,)`` (−1 = none: no point).  Returns ``(uv (S, M, 2),
    interpolated (S, M))``; where a neighbour frame was not tracked the point of the whole-frame
    pairing is kept (not flagged).  A track sampled ``step`` > 1 frames apart is not interpolated (its
    points between are unknown): its points are returned as they are, none flagged."""
    from app.core.sync.geometry import tracks_at

    own = np.asarray(own)
    fr = np.asarray(frames)
    at = {int(f): i for i, f in enumerate(fr)}
    idx = np.array([at.get(int(f), -1) if f >= 0 else -1 for f in own], np.int64)
    plain = np.full((len(own),) + np.asarray(uv).shape[1:], np.nan)
    plain[idx >= 0] = np.asarray(uv)[idx[idx >= 0]]
    if step != 1 or not subframe:
        return plain, np.zeros(plain.shape[:2], bool)
    out = tracks_at(uv, fr, np.where(own >= 0, own + float(subframe), -1e9), max_gap=1.0, cubic=True)
    out[own < 0] = np.nan
    interp = np.isfinite(out).all(axis=-1)
    out[~interp] = plain[~interp]            # a neighbour frame untracked: the whole-frame pairing, unflagged
    return out, interp


def pair_subframe(result: TrialResult, subframe: float) -> TrialResult:
    """A processed take's 3-D points, gates and angles made again with camera 2 interpolated to
    camera 1's instants (``subframe``: its further lag in frames), those points flagged
    ``interpolated``; the tracks stay as tracked.  Only for two cameras tracked and output on
    every frame (otherwise the result is returned unchanged)."""
    spec = result.spec
    if len(spec.cameras) != 2 or spec.track_step() != 1 or spec.every != 1 or not subframe:
        return result
    spec2 = replace(spec, subframe=float(subframe))
    uv = np.stack([r.uv for r in result.tracks])
    own = np.asarray(result.own_frames[1])
    uv[1], interp = subframe_points(result.tracks[1].uv, own, own, float(subframe), 1)
    filled = np.stack([r.status == PointStatus.FILLED for r in result.tracks]).any(axis=0)
    rec, gated, ang, corr = points_and_angles(spec2, [c.calibration for c in spec.cameras], uv, filled)
    ident = dict(result.ident or {})
    ident["over_gate_points"] = int(gated["over"].sum())
    ident["gates"] = {**ident.get("gates", {}), "residual_mm_source": gated["gate_mm_source"]}
    return replace(result, spec=spec2, rec=rec, angles=ang, corrected=corr, over_gate=gated["over"],
                   residual_mm=gated["residual_mm"], interpolated=interp, ident=ident)


#: px: a field's point is the processed track's marker when it lies this near the woven frame's centre
FIELD_AGREE_PX = 8.0


def pair_fields(result: TrialResult, field_tracks, offset_fields: int) -> tuple[TrialResult, int]:
    """Interlaced footage whose cameras are an odd number of fields apart: the 3-D of camera-1
    frame ``n`` made again from camera 1's top field (field ``2 n``) and camera 2's field of the
    same instant (``2 n + offset_fields``: a bottom field), from each camera's field-rate tracks
    ``field_tracks [(uv (K, M, 2), fields (K,)), ...]`` (:mod:`app.core.pipeline.camera_tracks`).
    A field's point is used where it lies within :data:`FIELD_AGREE_PX` of the processed track's
    point of that marker (the woven frame's centre, between its two fields) and nearer it than any
    other marker's, or where the processed track lost the marker in that frame and no other
    marker's point is near; elsewhere the frame's own pairing stays.  Returns the result and the number
    of 3-D points paired at field instants (unchanged for an even offset)."""
    from app.core.sync.geometry import field_pairs

    spec = result.spec
    if len(spec.cameras) != 2 or offset_fields is None or not int(offset_fields) % 2:
        return result, 0
    (uv1, k1), (uv2, k2) = field_tracks
    own = np.asarray(result.own_frames)
    a, b = field_pairs(uv1, k1, uv2, k2, int(offset_fields), own[0])
    uv = np.stack([r.uv for r in result.tracks]).copy()
    ok = np.ones(uv.shape[1:3], bool)
    for c, f in enumerate((a, b)):
        d = np.linalg.norm(f[:, :, None, :] - uv[c][:, None, :, :], axis=-1)       # (S, M field, M processed)
        own_d = np.einsum("smm->sm", d)
        other = np.where(np.eye(d.shape[1], dtype=bool)[None], np.inf, d).min(axis=2)
        near = np.isfinite(own_d) & (own_d <= FIELD_AGREE_PX) & (own_d < other)
        # a woven frame the tracker lost (a fast marker combs into two half-blobs): its field's point
        # stands where no other marker's processed point is near it (the residual gates still apply)
        lost = ~np.isfinite(uv[c]).all(axis=-1) & np.isfinite(f).all(axis=-1) & ~(other <= FIELD_AGREE_PX)
        ok &= near | lost
    ok &= np.isfinite(a).all(axis=-1) & np.isfinite(b).all(axis=-1) & (own[1][:, None] >= 0)
    uv[0][ok], uv[1][ok] = a[ok], b[ok]
    filled = np.stack([r.status == PointStatus.FILLED for r in result.tracks]).any(axis=0)
    rec, gated, ang, corr = points_and_angles(spec, [c.calibration for c in spec.cameras], uv, filled)
    ident = dict(result.ident or {})
    ident["over_gate_points"] = int(gated["over"].sum())
    return replace(result, rec=rec, angles=ang, corrected=corr, over_gate=gated["over"],
                   residual_mm=gated["residual_mm"], ident=ident), int(ok.sum())


def _ident_summary(st, results, keep, gated, swaps) -> dict:
    amb = np.stack([r.status == PointStatus.AMBIGUOUS for r in results]).any(axis=0)
    index = {int(j): i for i, j in enumerate(keep)}
    lo, hi = (int(keep[0]), int(keep[-1])) if len(keep) else (0, -1)
    # every event inside the output span; 'sample' = the output sample at or after it
    events = [dict(e, sample=int(np.searchsorted(keep, e["sample"])), on_sample=e["sample"] in index)
              for e in st.events if lo <= e["sample"] <= hi]
    return {
        "marker_set": st.mset.name,
        "exchanges_corrected": sum(1 for e in events if e["kind"] in ("exchange", "seed_exchange")) + len(swaps),
        "ambiguous_points": int(amb.sum()),
        "ambiguous_samples": int(amb.any(axis=1).sum()),
        "over_gate_points": int(gated["over"].sum()),
        "gates": {"residual_px": gated["gate_px"], "residual_mm": gated["gate_mm"],
                  "residual_mm_source": gated["gate_mm_source"]},
        "events": events,
    }


def _unpaired(c, spec, sources, frames, own) -> list[int]:
    """Camera 1: its sampled frames that some other camera has no frame for.  Camera c > 1:
    the frames of its own sampling grid that meet no sampled frame of camera 1 (every one)."""
    if not len(frames):
        return []
    if c == 0:
        return [int(f) for f, o in zip(frames, (own[1:] < 0).any(axis=0)) if o]
    own_c = own[c]
    step = int(round(spec.every * spec.ratio(c)))
    phase = int(_own_frame(spec, c, frames[:1])[0]) % step
    own_grid = np.arange(phase, len(sources[c]), step)
    paired = set(int(f) for f in own_c if f >= 0)
    return [int(f) for f in own_grid if int(f) not in paired]


def _slice(r: TrackResult, sl) -> TrackResult:
    return replace(r, **{k: getattr(r, k)[sl].copy() for k in
                         ("uv", "status", "confidence", "predicted", "det_index", "frames")})


def _track_step(img, dsettings, res, tracker, j):
    from app.core.ident.take import track_step
    return track_step(img, dsettings, res, tracker, j)


# --------------------------------------------------------------------------- files
def write_trial(result: TrialResult, out_dir, extra: dict | None = None) -> Path:
    """Write the processed-trial folder (docs/FORMATS.md) as one transaction: the
    files go to a staging sibling, ``trial.json`` (with the run id and the files'
    hashes) last, then one rename replaces the old folder (see
    :func:`app.core.formats.trial_folder.write_trial_folder`); nothing of an earlier run stays."""
    from app.core.files.atomic import atomic_write_text
    from app.core.formats.results import write_angles, write_points3d, write_summary, write_tracks
    from app.core.formats.trial_folder import json_default, write_trial_folder
    from app.core.study.ranges import trial_ranges

    spec = result.spec
    src = f"subject {spec.subject} task {spec.task} trial {spec.trial}".strip()

    def _write_files(out: Path) -> None:
        for c, r in enumerate(result.tracks):
            write_tracks(out / f"camera{c + 1}_tracks.csv", c + 1, result.own_frames[c], r.uv, r.status,
                         r.confidence, spec.cameras[c].video, keep=result.own_frames[c] >= 0,
                         **_timing_kw(spec, c))
            spec.cameras[c].calibration.save(out / f"calibration{c + 1}.json")
        filled = np.stack([r.status == PointStatus.FILLED for r in result.tracks]).any(axis=0)
        write_points3d(out / "points3d.csv", result.frames, result.rec, filled=filled, extra_comments=[src],
                       over_gate=result.over_gate, residual_mm=result.residual_mm,
                       gates=(spec.gate_px, spec.gate_mm), names=spec.markers.markers,
                       interpolated=result.interpolated,
                       interpolated_note=None if result.interpolated is None else
                       "interpolated: 1 = camera 2's point interpolated in time to camera 1's instant (camera 2 "
                       f"lags {spec.offsets[1]} {float(spec.subframe or 0):+.3f} frames: sync.json)")
        write_angles(out / "angles.csv", result.frames, result.time_s, result.angles, [src])
        if result.corrected is not None:
            write_angles(out / "angles_corrected.csv", result.frames, result.time_s, result.corrected, [src])
        s0, s1 = task_window(result)
        window = [f"ranges over camera-1 frames {int(result.frames[s0])}..{int(result.frames[s1])} (the task)"] \
            if len(result.frames) else []
        idn = result.ident or {}
        quality = [f"identification: label exchanges corrected {idn.get('exchanges_corrected', 0)}; ambiguous "
                   f"points {idn.get('ambiguous_points', 0)} in {idn.get('ambiguous_samples', 0)} samples (gaps); "
                   f"points over the residual gate ({spec.gate_px:g} px / {spec.gate_mm:g} mm, not used) "
                   f"{idn.get('over_gate_points', 0)}"]
        if spec.gate_source:
            quality.append(f"residual gate in mm: {spec.gate_source}")
        write_summary(out / "summary.csv", trial_ranges(result.angles, s0, s1), result.angles.description,
                      [src, *window, *quality],
                      corrected=trial_ranges(result.corrected, s0, s1) if result.corrected is not None else None)
        sync = {"offsets": list(map(int, spec.offsets)), **(spec.sync or {"method": "manual"}),
                "ratios": [spec.ratio(c) for c in range(len(spec.cameras))], "unpaired": result.unpaired}
        atomic_write_text(out / "sync.json", json.dumps(sync, indent=1, default=json_default) + "\n")

    meta = {
        "schema_version": 1, "kind": "armcap.trial", "subject": spec.subject, "task": spec.task,
        "trial": spec.trial, "fps": result.fps, "every": spec.every, "frames": result.frames.tolist(),
        "start_frame": int(result.frames[task_window(result)[0]]) if len(result.frames) else None,
        "end_frame": int(result.frames[task_window(result)[1]]) if len(result.frames) else None,
        "first_sample_frame": int(result.frames[0]) if len(result.frames) else None,
        "m_ratio": spec.m_ratio, "ruler_mm": spec.ruler_mm, "units": "mm", "convention": spec.convention,
        "videos": [str(c.video) for c in spec.cameras],
        "calibrations": [f"calibration{c + 1}.json" for c in range(len(spec.cameras))],
        "offsets": list(map(int, spec.offsets)),
        "ratios": [spec.ratio(c) for c in range(len(spec.cameras))],
        "detect_settings": [c.detect.to_dict() for c in spec.cameras],
        "detect_settings_source": spec.detect_source or ["given"] * len(spec.cameras),
        "track_settings": spec.track.to_dict(),
        "swaps_fixed": result.swaps_fixed, "stopped": result.stopped,
        "identification": result.ident, "marker_set": spec.markers.to_dict(),
        "standard": None if spec.standard_offset_deg is None else {
            "offset_deg": dict(zip(result.angles.columns, map(float, spec.standard_offset_deg)))},
        "software": f"armcap {__version__}",
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }
    if extra:
        meta.update(extra)
    return write_trial_folder(out_dir, _write_files, meta)


def _timing_kw(spec, c: int) -> dict:
    """The pairing a camera's track file records in its header (offset, ratio)."""
    return {"offset": int(spec.offsets[c]), "ratio": float(spec.ratio(c))}


def task_window(result: TrialResult) -> tuple[int, int]:
    """Sample indices (first, last) of the task marks (the whole take if unmarked)."""
    fr = result.frames
    if not len(fr):
        return 0, -1
    a = 0 if result.spec.task_start is None else int(np.searchsorted(fr, result.spec.task_start))
    b = len(fr) - 1 if result.spec.task_end is None else int(np.searchsorted(fr, result.spec.task_end, "right")) - 1
    a = min(max(a, 0), len(fr) - 1)
    b = min(max(b, a), len(fr) - 1)
    return a, b


