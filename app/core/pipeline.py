"""A whole take: video → detect → track → triangulate → angles, with progress and stop.

The cameras are processed in lock-step on camera 1's sampling grid (every
``every``-th frame from camera 1's first seed frame): for grid frame ``f``,
camera ``c`` reads its own frame ``f × ratios[c] + offsets[c]`` (ratio 1
unless the cameras record at different rates; outside its video → that
camera has no data there, and the frame is reported unpaired), detects the
markers in windows around the tracker's predictions
(:mod:`app.core.detect_fast`; a wide window where a marker has no blob in its
gate), assigns them, and the frame's 3-D points and angles are computed at
once, so a caller sees results "live" through ``on_sample``.

After each sample's 2-D step the cameras check one another
(:mod:`app.core.crosscheck`): lost markers are re-acquired through the other
camera or in 3-D, points inconsistent between cameras become gaps, and label
exchanges shared by both cameras are undone by the segment lengths.  After
the run, pairwise swaps in one camera are fixed and that camera re-tracked.

The frames are decoded ahead on a thread of :mod:`app.core.prefetch`; the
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
from app.core import crosscheck
from app.core import track as trk
from app.core.angles import JointAngles, apply_deviation, joint_angles
from app.core.calibration import Calibration
from app.core.detect import DetectSettings, detect
from app.core.detect_fast import detect_windows_fast, misses
from app.core.errors import ArmcapError, InputFileError
from app.core.io.tables import parse_float, parse_int, read_table
from app.core.markers import N_MARKERS
from app.core import prefetch
from app.core.triangulate import Reconstruction, reconstruct

SEED_SNAP_PX = 6.0          # a seed must lie this close to a detected blob


@dataclass
class CameraInput:
    video: Path
    calibration: Calibration
    seeds: np.ndarray                  # (2, M, 2) px at the camera's own seed frames
    seed_frames: tuple[int, int]       # that camera's own frame numbers
    detect: DetectSettings = field(default_factory=DetectSettings)


@dataclass
class TrialSpec:
    cameras: list[CameraInput]
    offsets: list[int]                 # own frame of camera c = camera-1 frame × ratios[c] + offsets[c]
    every: int = 1
    track: trk.TrackSettings = field(default_factory=trk.TrackSettings)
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

    def ratio(self, c: int) -> float:
        return 1.0 if not self.ratios else float(self.ratios[c])


@dataclass
class TrialResult:
    spec: TrialSpec
    frames: np.ndarray                 # (S,) camera-1 frame numbers of the samples
    fps: float
    tracks: list[trk.TrackResult]      # per camera, on its own frames
    own_frames: np.ndarray             # (C, S) each camera's own frame per sample, −1 = no frame
    rec: Reconstruction
    angles: JointAngles
    corrected: JointAngles | None
    swaps_fixed: list[dict]
    unpaired: dict
    stopped: bool = False

    @property
    def time_s(self) -> np.ndarray:
        return (self.frames - self.frames[0]) / self.fps if len(self.frames) else np.zeros(0)


# --------------------------------------------------------------------------- seeds
def read_seeds(path, n_cameras: int, n_markers: int = N_MARKERS):
    """Seeds CSV ``camera,frame,marker,u_px,v_px`` -> per camera (frames (2,), uv (2, M, 2)).

    Each camera needs its two first sampled frames, every marker labelled."""
    t = read_table(path, ["camera", "frame", "marker", "u_px", "v_px"], what="seeds")
    per: dict[int, dict[int, dict[int, tuple]]] = {}
    for cells, no in zip(t.rows, t.row_numbers):
        c = parse_int(cells[0], path, no, "camera")
        if not 1 <= c <= n_cameras:
            raise InputFileError(f"camera {c} outside 1..{n_cameras}", path, row=no, column="camera")
        f = parse_int(cells[1], path, no, "frame")
        m = parse_int(cells[2], path, no, "marker")
        if not 1 <= m <= n_markers:
            raise InputFileError(f"marker {m} outside 1..{n_markers}", path, row=no, column="marker")
        per.setdefault(c, {}).setdefault(f, {})[m] = (parse_float(cells[3], path, no, "u_px"),
                                                     parse_float(cells[4], path, no, "v_px"))
    out = []
    for c in range(1, n_cameras + 1):
        frames = sorted(per.get(c, {}))
        if len(frames) != 2:
            raise InputFileError(f"camera {c} has seeds in {len(frames)} frame(s); label markers 1-{n_markers} "
                                 "in exactly the first two sampled frames", path)
        uv = np.full((2, n_markers, 2), np.nan)
        for i, f in enumerate(frames):
            for m in range(1, n_markers + 1):
                if m not in per[c][f]:
                    raise InputFileError(f"camera {c} frame {f}: marker {m} is not labelled", path)
                uv[i, m - 1] = per[c][f][m]
        out.append((tuple(frames), uv))
    return out


def _snap_seeds(cam_no: int, frames, seeds, images, settings: DetectSettings):
    """Move each seed onto the nearest detected blob; name any seed with none near.

    Blobs are looked for in windows around the seeds (grown until every blob
    is whole).  Returns (seeds (2, M, 2), the largest seeded blob's radius in
    px, the detections (N, 2) of each seed frame)."""
    out = seeds.copy()
    radius = 0.0
    dets = []
    for i in range(2):
        found = detect(images[i], settings, predictions=seeds[i])
        uv = found.as_uv()
        dets.append(uv)
        for m in range(seeds.shape[1]):
            d = np.hypot(*(uv - seeds[i, m]).T) if len(uv) else np.array([np.inf])
            j = int(np.argmin(d))
            if d[j] > SEED_SNAP_PX:
                near = f"nearest blob {d[j]:.1f} px away" if np.isfinite(d[j]) else "no blob near it"
                raise ArmcapError(f"seed of marker {m + 1} in camera {cam_no} frame {frames[i]} matches no "
                                  f"detected marker ({near}; threshold {settings.threshold}); check the label "
                                  "or the detection settings")
            out[i, m] = uv[j]
            radius = max(radius, float(np.sqrt(found.area[j] / np.pi)))
    return out, radius, dets


# --------------------------------------------------------------------------- the run
def _open(video):
    from app.core.video import open_video
    return open_video(video)


def process_trial(spec: TrialSpec, progress=None, should_stop=None, on_sample=None) -> TrialResult:
    """Process one take.  ``on_sample(j, frame, xyz (M, 3), angles (K,))`` is
    called after each sample (for live plots)."""
    C = len(spec.cameras)
    if C < 2:
        raise ArmcapError("a take needs at least two cameras")
    if len(spec.offsets) != C or spec.offsets[0] != 0:
        raise ArmcapError("offsets: one per camera, camera 1's being 0")
    sources = []
    try:
        for c, cam in enumerate(spec.cameras):
            try:
                src = _open(cam.video)
            except ArmcapError as err:
                raise ArmcapError(f"camera {c + 1} is unreadable: {err}") from None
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
    from app.core.sync import check_rates

    if spec.ratios is not None and (len(spec.ratios) != len(sources) or spec.ratio(0) != 1.0):
        raise ArmcapError("pairing ratios: one per camera, camera 1's being 1")
    for c in range(1, len(sources)):
        r = spec.ratio(c)
        if not r > 0:
            raise ArmcapError(f"camera {c + 1}: the pairing ratio must be positive (got {r:g})")
        try:
            check_rates(sources[0].fps, sources[c].fps, None if spec.ratios is None else r)
        except ArmcapError as err:
            raise ArmcapError(f"camera {c + 1}: {err}") from None
        step = spec.every * r
        if abs(step - round(step)) > 1e-9:
            raise ArmcapError(f"camera {c + 1} records {r:g} frames per camera-1 frame, so sampling every "
                              f"{spec.every} camera-1 frames falls between its frames; choose a step that "
                              f"makes every × {r:g} a whole number")


def _own_frame(spec: TrialSpec, c: int, f):
    """Camera c's own frame(s) for camera-1 frame(s) ``f``."""
    return np.rint(np.asarray(f) * spec.ratio(c)).astype(np.int64) + spec.offsets[c]


def _grid(spec: TrialSpec, sources):
    every = spec.every
    f0 = spec.cameras[0].seed_frames[0]
    for c, cam in enumerate(spec.cameras):
        a, b = cam.seed_frames
        step = int(round(every * spec.ratio(c)))
        if b - a != step:
            raise ArmcapError(f"camera {c + 1}'s seeds are at frames {a} and {b}, {b - a} apart, but the sampling "
                              f"step is {step} of its frames: label the first two sampled frames")
        want = int(_own_frame(spec, c, f0))
        if a != want or abs(f0 * spec.ratio(c) - round(f0 * spec.ratio(c))) > 1e-9:
            raise ArmcapError(f"camera {c + 1}'s first seed frame {a} is not the frame that meets camera 1's "
                              f"frame {f0} with the offset {spec.offsets[c]} (expected {want})")
    n1 = len(sources[0])
    last = n1 - 1 if spec.end_frame is None else min(spec.end_frame, n1 - 1)
    frames = np.arange(f0, last + 1, every)
    own = np.array([_own_frame(spec, c, frames) for c in range(len(spec.cameras))])
    for c, s in enumerate(sources):
        own[c][(own[c] < 0) | (own[c] >= len(s))] = -1
    return frames, own


def _run(spec, sources, progress, should_stop, on_sample) -> TrialResult:
    frames, own = _grid(spec, sources)
    seeds = [(c, f) for c, cam in enumerate(spec.cameras) for f in cam.seed_frames]
    feed = prefetch.open_prefetch(sources, prefetch.frame_order(own[:, 2:], first=seeds))
    try:
        imgs = [[feed.get(c, f) for f in cam.seed_frames] for c, cam in enumerate(spec.cameras)]
        results, trackers, dets, rigid_ref = _start(spec, frames, imgs)
        xyz = np.full((len(frames), results[0].uv.shape[1], 3), np.nan)
        done, stopped = _loop(spec, feed, results, trackers, dets, own, frames, xyz, progress, should_stop,
                              on_sample, rigid_ref)
    finally:
        feed.close()
    return _finish(spec, sources, frames, own, results, dets, done, stopped)


def _start(spec, frames, seed_images):
    """The seeded samples: per camera its track (seeds snapped to blobs), tracker, detections; the rigid distances."""
    S = len(frames)
    M = spec.cameras[0].seeds.shape[1]
    ts = spec.track
    results, radii = [], []
    dets = [[np.zeros((0, 2))] * S for _ in spec.cameras]
    for c, cam in enumerate(spec.cameras):
        seeds, radius, seed_dets = _snap_seeds(c + 1, cam.seed_frames, cam.seeds, seed_images[c], cam.detect)
        radii.append(radius)
        res = trk.TrackResult(np.full((S, M, 2), np.nan), np.zeros((S, M), np.int8), np.zeros((S, M)),
                              np.full((S, M, 2), np.nan), np.full((S, M), -1, np.int64),
                              _own_frame(spec, c, frames), ts)
        for i in range(min(2, S)):
            res.uv[i] = seeds[i]
            res.status[i] = trk.PointStatus.SEEDED
            res.confidence[i] = 1.0
            dets[c][i] = seed_dets[i]
        results.append(res)
    trackers = [trk.Tracker(r.uv[:2], r.status[:2], r.frames[:2], ts) for r in results]
    for t, r in zip(trackers, radii):
        t.marker_radius_px = r            # windows must hold a whole marker beyond the gate
    return results, trackers, dets, crosscheck.rigid_reference(spec, results)


def _loop(spec, feed, results, trackers, dets, own, frames, xyz, progress, should_stop, on_sample, rigid_ref):
    C, S = len(results), len(frames)
    done, stopped = 0, False
    for j in range(S):
        if should_stop is not None and should_stop():
            stopped = True
            break
        if j >= 2:
            for c in range(C):
                if own[c, j] < 0:
                    continue
                dets[c][j] = _track_step(feed.get(c, int(own[c, j])), spec.cameras[c].detect, results[c],
                                         trackers[c], j)
            crosscheck.check_sample(spec, results, trackers, dets, own, frames, j, rigid_ref)
        done = j + 1
        if on_sample is not None:                                 # live: this sample's 3-D and angles
            uvj = np.stack([r.uv[j] for r in results])[:, None]  # (C, 1, M, 2)
            xyz[j] = reconstruct([cam.calibration for cam in spec.cameras], uvj).xyz[0]
            aj = joint_angles(xyz[j:j + 1], spec.m_ratio, spec.convention)
            on_sample(j, int(frames[j]), xyz[j].copy(), aj.values[0].copy())
        if progress is not None:
            progress(done, S)
    return done, stopped


def _finish(spec, sources, frames, own, results, dets, done, stopped) -> TrialResult:
    C = len(results)
    n = done
    frames, own = frames[:n], own[:, :n]
    for c in range(C):
        results[c] = _cut(results[c], n)
        dets[c] = dets[c][:n]
    swaps = [] if stopped else crosscheck.fix_swaps(spec, results, dets)
    cals = [cam.calibration for cam in spec.cameras]
    uv = np.stack([r.uv for r in results])
    rec = reconstruct(cals, uv)
    filled = np.stack([r.status == trk.PointStatus.FILLED for r in results]).any(axis=0) \
        if hasattr(trk.PointStatus, "FILLED") else None
    ang = joint_angles(rec.xyz, spec.m_ratio, spec.convention, filled=filled)
    corr = apply_deviation(ang, spec.standard_offset_deg) if spec.standard_offset_deg is not None else None
    unpaired = {f"camera{c + 1}": _unpaired(c, spec, sources, frames) for c in range(C)}
    return TrialResult(spec, frames, float(sources[0].fps), results, own, rec, ang, corr, swaps, unpaired, stopped)


def _unpaired(c, spec, sources, frames) -> list[int]:
    """Own frames of camera c in its sampling grid that meet no frame of camera 1."""
    if not len(frames):
        return []
    r, off = spec.ratio(c), spec.offsets[c]
    step = int(round(spec.every * r))
    start = spec.cameras[c].seed_frames[0]
    own_grid = np.arange(start % step, len(sources[c]), step)
    paired = set(_own_frame(spec, c, frames).tolist())
    n1 = len(sources[0])
    partner = (own_grid - off) / r                 # the camera-1 frame each would meet
    return [int(f) for f, g in zip(own_grid, partner)
            if f not in paired and not (0 <= g < n1 and g < frames[0])]


def _cut(r: trk.TrackResult, n: int) -> trk.TrackResult:
    return replace(r, **{k: getattr(r, k)[:n].copy() for k in
                         ("uv", "status", "confidence", "predicted", "det_index", "frames")})


def _track_step(img, dsettings, res, tracker: trk.Tracker, j) -> np.ndarray:
    """Detect in windows around the predictions and label sample j of ``res``.

    A predicted marker with no blob within its gate is looked for again in a
    wide window (three times the largest gate: what the cross-checks search,
    a fast move, a reappearing marker); the whole frame is searched only when
    no marker has a prediction, or with the thesis method."""
    frame = res.frames[j]
    pred = tracker.predict(frame)
    fin = np.isfinite(pred).all(axis=1)
    uv = None
    if dsettings.method == "modern" and fin.any():
        r = getattr(tracker, "marker_radius_px", 8.0)
        gate = tracker.gate()[fin]
        P = pred[fin]
        # a marker within its gate lies wholly in its window (a bigger blob is cut, and grown)
        base = np.maximum(dsettings.window, (2 * (gate + r + 2)).astype(int))
        wide = max(int(base.max()), int(2 * (3 * tracker.settings.max_gate_px + r + 2)))
        sizes = base
        for _attempt in range(2):
            fast = detect_windows_fast(img, dsettings, P, sizes, getattr(tracker, "shift_hint", (0.0, 0.0)))
            if fast is None:                     # no reference marker in view, or a blob not grown whole
                ds = replace(dsettings, window=int(sizes.max()))
                uv = detect(img, ds, predictions=P).as_uv()
            else:
                uv, tracker.shift_hint = fast
            miss = misses(P, uv, gate)
            if not miss.any() or (sizes[miss] >= wide).all():
                break
            sizes = np.where(miss, wide, base)
    if uv is None:
        uv = detect(img, dsettings).as_uv()
    res.uv[j], res.status[j], res.confidence[j], res.det_index[j], res.predicted[j] = tracker.step(uv, frame)
    return uv


# --------------------------------------------------------------------------- files
def write_trial(result: TrialResult, out_dir, extra: dict | None = None) -> Path:
    """Write the processed-trial folder (docs/FORMATS.md)."""
    from app.core.fileio import atomic_write_text
    from app.core.io.results import write_angles, write_points3d, write_summary, write_tracks
    from app.core.study import trial_ranges

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    spec = result.spec
    src = f"subject {spec.subject} task {spec.task} trial {spec.trial}".strip()
    for c, r in enumerate(result.tracks):
        write_tracks(out / f"camera{c + 1}_tracks.csv", c + 1, result.own_frames[c], r.uv, r.status, r.confidence,
                     spec.cameras[c].video, keep=result.own_frames[c] >= 0)
        spec.cameras[c].calibration.save(out / f"calibration{c + 1}.json")
    filled = np.stack([r.status == trk.PointStatus.FILLED for r in result.tracks]).any(axis=0)
    write_points3d(out / "points3d.csv", result.frames, result.rec, filled=filled, extra_comments=[src])
    write_angles(out / "angles.csv", result.frames, result.time_s, result.angles, [src])
    if result.corrected is not None:
        write_angles(out / "angles_corrected.csv", result.frames, result.time_s, result.corrected, [src])
    s0, s1 = task_window(result)
    window = [f"ranges over camera-1 frames {int(result.frames[s0])}..{int(result.frames[s1])} (the task)"] \
        if len(result.frames) else []
    write_summary(out / "summary.csv", trial_ranges(result.angles, s0, s1), result.angles.description,
                  [src, *window],
                  corrected=trial_ranges(result.corrected, s0, s1) if result.corrected is not None else None)
    sync = {"offsets": list(map(int, spec.offsets)), **(spec.sync or {"method": "manual"}),
            "ratios": [spec.ratio(c) for c in range(len(spec.cameras))], "unpaired": result.unpaired}
    atomic_write_text(out / "sync.json", json.dumps(sync, indent=1, default=_json_default) + "\n")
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
        "track_settings": spec.track.to_dict(),
        "swaps_fixed": result.swaps_fixed, "stopped": result.stopped,
        "standard": None if spec.standard_offset_deg is None else {
            "offset_deg": dict(zip(result.angles.columns, map(float, spec.standard_offset_deg)))},
        "software": f"armcap {__version__}",
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }
    if extra:
        meta.update(extra)
    atomic_write_text(out / "trial.json", json.dumps(meta, indent=1, default=_json_default) + "\n")
    return out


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


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)
