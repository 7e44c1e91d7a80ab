"""A synthetic demo study: the raw material of a thesis-style session.

:func:`generate_demo` writes, deterministically for a seed, what a lab would
have after recording a small study with two cameras: a calibration-frame
image per camera with the frame's measured control points, and per take two
MJPEG videos (seven arm markers, the camera's reference marker, noise, the
frame grabber's occasional image shifts), the operator's labels of the
markers in the first two sampled frames, and the ground truth to test
against.  Layout below ``out_dir/raw/`` (paths in the manifest are relative
to ``raw/``)::

    demo.json                       manifest (subjects, takes, offsets, events, ...)
    control_points.csv              name,X_mm,Y_mm,Z_mm  (8 markers of the calibration frame)
    camera1/calibration.png         the frame seen by camera 1 (camera2/ likewise)
    camera1/calibration_guess.csv   name,u_px,v_px  (rough clicks, a few px off)
    truth/cameras.json              true L1..L11, pose, f of both cameras (tests only)
    truth/subjects.json             true body dimensions of the subjects (tests only)
    S01/standard/1/                 one folder per take:
        camera1.avi, camera2.avi    MJPEG, 640 x 480 grey
        seeds.csv                   camera,frame,marker,u_px,v_px
        truth.npz                   P_mm, angles, visibility, shifts, projections
        take.json                   the take's facts (also in demo.json)
    .complete                       written last: the folder is whole

Frame conventions: camera 1's frame ``N`` shows the same instant as camera
2's frame ``N + offset`` (``offset`` per take, 3..7 frames; camera 2 started
first).  Each camera has frames without a partner at one end.  Ground truth,
events, ``start_frame`` and ``end_frame`` are in camera-1 frame numbers;
seeds and per-camera arrays are in each camera's own numbering.  Every take
starts with the sync event (the hand moved rapidly up and down; ``events
['sync']`` is where it returns).

The demo's cameras are :func:`~app.core.synthetic.cameras.thesis_cameras`
(40° apart, 2 m, 80 cm field) with the bisector at azimuth 10° (the
subject's right side and front-right), where no two markers of the study's
motions overlap in either image; the extra take ``S01/occlusion/1`` makes
the hard cases on purpose (marker 7 hidden for 6 frames in camera 1,
markers 5 and 6 passing within a few pixels of each other in one camera).
"""
from __future__ import annotations

import io
import itertools
import json
import os
import shutil
import tempfile
import zipfile
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from app.core.errors import ArmcapError
from app.core.files.atomic import atomic_write_bytes, atomic_write_text
from app.core.files.tables import write_csv
from app.core.synthetic.arm import Motion, Subject, markers_from_angles, segment_frames_from_angles
from app.core.synthetic.cameras import SyntheticCamera, thesis_cameras
from app.core.synthetic.demo_paths import DEMO_VERSION, demo_cache_dir, is_complete
from app.core.synthetic.motions import LEAD_S, SYNC_S, TASKS, make_subjects, min_jerk, standard_motion, task_motion
from app.core.synthetic.render import (
    CONTROL_RADIUS_MM,
    MARKER_RADIUS_MM,
    Renderer,
    RenderSettings,
    render_calibration_image,
)

#: Azimuth (degrees) of the demo cameras' bisector; see the module docstring.
CAMERA_AZIMUTH_DEG = 10.0
CAMERA_ELEVATION_DEG = 15.0
#: The calibration frame: corners of a 600 x 480 x 340 mm box around the
#: working volume, with the few-mm irregularities of a built frame (mm).
_BOX = (np.array([-60.0, 60.0, 140.0]), np.array([540.0, 540.0, 480.0]))
_AS_BUILT = np.array([[1.5, -2.0, 0.5], [-1.0, 1.5, -2.5], [2.5, 0.5, 1.0], [-0.5, -1.5, 2.0],
                      [0.0, 2.5, -1.0], [-2.0, -0.5, 1.5], [1.0, 1.0, -0.5], [-1.5, 2.0, 0.0]])
CONTROL_NAMES = [f"C{i}" for i in range(1, 9)]
#: Reference marker of each camera on the table edge (table top Z = 0), mm.
REFERENCE_XYZ = (np.array([340.0, 720.0, 0.0]), np.array([60.0, 620.0, 0.0]))
PRE_ROLL = 10                    # rest frames before a take's sync jerk (camera 2 starts within them)
OFFSET_RANGE = (3, 7)            # camera-2 offset k, frames (inclusive)
TAIL_RANGE = (2, 4)              # camera 2 stops this many frames before camera 1's partner would end
MJPEG_OPTIONS = {"qmin": "1", "qmax": "3"}   # high quality: decoded centroids within ~0.02 px
SEED_CLICK_PX = 0.45             # operator's labelling error (radius, px)
GUESS_CLICK_PX = 4.0             # calibration guesses: up to this many px off per axis
TASK_CODES = {"standard": 0, "drinking": 1, "fork": 2, "spoon": 3, "occlusion": 4}
OCCLUDED_MARKER = 7
OCCLUDED_FRAMES = 6


# ----------------------------------------------------------------------------- fixed geometry
def demo_cameras(width: int = 640, height: int = 480) -> list[SyntheticCamera]:
    """The two cameras of the demo (true geometry; the pipeline calibrates its own)."""
    return thesis_cameras(width=width, height=height, bisector_azimuth_deg=CAMERA_AZIMUTH_DEG,
                          elevation_deg=CAMERA_ELEVATION_DEG)


def control_points() -> tuple[list[str], np.ndarray]:
    """Names and (8, 3) mm of the calibration frame's control markers (non-coplanar)."""
    lo, hi = _BOX
    corners = np.array([[(lo, hi)[i][0], (lo, hi)[j][1], (lo, hi)[k][2]]
                        for i, j, k in itertools.product((0, 1), repeat=3)])
    return list(CONTROL_NAMES), corners + _AS_BUILT


def ensure_demo(n_subjects: int = 3, seed: int = 0, progress=None, should_stop=None) -> Path:
    """The cached demo study folder, generated first if missing or incomplete.

    Returns the folder (``.../raw/demo.json`` inside); when ``should_stop``
    stopped the generation, the folder is incomplete (see :func:`is_complete`)
    and the next call resumes it.
    """
    out = demo_cache_dir(seed, n_subjects)
    if not is_complete(out):
        generate_demo(out, n_subjects=n_subjects, seed=seed, progress=progress, should_stop=should_stop)
    return out


# ----------------------------------------------------------------------------- small writers
def _json_text(obj) -> str:
    return json.dumps(obj, indent=1, allow_nan=False) + "\n"


def write_npz(path, arrays: dict) -> None:
    """``np.savez_compressed`` with fixed zip timestamps (same bytes for the same arrays), atomic."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, arr in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            b = io.BytesIO()
            np.lib.format.write_array(b, np.asanyarray(arr), allow_pickle=False)
            zf.writestr(info, b.getvalue())
    atomic_write_bytes(path, buf.getvalue())


def load_truth(path) -> dict:
    """A take's ``truth.npz`` as a dict of arrays (``events`` as a dict of camera-1 frames)."""
    with np.load(path, allow_pickle=False) as z:
        d = {k: z[k] for k in z.files}
    d["events"] = {str(n): int(f) for n, f in zip(d.pop("event_names"), d.pop("event_frames"))}
    return d


def _cam_dict(cam: SyntheticCamera) -> dict:
    return {"name": cam.name, "L": cam.L.tolist(), "position_mm": cam.position.tolist(),
            "rotation": cam.rotation.tolist(), "f_px": cam.f_px, "principal_point_px": list(cam.principal_point),
            "width": cam.width, "height": cam.height}


# ----------------------------------------------------------------------------- motions
def _slice_motion(m: Motion, idx) -> Motion:
    return Motion(m.fps, m.trunk[idx], m.trunk_shift[idx], m.shoulder[idx], m.elbow[idx], m.wrist[idx], {})


def _pad_motion(m: Motion, pre: int) -> Motion:
    """``pre`` frames of the first posture before the motion; events shifted."""
    idx = np.concatenate([np.zeros(pre, int), np.arange(m.n_frames)])
    out = _slice_motion(m, idx)
    out.events = {k: v + pre for k, v in m.events.items()}
    return out


def _standard_with_sync(subject: Subject, fps: float, rng: np.random.Generator, seconds: float = 2.0) -> Motion:
    """The standard position held for ``seconds``, preceded by the sync jerk made from it."""
    hold = standard_motion(subject, seconds=seconds, fps=fps, rng=rng)
    n_sync, n_lead = int(round(SYNC_S * fps)), int(round(LEAD_S * fps))
    pre = n_sync + n_lead
    m = _slice_motion(hold, np.concatenate([np.zeros(pre, int), np.arange(hold.n_frames)]))
    m.elbow = m.elbow.copy()
    ts = np.arange(n_sync) / (SYNC_S * fps)
    m.elbow[:n_sync, 0] += np.sin(np.pi * 2 * ts) ** 2 * 35.0
    m.events = {"sync": n_sync, "start": pre, "end": m.n_frames - 1}
    return m


def _d56(cam: SyntheticCamera, P: np.ndarray) -> np.ndarray:
    uv = cam.project(P)
    return np.hypot(*(uv[..., 4, :] - uv[..., 5, :]).T).T


def aligned_pass(subject: Subject, m: Motion, cams, margin: int) -> tuple[int, int]:
    """(camera index, frame) where the forearm is most nearly perpendicular to a camera's ray
    (|forearm · ray| smallest, ``margin`` frames inside the task): where turning the forearm
    can line markers 5 and 6 up along that ray."""
    P = markers_from_angles(subject, m)
    T = segment_frames_from_angles(m)
    axis = T[:, 2, 1]
    M = (1 - subject.m_ratio) * P[:, 4] + subject.m_ratio * P[:, 5]
    lo, hi = m.events["start"] + margin, m.events["end"] - margin
    best = None
    for ci, cam in enumerate(cams):
        ray = M - cam.position
        ray /= np.linalg.norm(ray, axis=1)[:, None]
        ar = np.abs((axis * ray).sum(axis=1))
        f = lo + int(np.argmin(ar[lo:hi]))
        if best is None or ar[f] < best[0]:
            best = (ar[f], ci, f)
    return best[1], best[2]


def _close_pass_motion(subject: Subject, m: Motion, cams) -> tuple[Motion, int, int]:
    """Add a forearm-rotation excursion that makes markers 5 and 6 line up with
    one camera's ray at one frame (they pass within a few px there).

    The 5-6 axis turns about the forearm with elbow ψ; it can align with a
    camera ray only while the forearm is perpendicular to that ray, so the
    frame is where |forearm · ray| is smallest (within the task) and ψ is
    raised by the δ that aligns them, by a smooth bump peaking there.
    Returns (motion, camera index, frame).
    """
    ci, f = aligned_pass(subject, m, cams, margin=6)
    deltas = np.arange(-100.0, 100.0 + 1e-9, 0.25)
    many = _slice_motion(m, np.full(len(deltas), f))
    many.elbow = many.elbow.copy()
    many.elbow[:, 1] += deltas
    d = _d56(cams[ci], markers_from_angles(subject, many))
    delta = float(deltas[int(np.argmin(d))])
    width = 15.0
    t = np.arange(m.n_frames)
    bump = delta * min_jerk(1.0 - np.abs(t - f) / width)
    out = _slice_motion(m, np.arange(m.n_frames))
    out.elbow = out.elbow.copy()
    out.elbow[:, 1] += bump
    out.events = dict(m.events)
    return out, ci, f


# ----------------------------------------------------------------------------- a take
@dataclass
class _TakeSpec:
    subject_index: int
    subject: Subject
    task: str              # standard, drinking, fork, spoon, occlusion
    trial: int

    @property
    def id(self) -> str:
        return f"{self.subject.name}/{self.task}/{self.trial}"

    @property
    def base_task(self) -> str:
        return "drinking" if self.task == "occlusion" else self.task


def _plan(subjects: list[Subject], trials_per_task: int) -> list[_TakeSpec]:
    takes = []
    for i, s in enumerate(subjects):
        takes.append(_TakeSpec(i, s, "standard", 1))
        for task in TASKS:
            for k in range(1, trials_per_task + 1):
                takes.append(_TakeSpec(i, s, task, k))
    takes.append(_TakeSpec(0, subjects[0], "occlusion", 1))
    return takes


def _shift_table(n: int, rng: np.random.Generator, protect: set[int]) -> np.ndarray:
    """(n, 2) whole-image shifts: 1-3 events of 1-3 frames, integers of 1-3 px, none on ``protect``."""
    sh = np.zeros((n, 2))
    for _ in range(int(rng.integers(1, 4))):
        for _try in range(50):
            length = int(rng.integers(1, 4))
            a = int(rng.integers(1, max(n - length, 2)))
            frames = set(range(a, a + length))
            if frames & protect or np.any(sh[max(a - 2, 0):a + length + 2] != 0) or a + length > n:
                continue
            while True:
                d = rng.integers(-3, 4, size=2)
                if np.abs(d).max() >= 1:
                    break
            sh[a:a + length] = d
            break
    return sh


def seed_rows(cam_no: int, frames, uv: np.ndarray, rng: np.random.Generator, click_px: float | None = None) -> list[list]:
    """The operator's clicks: each marker's true projection plus a random offset within ``click_px``."""
    click = SEED_CLICK_PX if click_px is None else float(click_px)
    rows = []
    for f in frames:
        for m in range(7):
            ang = rng.uniform(0, 2 * np.pi)
            rad = click * np.sqrt(rng.uniform(0, 1))
            rows.append([cam_no, int(f), m + 1, float(uv[f, m, 0] + rad * np.cos(ang)),
                         float(uv[f, m, 1] + rad * np.sin(ang))])
    return rows


def _close_pairs(uv: np.ndarray, vis: np.ndarray, cam_no: int, limit_px: float = 25.0) -> list[dict]:
    out = []
    for a, b in itertools.combinations(range(7), 2):
        d = np.hypot(*(uv[:, a] - uv[:, b]).T)
        d = np.where(vis[:, a] & vis[:, b], d, np.inf)
        f = int(np.argmin(d))
        if d[f] < limit_px:
            out.append({"camera": cam_no, "markers": [a + 1, b + 1], "frame": f, "distance_px": round(float(d[f]), 3),
                        "frames_within_limit": np.flatnonzero(d < limit_px).tolist()})
    return out


def _make_take(spec: _TakeSpec, cams, refs, fps: float, every: int, seed: int, folder: Path,
               should_stop=None) -> dict | None:
    """Render and write one take into ``folder``; its take.json dict, or None if stopped."""
    ss = np.random.SeedSequence([seed, spec.subject_index, TASK_CODES[spec.task], spec.trial])
    r_motion, r_time, r_cam1, r_cam2, r_click = (np.random.default_rng(s) for s in ss.spawn(5))
    subj = spec.subject
    close_cam = close_frame = None
    if spec.task == "standard":
        motion = _standard_with_sync(subj, fps, r_motion)
    else:
        motion = task_motion(spec.base_task, subj, fps=fps, rng=r_motion)
        if spec.task == "occlusion":
            motion, close_cam, close_frame = _close_pass_motion(subj, motion, cams)
    motion = _pad_motion(motion, PRE_ROLL)
    if close_frame is not None:
        close_frame += PRE_ROLL
    P_all = markers_from_angles(subj, motion)               # (T, 7, 3) by instant
    A_all = motion.true_angles()
    T = motion.n_frames
    k = int(r_time.integers(OFFSET_RANGE[0], OFFSET_RANGE[1] + 1))
    tail = int(r_time.integers(TAIL_RANGE[0], TAIL_RANGE[1] + 1))
    start1 = [k, 0]                                          # first instant of camera 1, camera 2
    n_frames = [T - k, T - tail]
    events = {name: int(f - k) for name, f in motion.events.items()}
    start_frame = events["start"] if spec.task == "standard" else events["sync"]
    last_paired = min(n_frames[0], n_frames[1] - k) - 1
    end_frame = last_paired
    seed_frames = [[start_frame, start_frame + every], [start_frame + k, start_frame + k + every]]
    if seed_frames[0][1] > end_frame:
        raise ArmcapError(f"take {spec.id}: too short for a sampling step of {every}")

    P_cam, uv_cam, vis_cam, shift_cam = [], [], [], []
    occlusions = []
    for c in range(2):
        P = P_all[start1[c]:start1[c] + n_frames[c]]
        uv = cams[c].project(P)
        H, W = cams[c].height, cams[c].width
        vis = np.all((uv > -0.5) & (uv < np.array([W - 0.5, H - 0.5])), axis=-1) & (cams[c].depth(P) > 0)
        P_cam.append(P)
        uv_cam.append(uv)
        vis_cam.append(vis)
    if spec.task == "occlusion":
        # marker 7 hidden in camera 1 for a few frames, well away from the close pass and the seeds
        cf1 = close_frame - k                       # the close pass in camera-1 frames
        lo, hi = events["start"] + 3, events["end"] - OCCLUDED_FRAMES - 3
        cands = [g for g in range(lo, hi) if abs(g + OCCLUDED_FRAMES / 2 - cf1) >= 14
                 and g > seed_frames[0][1] + 3]
        g = cands[len(cands) // 3] if cands else lo
        vis_cam[0][g:g + OCCLUDED_FRAMES, OCCLUDED_MARKER - 1] = False
        occlusions.append({"camera": 1, "marker": OCCLUDED_MARKER, "frames": [g, g + OCCLUDED_FRAMES - 1],
                           "why": "hidden behind the arm"})
    for c in range(2):
        protect = set(range(0, 2)) | {f + d for f in seed_frames[c] for d in (-1, 0, 1)}
        shift_cam.append(_shift_table(n_frames[c], r_time, protect))

    close = []
    for c in range(2):
        close += _close_pairs(uv_cam[c], vis_cam[c], c + 1)
    if spec.task == "occlusion":
        c = close_cam
        f_own = close_frame - start1[c]
        d = _d56(cams[c], P_cam[c])
        close_pass = {"camera": c + 1, "markers": [5, 6], "frame": int(np.argmin(d)),
                      "distance_px": round(float(d.min()), 3), "planned_frame": int(f_own)}
    else:
        close_pass = None

    # videos
    folder.mkdir(parents=True, exist_ok=True)
    stopped = []

    def frames(c, rng):
        ren = Renderer(cams[c], reference_xyz=refs[c], variant=c)
        for i in range(n_frames[c]):
            if should_stop is not None and i % 16 == 0 and should_stop():
                stopped.append(True)
                return
            yield ren.render(P_cam[c][i], MARKER_RADIUS_MM, vis_cam[c][i], shift_cam[c][i], rng)

    from app.core.video.writer import write_video
    for c, rng in ((0, r_cam1), (1, r_cam2)):
        write_video(folder / f"camera{c + 1}.avi", frames(c, rng), fps, "mjpeg", options=MJPEG_OPTIONS)
        if stopped:
            return None

    # seeds: the operator's clicks in the first two sampled frames of each camera
    rows = seed_rows(1, seed_frames[0], uv_cam[0], r_click) + seed_rows(2, seed_frames[1], uv_cam[1], r_click)
    write_csv(folder / "seeds.csv", ["camera", "frame", "marker", "u_px", "v_px"], rows,
              comments=["operator's labels of markers 1-7 (synthetic demo: true projection + <= 0.5 px)",
                        "camera 1-based; frame = that camera's own 0-based frame number",
                        "pixels: u = column, v = row, centre of the top-left pixel = (0, 0)"])
    names = list(events)
    write_npz(folder / "truth.npz", {
        "P_mm": P_cam[0], "angles_deg": A_all[start1[0]:start1[0] + n_frames[0]],
        "angle_columns": np.array(["shoulder_phi", "shoulder_theta", "shoulder_psi", "elbow_phi", "elbow_psi",
                                   "wrist_phi", "wrist_theta", "wrist_psi"]),
        "P2_mm": P_cam[1],
        "uv1_px": uv_cam[0], "uv2_px": uv_cam[1],
        "visible1": vis_cam[0], "visible2": vis_cam[1],
        "shift1_px": shift_cam[0], "shift2_px": shift_cam[1],
        "offset": np.int64(k), "fps": np.float64(fps),
        "reference_uv_px": np.array([cams[c].project(refs[c]) for c in range(2)]),
        "event_names": np.array(names), "event_frames": np.array([events[n] for n in names], np.int64),
    })

    def shifts_list(sh):
        nz = np.flatnonzero(np.any(sh != 0, axis=1))
        return [{"frame": int(i), "du_px": float(sh[i, 0]), "dv_px": float(sh[i, 1])} for i in nz]

    take = {
        "schema_version": 1, "kind": "armcap.demo-take", "version": DEMO_VERSION,
        "id": spec.id, "subject": subj.name, "task": spec.task, "base_task": spec.base_task,
        "trial": str(spec.trial), "fps": fps, "offset": k,
        "offset_convention": "camera-1 frame N shows the same instant as camera-2 frame N + offset",
        "frames": list(n_frames), "events": events,
        "start_frame": int(start_frame), "end_frame": int(end_frame), "every": int(every),
        "seed_frames": seed_frames,
        "m_ratio": float(subj.m_ratio), "ruler_mm": float(subj.wrist_width_mm),
        "videos": ["camera1.avi", "camera2.avi"], "seeds": "seeds.csv", "truth": "truth.npz",
        "reference_uv_px": [[round(float(x), 4) for x in cams[c].project(refs[c])] for c in range(2)],
        "shifts": {"camera1": shifts_list(shift_cam[0]), "camera2": shifts_list(shift_cam[1])},
        "occlusions": occlusions, "close_pass": close_pass, "close_pairs": close,
        "standard": None if spec.task == "standard" else f"{subj.name}/standard/1",
        "params": {"version": DEMO_VERSION, "seed": seed, "fps": fps, "every": every},
    }
    atomic_write_text(folder / "take.json", _json_text(take))
    return take


# ----------------------------------------------------------------------------- the study
def generate_demo(out_dir, n_subjects: int = 3, trials_per_task: int = 1, seed: int = 0, fps: float = 30.0,
                  progress=None, should_stop=None, *, every: int = 1, resume: bool = True,
                  only=None) -> Path:
    """Write a synthetic study's raw material under ``out_dir/raw`` and return ``out_dir``.

    ``n_subjects`` subjects from ``make_subjects(n_subjects, seed)``, each with
    a standard-position take and ``trials_per_task`` takes of every task, plus
    ``S01/occlusion/1``.  ``every``: the sampling step the seeds are given for
    (seeds in frames ``start_frame`` and ``start_frame + every``).
    ``progress(done, total)`` is called after each step (calibration, then one
    per take); when ``should_stop()`` returns True the function returns early:
    every take folder present is whole (written to a temporary folder and
    renamed), the manifest and the completion marker are not written.
    ``resume``: keep take folders already made with the same parameters.
    ``only``: take ids (e.g. ``["S01/drinking/1"]``) to make just those (the
    manifest then lists just those).
    """
    if n_subjects < 1 or trials_per_task < 1:
        raise ArmcapError("the demo needs at least one subject and one trial per task")
    if not fps > 0 or every < 1:
        raise ArmcapError("the demo needs fps > 0 and a sampling step >= 1")
    out = Path(out_dir)
    raw = out / "raw"
    raw.mkdir(parents=True, exist_ok=True)
    with_stop = should_stop or (lambda: False)
    marker = raw / ".complete"
    if marker.exists():
        marker.unlink()
    subjects = make_subjects(n_subjects, seed)
    cams = demo_cameras()
    refs = REFERENCE_XYZ
    takes = _plan(subjects, trials_per_task)
    if only is not None:
        wanted = set(only)
        unknown = wanted - {t.id for t in takes}
        if unknown:
            raise ArmcapError(f"no such demo take: {', '.join(sorted(unknown))}")
        takes = [t for t in takes if t.id in wanted]
    total = 1 + len(takes)
    if progress:
        progress(0, total)

    # calibration material
    names, xyz = control_points()
    for c, cam in enumerate(cams):
        uv = cam.project(xyz)
        m = 30
        if not (np.all(uv > m) and np.all(uv < np.array([cam.width - 1 - m, cam.height - 1 - m]))):
            raise ArmcapError(f"demo geometry: a control point falls outside {cam.name}'s image")  # pragma: no cover
    write_csv(raw / "control_points.csv", ["name", "X_mm", "Y_mm", "Z_mm"],
              [[n, *map(float, p)] for n, p in zip(names, xyz)], digits=1,
              comments=["calibration frame control markers (synthetic demo), mm",
                        "fixed frame on the table: X, Y horizontal, Z up (right-handed)"])
    rng_cal = np.random.default_rng(np.random.SeedSequence([seed, 999]))
    cam_info = []
    for c, cam in enumerate(cams):
        d = raw / f"camera{c + 1}"
        img = render_calibration_image(cam, xyz, CONTROL_RADIUS_MM, reference_xyz=refs[c], rng=rng_cal)
        ok, png = cv2.imencode(".png", img)
        atomic_write_bytes(d / "calibration.png", png.tobytes())
        uv = cam.project(xyz) + rng_cal.uniform(-GUESS_CLICK_PX, GUESS_CLICK_PX, size=(len(xyz), 2))
        write_csv(d / "calibration_guess.csv", ["name", "u_px", "v_px"],
                  [[n, float(a), float(b)] for n, (a, b) in zip(names, uv)], digits=1,
                  comments=[f"operator's rough clicks on the control markers in {cam.name}'s calibration image",
                            "pixels: u = column, v = row, centre of the top-left pixel = (0, 0)"])
        cam_info.append({"name": cam.name, "calibration_image": f"camera{c + 1}/calibration.png",
                         "calibration_guess": f"camera{c + 1}/calibration_guess.csv",
                         "reference_xyz_mm": refs[c].tolist(),
                         "reference_uv_px": [round(float(x), 4) for x in cam.project(refs[c])]})
    truth = {"schema_version": 1, "kind": "armcap.demo-truth", "version": DEMO_VERSION,
             "note": "ground truth for tests; the pipeline must not read this",
             "cameras": [_cam_dict(c) for c in cams],
             "reference_xyz_mm": [r.tolist() for r in refs],
             "control_points": {"names": names, "xyz_mm": xyz.tolist()},
             "marker_radius_mm": MARKER_RADIUS_MM, "control_radius_mm": CONTROL_RADIUS_MM,
             "render": RenderSettings().to_dict()}
    atomic_write_text(raw / "truth" / "cameras.json", _json_text(truth))
    subj_rows = [{"name": s.name, "upper_arm_mm": s.upper_arm_mm, "forearm_mm": s.forearm_mm,
                  "hand_mm": s.hand_mm, "wrist_width_mm": s.wrist_width_mm, "m_ratio": s.m_ratio,
                  "shoulder_xyz_mm": list(s.shoulder_xyz_mm), "marker1_offset": list(s.marker1_offset),
                  "marker2_offset": list(s.marker2_offset), "standard_bias_deg": s.standard_bias_deg,
                  "speed": s.speed, "amplitude": s.amplitude} for s in subjects]
    atomic_write_text(raw / "truth" / "subjects.json", _json_text({"subjects": subj_rows}))
    if progress:
        progress(1, total)

    params = {"version": DEMO_VERSION, "seed": seed, "fps": fps, "every": every}
    entries = []
    for n, spec in enumerate(takes):
        if with_stop():
            return out
        final = raw / spec.subject.name / spec.task / str(spec.trial)
        take = None
        if resume and (final / "take.json").is_file():
            try:
                old = json.loads((final / "take.json").read_text())
                if old.get("params") == params and all((final / f).is_file() for f in
                                                       [*old["videos"], old["seeds"], old["truth"]]):
                    take = old
            except (OSError, ValueError, KeyError):
                take = None
        if take is None:
            final.parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=f".{spec.trial}.", suffix=".tmp", dir=final.parent))
            try:
                take = _make_take(spec, cams, refs, fps, every, seed, tmp, with_stop)
                if take is None:
                    shutil.rmtree(tmp, ignore_errors=True)
                    return out
                if final.exists():
                    shutil.rmtree(final)
                os.replace(tmp, final)
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)
                raise
        base = f"{spec.subject.name}/{spec.task}/{spec.trial}"
        entry = {k: take[k] for k in ("id", "subject", "task", "base_task", "trial", "fps", "offset", "frames",
                                      "events", "start_frame", "end_frame", "every", "m_ratio", "ruler_mm",
                                      "standard", "reference_uv_px")}
        entry.update({"path": base, "videos": [f"{base}/{v}" for v in take["videos"]],
                      "seeds": f"{base}/{take['seeds']}", "truth": f"{base}/{take['truth']}",
                      "take_file": f"{base}/take.json"})
        entries.append(entry)
        if progress:
            progress(2 + n, total)

    manifest = {
        "schema_version": 1, "kind": "armcap.demo", "version": DEMO_VERSION, "seed": seed,
        "fps": fps, "every": every, "image_size": [cams[0].width, cams[0].height],
        "offset_convention": "camera-1 frame N shows the same instant as camera-2 frame N + offset",
        "frame_numbers": "events, start_frame, end_frame: camera-1 frames; seeds: each camera's own frames",
        "units": "mm",
        "control_points": "control_points.csv",
        "cameras": cam_info,
        "truth": {"cameras": "truth/cameras.json", "subjects": "truth/subjects.json"},
        "marker_radius_mm": MARKER_RADIUS_MM, "control_radius_mm": CONTROL_RADIUS_MM,
        "subjects": [{"name": s.name, "m_ratio": float(s.m_ratio), "ruler_mm": float(s.wrist_width_mm)}
                     for s in subjects],
        "tasks": ["standard", *TASKS, "occlusion"],
        "takes": entries,
    }
    atomic_write_text(raw / "demo.json", _json_text(manifest))
    atomic_write_text(marker, _json_text({"version": DEMO_VERSION, "seed": seed, "n_subjects": n_subjects,
                                          "takes": len(entries)}))
    return out


__all__ = ["DEMO_VERSION", "CONTROL_NAMES", "REFERENCE_XYZ", "demo_cameras", "control_points", "demo_cache_dir",
           "ensure_demo", "generate_demo", "is_complete", "load_truth", "write_npz"]
