"""A whole take: video → detect → track → triangulate → angles, with progress and stop.

The cameras are processed in lock-step on camera 1's sampling grid (every
``every``-th frame from camera 1's first seed frame): for grid frame ``f``,
camera ``c`` reads its own frame ``f + offsets[c]`` (outside its video → that
camera has no data there, and the frame is reported unpaired), detects the
markers in windows around the tracker's predictions (full frame where a
marker is not found), assigns them, and the frame's 3-D points and angles are
computed at once, so a caller sees results "live" through ``on_sample``.

Afterwards, label swaps are looked for with the other camera: a frame whose
reprojection residual is large for two markers is re-tried with those two
labels swapped in each camera; a swap that brings the residuals down is kept
and the camera is re-tracked from there.

Nothing here knows about threads: ``progress(done, total)`` reports and
``should_stop()`` is polled once per sample (a stop returns what was done,
marked ``stopped``).
"""
from __future__ import annotations

import datetime as _dt
import json
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from app import __version__
from app.core import track as trk
from app.core.angles import JointAngles, apply_deviation, joint_angles
from app.core.calibration import Calibration
from app.core.detect import DetectSettings, detect, detect_windows_fast
from app.core.errors import ArmcapError, InputFileError
from app.core.io.tables import parse_float, parse_int, read_table
from app.core.markers import N_MARKERS
from app.core.triangulate import Reconstruction, reconstruct

SEED_SNAP_PX = 6.0          # a seed must lie this close to a detected blob
SWAP_RESIDUAL_PX = 1.0      # residual above which a point is inconsistent between cameras (noise: ~0.05 px)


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
    offsets: list[int]                 # own frame of camera c = camera-1 frame + offsets[c]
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
    Returns (seeds (2, M, 2), the largest seeded blob's radius in px)."""
    out = seeds.copy()
    radius = 0.0
    for i in range(2):
        found = detect(images[i], settings)
        uv = found.as_uv()
        for m in range(seeds.shape[1]):
            d = np.hypot(*(uv - seeds[i, m]).T) if len(uv) else np.array([np.inf])
            j = int(np.argmin(d))
            if d[j] > SEED_SNAP_PX:
                raise ArmcapError(f"seed of marker {m + 1} in camera {cam_no} frame {frames[i]} matches no "
                                  f"detected marker (nearest blob {d[j]:.1f} px away; threshold "
                                  f"{settings.threshold}); check the label or the detection settings")
            out[i, m] = uv[j]
            radius = max(radius, float(np.sqrt(found.area[j] / np.pi)))
    return out, radius


# --------------------------------------------------------------------------- the run
class _Prefetch:
    """Decode a camera's frames, in the order they will be asked for, on a
    background thread (PyAV and OpenCV release the GIL), so decoding overlaps
    detection.  The thread owns the source while it runs; ``get(n)`` returns
    frame n, which must be the next in the list."""

    def __init__(self, source, frames, depth: int = 8):
        import queue
        import threading

        self._q = queue.Queue(maxsize=depth)
        self._frames = [int(f) for f in frames]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._work, args=(source,), daemon=True)
        self._thread.start()

    def _work(self, source):
        for f in self._frames:
            if self._stop.is_set():
                return
            try:
                item = (f, source.frame(f), None)
            except Exception as err:               # handed to the reader, raised there
                item = (f, None, err)
            while not self._stop.is_set():
                try:
                    self._q.put(item, timeout=0.1)
                    break
                except Exception:
                    continue
            if item[2] is not None:
                return

    def get(self, frame: int):
        f, img, err = self._q.get()
        if err is not None:
            raise err
        if f != frame:
            raise RuntimeError(f"prefetch order broken: wanted frame {frame}, got {f}")
        return img

    def close(self):
        self._stop.set()
        while not self._q.empty():
            try:
                self._q.get_nowait()
            except Exception:
                break
        self._thread.join(timeout=2.0)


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
        fps = {round(s.fps, 3) for s in sources}
        if len(fps) > 1:
            raise ArmcapError(f"the cameras record at different frame rates ({', '.join(map(str, sorted(fps)))} "
                              "fps); pairing them needs a stated ratio")
        return _run(spec, sources, progress, should_stop, on_sample)
    finally:
        for s in sources:
            s.close()


def _grid(spec: TrialSpec, sources):
    every = spec.every
    f0 = spec.cameras[0].seed_frames[0]
    for c, cam in enumerate(spec.cameras):
        a, b = cam.seed_frames
        if b - a != every:
            raise ArmcapError(f"camera {c + 1}'s seeds are at frames {a} and {b}, {b - a} apart, but the sampling "
                              f"step is {every}: label the first two sampled frames")
        if a - spec.offsets[c] != f0:
            raise ArmcapError(f"camera {c + 1}'s first seed frame {a} is not camera 1's frame {f0} shifted by the "
                              f"offset {spec.offsets[c]} (expected {f0 + spec.offsets[c]})")
    n1 = len(sources[0])
    last = n1 - 1 if spec.end_frame is None else min(spec.end_frame, n1 - 1)
    frames = np.arange(f0, last + 1, every)
    own = np.array([frames + off for off in spec.offsets])
    for c, s in enumerate(sources):
        own[c][(own[c] < 0) | (own[c] >= len(s))] = -1
    return frames, own


def _run(spec, sources, progress, should_stop, on_sample) -> TrialResult:
    C = len(sources)
    frames, own = _grid(spec, sources)
    S = len(frames)
    M = spec.cameras[0].seeds.shape[1]
    ts = spec.track
    results, radii = [], []
    dets = [[np.zeros((0, 2))] * S for _ in range(C)]
    for c, cam in enumerate(spec.cameras):
        imgs = [sources[c].frame(f) for f in cam.seed_frames]
        seeds, radius = _snap_seeds(c + 1, cam.seed_frames, cam.seeds, imgs, cam.detect)
        radii.append(radius)
        res = trk.TrackResult(np.full((S, M, 2), np.nan), np.zeros((S, M), np.int8), np.zeros((S, M)),
                              np.full((S, M, 2), np.nan), np.full((S, M), -1, np.int64),
                              (frames + spec.offsets[c]).astype(np.int64), ts)
        for i in range(min(2, S)):
            res.uv[i] = seeds[i]
            res.status[i] = trk.PointStatus.SEEDED
            res.confidence[i] = 1.0
            dets[c][i] = detect(imgs[i], cam.detect).as_uv()
        results.append(res)
    trackers = [trk.Tracker(r.uv[:2], r.status[:2], r.frames[:2], ts) for r in results]
    for t, r in zip(trackers, radii):
        t.marker_radius_px = r            # windows must hold a whole marker beyond the gate
    xyz = np.full((S, M, 3), np.nan)
    stopped = False
    done = 0
    rigid_ref = _rigid_reference(spec, results)
    feeds = [_Prefetch(sources[c], [f for f in own[c, 2:] if f >= 0]) for c in range(C)]
    try:
        done, stopped = _loop(spec, feeds, results, trackers, dets, own, frames, xyz, progress, should_stop,
                              on_sample, rigid_ref)
    finally:
        for fd in feeds:
            fd.close()
    return _finish(spec, sources, frames, own, results, dets, done, stopped)


def _loop(spec, feeds, results, trackers, dets, own, frames, xyz, progress, should_stop, on_sample, rigid_ref):
    C, S = len(feeds), len(frames)
    done, stopped = 0, False
    for j in range(S):
        if should_stop is not None and should_stop():
            stopped = True
            break
        if j >= 2:
            for c in range(C):
                if own[c, j] < 0:
                    continue
                dets[c][j] = _track_step(feeds[c].get(int(own[c, j])), spec.cameras[c].detect, results[c],
                                         trackers[c], j)
            _recover_across(spec, results, trackers, dets, own, j)
            if _check_consistency(spec, results, trackers, dets, own, j):
                _recover_across(spec, results, trackers, dets, own, j)
            _joint_search(spec, results, trackers, dets, own, frames, j)
            _check_rigid(spec, results, trackers, rigid_ref, j)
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
    swaps = [] if stopped else _fix_swaps(spec, results, dets)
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
    every, off = spec.every, spec.offsets[c]
    start = spec.cameras[c].seed_frames[0]
    own_grid = np.arange(start % every, len(sources[c]), every)
    paired = set((frames + off).tolist())
    n1 = len(sources[0])
    return [int(f) for f in own_grid if f not in paired and not (0 <= f - off < n1 and f - off < frames[0])]


def _cut(r: trk.TrackResult, n: int) -> trk.TrackResult:
    return replace(r, **{k: getattr(r, k)[:n].copy() for k in
                         ("uv", "status", "confidence", "predicted", "det_index", "frames")})


def _track_step(img, dsettings, res, tracker: trk.Tracker, j) -> np.ndarray:
    """Detect in windows around the predictions and label sample j of ``res``;
    the whole frame is searched when a predicted marker has no blob within its
    gate (a fast move, a reappearing marker)."""
    frame = res.frames[j]
    pred = tracker.predict(frame)
    ok = np.isfinite(pred).all(axis=1)
    uv = None
    if dsettings.method == "modern" and ok.all():
        # windows as big as the widest current gate plus a marker's radius
        r = getattr(tracker, "marker_radius_px", 8.0)
        window = max(dsettings.window, int(2 * (float(tracker.gate().max()) + 1.5 * r + 2)))
        uv = detect_windows_fast(img, dsettings, pred, window)
        if uv is None:
            ds = dsettings if window == dsettings.window else replace(dsettings, window=window)
            uv = detect(img, ds, predictions=pred).as_uv()
        gate = tracker.gate()
        if len(uv):
            near = np.hypot(pred[:, None, 0] - uv[None, :, 0], pred[:, None, 1] - uv[None, :, 1]).min(axis=1)
            if not np.all(near <= gate):
                uv = None
        else:
            uv = None
    if uv is None:
        uv = detect(img, dsettings).as_uv()
    res.uv[j], res.status[j], res.confidence[j], res.det_index[j], res.predicted[j] = tracker.step(uv, frame)
    return uv


RECOVER_RESIDUAL_PX = 1.5


def _recover_across(spec, results, trackers, dets, own, j) -> None:
    """A marker lost by one camera but seen by another is looked for among the
    lost camera's unclaimed blobs: the blob whose ray meets the other camera's
    best (reprojection residual < RECOVER_RESIDUAL_PX, and clearly better than
    the runner-up) is taken, status tracked with a reduced confidence."""
    cals = [cam.calibration for cam in spec.cameras]
    C = len(results)
    M = results[0].uv.shape[1]
    for b in range(C):
        if own[b, j] < 0:
            continue
        lost = [m for m in range(M) if not np.isfinite(results[b].uv[j, m]).all()]
        if not lost:
            continue
        pts = dets[b][j]
        claimed = set(int(x) for x in results[b].det_index[j] if x >= 0)
        free = [k for k in range(len(pts)) if k not in claimed]
        if not free:
            continue
        for m in lost:
            seen = [a for a in range(C) if a != b and np.isfinite(results[a].uv[j, m]).all()]
            if not seen:
                continue
            pred = results[b].predicted[j, m]
            if not np.isfinite(pred).all():
                continue
            near = [k for k in free if np.hypot(*(pts[k] - pred)) <= 3 * trackers[b].settings.max_gate_px]
            if not near:
                continue
            cand = np.full((C, len(near), 1, 2), np.nan)
            for a in seen:
                cand[a, :, 0] = results[a].uv[j, m]
            cand[b, :, 0] = pts[near]
            rr = reconstruct(cals, cand).residual_px[:, 0]
            order = np.argsort(rr)
            best = rr[order[0]]
            second = rr[order[1]] if len(order) > 1 else np.inf
            if best < RECOVER_RESIDUAL_PX and second > 3 * best + 1.0:
                k = near[int(order[0])]
                results[b].uv[j, m] = pts[k]
                results[b].status[j, m] = trk.PointStatus.TRACKED
                results[b].det_index[j, m] = k
                results[b].confidence[j, m] = 0.5
                trackers[b].recover(m, results[b].frames[j], pts[k])
                free.remove(k)
                if not free:
                    break


#: Marker pairs on one rigid segment (1-based): their distance must stay as seeded.
RIGID_PAIRS = ((1, 2), (1, 3), (2, 3), (3, 4), (4, 5), (4, 6), (5, 6), (5, 7), (6, 7))
RIGID_TOL = 0.12            # relative change of a rigid distance that marks a label error


def _rigid_reference(spec, results):
    """Rigid distances (mm) from the seeded samples, per pair (NaN if unseeded)."""
    cals = [cam.calibration for cam in spec.cameras]
    uv = np.stack([r.uv[:2] for r in results])
    P = np.nanmean(reconstruct(cals, uv).xyz, axis=0)
    return np.array([np.linalg.norm(P[a - 1] - P[b - 1]) for a, b in RIGID_PAIRS])


def _rigid_error(P, ref) -> np.ndarray:
    d = np.array([np.linalg.norm(P[a - 1] - P[b - 1]) for a, b in RIGID_PAIRS])
    return np.abs(d - ref) / ref


def _check_rigid(spec, results, trackers, ref, j) -> None:
    """Swaps the other camera cannot see (the same exchange in both views)
    show in the segment lengths: if a rigid distance is off by more than
    RIGID_TOL, the label permutation (the same in every camera) of the
    markers involved, and the wrist and hand markers, that restores the
    lengths is applied."""
    import itertools

    cals = [cam.calibration for cam in spec.cameras]
    uv = np.stack([r.uv[j] for r in results])                 # (C, M, 2)
    P = reconstruct(cals, uv[:, None]).xyz[0]
    err = _rigid_error(P, ref)
    bad = np.nan_to_num(err, nan=0.0) > RIGID_TOL
    if not bad.any():
        return
    involved = {a - 1 for (a, b), x in zip(RIGID_PAIRS, bad) if x} | {b - 1 for (a, b), x in zip(RIGID_PAIRS, bad) if x}
    PERMUTE = tuple(sorted(involved | {3, 4, 5, 6}))[:7]
    best, best_perm = np.nansum(err), None
    for perm in itertools.permutations(PERMUTE):
        if perm == PERMUTE:
            continue
        Q = P.copy()
        Q[list(PERMUTE)] = P[list(perm)]
        e = _rigid_error(Q, ref)
        if np.nanmax(np.nan_to_num(e, nan=1.0)) <= RIGID_TOL and np.nansum(e) < best:
            best, best_perm = np.nansum(e), perm
    if best_perm is None:
        return
    for c, r in enumerate(results):
        old_uv, old_di = r.uv[j].copy(), r.det_index[j].copy()
        r.uv[j, list(PERMUTE)] = old_uv[list(best_perm)]
        r.det_index[j, list(PERMUTE)] = old_di[list(best_perm)]
        for m in PERMUTE:
            if np.isfinite(r.uv[j, m]).all():
                r.confidence[j, m] = min(r.confidence[j, m], 0.5)
                trackers[c].recover(m, r.frames[j], r.uv[j, m])


JOINT_RADIUS_MM = 120.0     # how far a lost marker may be from its 3-D prediction, per sample step


def _predict3d(results, cals, frames, j, m):
    """3-D prediction of marker m at sample j from its last two 3-D points (or None)."""
    pts, fr = [], []
    for i in range(j - 1, max(-1, j - 8), -1):
        uv = np.stack([r.uv[i, m] for r in results])[:, None, None]
        if np.isfinite(uv[..., 0]).sum() < 2:
            continue
        p = reconstruct(cals, uv).xyz[0, 0]
        if np.isfinite(p).all():
            pts.append(p)
            fr.append(frames[i])
        if len(pts) == 2:
            break
    if not pts:
        return None, 0
    if len(pts) == 1:
        return pts[0], int(frames[j] - fr[0])
    v = (pts[0] - pts[1]) / (fr[0] - fr[1])
    return pts[0] + v * (frames[j] - fr[0]), int(frames[j] - fr[0])


def _joint_search(spec, results, trackers, dets, own, frames, j) -> None:
    """Markers that no camera holds at sample j are looked for in 3-D: every
    pair of free blobs (one per camera) that triangulates consistently
    (residual < RECOVER_RESIDUAL_PX) near the marker's 3-D prediction; the
    nearest pair is taken.  This bridges motions too fast for 2-D prediction
    (sampling every k-th frame) without ever keeping an inconsistent point."""
    if len(results) != 2 or own[0, j] < 0 or own[1, j] < 0:
        return
    cals = [cam.calibration for cam in spec.cameras]
    M = results[0].uv.shape[1]
    lost = [m for m in range(M) if not any(np.isfinite(r.uv[j, m]).all() for r in results)]
    for m in lost:
        free = []
        for c in range(2):
            used = {int(x) for x in results[c].det_index[j] if x >= 0}
            free.append([k for k in range(len(dets[c][j])) if k not in used])
        if not free[0] or not free[1]:
            return
        pred, steps = _predict3d(results, cals, frames, j, m)
        if pred is None:
            continue
        a = np.array([dets[0][j][k] for k in free[0]])
        b = np.array([dets[1][j][k] for k in free[1]])
        uv = np.full((2, len(a), len(b), 2), np.nan)
        uv[0] = a[:, None, :]
        uv[1] = b[None, :, :]
        rec = reconstruct(cals, uv)
        d = np.linalg.norm(rec.xyz - pred, axis=-1)
        d[~(rec.residual_px < RECOVER_RESIDUAL_PX)] = np.inf
        if not np.isfinite(d).any():
            continue
        ia, ib = np.unravel_index(int(np.argmin(d)), d.shape)
        if d[ia, ib] > JOINT_RADIUS_MM * max(1, steps) / max(1, spec.every) * spec.every:
            continue
        for c, idx in ((0, free[0][ia]), (1, free[1][ib])):
            rc = results[c]
            rc.uv[j, m] = dets[c][j][idx]
            rc.status[j, m] = trk.PointStatus.TRACKED
            rc.det_index[j, m] = idx
            rc.confidence[j, m] = 0.4
            trackers[c].recover(m, rc.frames[j], dets[c][j][idx])


def _check_consistency(spec, results, trackers, dets, own, j) -> bool:
    """The other camera's view of each marker checks this sample's labels.

    A marker whose 3-D point reprojects worse than SWAP_RESIDUAL_PX is looked
    for among each camera's free blobs within its gate: if one makes it
    consistent (residual < RECOVER_RESIDUAL_PX) it is taken; otherwise the
    less confident camera's point becomes a gap (two markers merged into one
    blob, say): an inconsistent point is never kept.  Returns True if
    anything changed."""
    cals = [cam.calibration for cam in spec.cameras]
    C = len(results)
    uv = np.stack([r.uv[j] for r in results])[:, None]           # (C, 1, M, 2)
    res = reconstruct(cals, uv).residual_px[0]
    changed = False
    for m in np.flatnonzero(np.nan_to_num(res, nan=0.0) > SWAP_RESIDUAL_PX):
        best = (np.inf, None, None)
        for c in range(C):
            pts = dets[c][j]
            if own[c, j] < 0 or not len(pts):
                continue
            trial = np.repeat(uv[:, :, m:m + 1], len(pts), axis=1)     # (C, K, 1, 2)
            trial[c, :, 0] = pts
            rr = reconstruct(cals, trial).residual_px[:, 0]
            # only blobs near this camera's own prediction: a blob elsewhere on
            # the epipolar line is just as consistent, and wrong
            # and not another marker's: taking blobs from others spreads an error
            pred = results[c].predicted[j, m]
            lim = trackers[c].gate()[m]
            rr[~(np.hypot(pts[:, 0] - pred[0], pts[:, 1] - pred[1]) <= lim)] = np.nan
            others = [int(x) for o, x in enumerate(results[c].det_index[j]) if o != m and x >= 0]
            rr[others] = np.nan
            k = int(np.nanargmin(rr)) if np.isfinite(rr).any() else -1
            if k >= 0 and rr[k] < best[0]:
                best = (float(rr[k]), c, k)
        r_best, c, k = best
        if c is not None and r_best < RECOVER_RESIDUAL_PX:
            rc = results[c]
            owner = [o for o in np.flatnonzero(rc.det_index[j] == k) if o != m]
            for o in owner:                                      # the blob changes hands
                rc.uv[j, o] = np.nan
                rc.status[j, o] = trk.PointStatus.MISSING
                rc.det_index[j, o] = -1
                rc.confidence[j, o] = 0.0
                trackers[c].forget(o, rc.frames[j])
            rc.uv[j, m] = dets[c][j][k]
            rc.status[j, m] = trk.PointStatus.TRACKED
            rc.det_index[j, m] = k
            rc.confidence[j, m] = 0.5
            trackers[c].recover(m, rc.frames[j], dets[c][j][k])
        else:
            # no blob makes it consistent: which camera is wrong cannot be told,
            # so the marker is a gap in all of them (the 3-D search may still find it)
            for c in [c for c in range(C) if np.isfinite(results[c].uv[j, m]).all()]:
                rc = results[c]
                rc.uv[j, m] = np.nan
                rc.status[j, m] = trk.PointStatus.MISSING
                rc.det_index[j, m] = -1
                rc.confidence[j, m] = 0.0
                trackers[c].forget(m, rc.frames[j])
        uv = np.stack([r.uv[j] for r in results])[:, None]
        changed = True
    return changed


def _fix_swaps(spec: TrialSpec, results, dets, max_fixes: int = 20) -> list[dict]:
    """Catch label swaps with the other camera(s) and re-track after each fix."""
    cals = [cam.calibration for cam in spec.cameras]
    fixes = []
    for _ in range(max_fixes):
        uv = np.stack([r.uv for r in results])
        rec = reconstruct(cals, uv)
        bad = np.nan_to_num(rec.residual_px, nan=0.0) > SWAP_RESIDUAL_PX
        rows = np.flatnonzero(bad.sum(axis=1) >= 2)
        if not len(rows):
            break
        j = int(rows[0])
        ms = np.flatnonzero(bad[j])
        best = None
        base = np.nansum(rec.residual_px[j, ms])
        for c in range(len(results)):
            for a in ms:
                for b in ms:
                    if a >= b:
                        continue
                    trial = uv[:, j:j + 1].copy()
                    trial[c, 0, [a, b]] = trial[c, 0, [b, a]]
                    rr = reconstruct(cals, trial)
                    score = np.nansum(rr.residual_px[0, ms])
                    if score < 0.5 * base and (best is None or score < best[0]):
                        best = (score, c, a, b)
        if best is None:
            break
        _, c, a, b = best
        r = results[c]
        r.uv[j, [a, b]] = r.uv[j, [b, a]]
        r.det_index[j, [a, b]] = r.det_index[j, [b, a]]
        r.confidence[j, [a, b]] = 0.5
        if j + 1 < r.n_samples:
            new = trk.retrack(r, dets[c], j, +1, keep_edits=True)
            results[c] = new
        fixes.append({"camera": c + 1, "sample": j, "frame": int(results[c].frames[j]),
                      "markers": [int(a) + 1, int(b) + 1], "residual_before_px": float(base),
                      "residual_after_px": float(best[0])})
    return fixes


# --------------------------------------------------------------------------- files
def write_trial(result: TrialResult, out_dir, extra: dict | None = None) -> Path:
    """Write the processed-trial folder (docs/FORMATS.md)."""
    from app.core.fileio import atomic_write_text
    from app.core.io.results import write_angles, write_points3d, write_summary
    from app.core.io.tables import write_csv
    from app.core.study import trial_ranges

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    spec = result.spec
    src = f"subject {spec.subject} task {spec.task} trial {spec.trial}".strip()
    for c, r in enumerate(result.tracks):
        rows = []
        labels = trk.status_labels(r.status)
        for i in range(r.n_samples):
            if result.own_frames[c, i] < 0:
                continue
            for m in range(r.n_markers):
                rows.append([int(result.own_frames[c, i]), m + 1, r.uv[i, m, 0], r.uv[i, m, 1], labels[i, m],
                             r.confidence[i, m]])
        write_csv(out / f"camera{c + 1}_tracks.csv", ["frame", "marker", "u_px", "v_px", "status", "confidence"],
                  rows, [f"armcap {__version__} 2-D tracks of camera {c + 1} ({spec.cameras[c].video})",
                         "units: pixels, u = column right, v = row down; frame = this camera's own index",
                         "status: seeded / tracked / missing / edited / filled; confidence 0..1"], digits=3)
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
            "unpaired": result.unpaired}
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
