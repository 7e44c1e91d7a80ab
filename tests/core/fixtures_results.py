"""Realistic processed-trial and study folders built from the synthetic engine.

The folders follow docs/FORMATS.md exactly as ``armcap process`` / ``armcap
demo`` write them: trial.json, camera<k>_tracks.csv, points3d.csv (with a
``filled`` column), angles.csv, angles_corrected.csv (when a standard take
is given), summary.csv, sync.json and calibration<k>.json.  The 2-D data are
the thesis cameras' projections of the synthetic arm plus pixel noise; the
calibrations are solved from noisy control-point pixels, so reconstruction,
angles and the error analysis carry realistic small errors.

Gaps and fills, per task take (see :func:`gap_samples`): camera 1 loses
marker 4 for two samples (no 3-D point there: NaN, n_cameras 1, the angles
that need it NaN); camera 2 loses marker 7 for two or three samples, which
are gap-filled in 2-D (status ``filled``) and flagged ``filled`` in 3-D and
in the angles.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from app import __version__
from app.core.calib.calibration import calibrate
from app.core.calib.triangulate import reconstruct
from app.core.files.tables import write_csv
from app.core.formats.results import write_angles, write_points3d, write_summary
from app.core.kinematics.angles import apply_deviation, initial_deviation, joint_angles
from app.core.study.ranges import trial_ranges
from app.core.synthetic.arm import markers_from_angles
from app.core.synthetic.cameras import thesis_cameras
from app.core.synthetic.motions import make_subjects, standard_motion, task_motion

FPS = 30.0
CAMERA2_OFFSET = 3                   # camera 2's frame = camera 1's frame + 3
#: Control frame (mm): 8 non-coplanar points spanning the 800 mm field.
CONTROL_XYZ = np.array([[0.0, 0.0, 0.0], [700.0, 0.0, 40.0], [700.0, 680.0, 0.0], [20.0, 700.0, 60.0],
                        [60.0, 40.0, 520.0], [650.0, 60.0, 560.0], [690.0, 640.0, 500.0], [40.0, 660.0, 540.0]])
CONTROL_NAMES = [f"ball{i + 1}" for i in range(8)]
GAP_MARKER4 = (20, 21)               # sample indices where camera 1 misses marker 4 (F >= 40 samples)
FILL_MARKER7 = (30, 31, 32)          # sample indices where camera 2's marker 7 is gap-filled


def gap_samples(F: int) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """(marker-4 gap, marker-7 fill) sample indices of a take with F samples:
    the constants above for F >= 40, else the same places scaled to F."""
    if F >= 40:
        return GAP_MARKER4, FILL_MARKER7
    g = int(round(0.45 * F))
    f = int(round(0.7 * F))
    return (g, g + 1), (f, f + 1)


@dataclass
class BuiltTrial:
    """What a test needs to check a folder against its source."""
    path: Path
    id: str
    frames: np.ndarray          # camera-1 frames processed
    P_true: np.ndarray          # (F, 7, 3) true markers at those frames
    P: np.ndarray               # (F, 7, 3) reconstructed (NaN in gaps)
    filled: np.ndarray          # (F, 7) bool
    start_sample: int
    end_sample: int
    gap_samples: tuple = ()        # samples where marker 4 has no 3-D point
    fill_samples: tuple = ()       # samples where marker 7 is gap-filled


def make_calibrations(rng: np.random.Generator, noise_px: float = 0.3):
    """Noisy DLT calibrations of the two thesis cameras from the control frame."""
    cams = thesis_cameras()
    cals = []
    for k, cam in enumerate(cams):
        uv = cam.project(CONTROL_XYZ) + rng.normal(0, noise_px, (len(CONTROL_XYZ), 2))
        cals.append(calibrate(CONTROL_NAMES, CONTROL_XYZ, uv, image_size=(cam.width, cam.height),
                              camera_name=f"camera {k + 1}"))
    return cams, cals


def _write_tracks(path: Path, frames: np.ndarray, uv: np.ndarray, status: np.ndarray, conf: np.ndarray) -> None:
    rows = []
    for i, f in enumerate(frames):
        for m in range(uv.shape[1]):
            rows.append([int(f), m + 1, uv[i, m, 0], uv[i, m, 1], status[i, m], conf[i, m]])
    write_csv(path, ["frame", "marker", "u_px", "v_px", "status", "confidence"], rows,
              [f"armcap {__version__} 2-D marker tracks", "units: pixels, u = column right, v = row down",
               "frame = this camera's own frame index"], digits=3)


def write_trial(root: Path, subject, task: str, trial: str, motion, cams, cals, rng: np.random.Generator,
                every: int = 2, noise_px: float = 0.3, gaps: bool = True, offset: np.ndarray | None = None,
                standard_id: str | None = None, tracks: bool = True, sync: bool = True) -> BuiltTrial:
    """One processed trial folder under ``root`` (created)."""
    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    P_all = markers_from_angles(subject, motion)
    sync_frame = int(motion.events.get("sync", 0))
    frames = np.arange(sync_frame, motion.n_frames, every)
    P_true = P_all[frames]
    F = len(frames)
    uv = np.stack([c.project(P_true) for c in cams]) + rng.normal(0, noise_px, (2, F, 7, 2))
    status = np.full((2, F, 7), "tracked", dtype=object)
    status[:, 0] = "seeded"
    status[:, 1] = "seeded"
    conf = np.clip(rng.normal(0.95, 0.02, (2, F, 7)), 0, 1)
    filled = np.zeros((F, 7), bool)
    gap4, fill7 = gap_samples(F) if gaps and F >= 10 else ((), ())
    if fill7:
        for i in gap4:
            uv[0, i, 3] = np.nan
            status[0, i, 3] = "missing"
            conf[0, i, 3] = np.nan
        a, b = fill7[0] - 1, fill7[-1] + 1
        for i in fill7:              # 2-D linear gap fill between the neighbours
            w = (i - a) / (b - a)
            uv[1, i, 6] = (1 - w) * uv[1, a, 6] + w * uv[1, b, 6]
            status[1, i, 6] = "filled"
            conf[1, i, 6] = 0.0
            filled[i, 6] = True
    rec = reconstruct(cals, uv)
    ang = joint_angles(rec.xyz, subject.m_ratio, filled=filled)
    time_s = (frames - sync_frame) / FPS
    start = int(motion.events.get("start", frames[0]))
    end = int(motion.events.get("end", frames[-1]))
    s_idx = int(np.searchsorted(frames, start))
    e_idx = int(np.searchsorted(frames, end, side="right") - 1)
    write_points3d(root / "points3d.csv", frames, rec, filled=filled,
                   extra_comments=[f"calibrations: {root / 'calibration1.json'}, {root / 'calibration2.json'}"])
    write_angles(root / "angles.csv", frames, time_s, ang)
    corrected = None
    if offset is not None:
        corrected = apply_deviation(ang, offset)
        write_angles(root / "angles_corrected.csv", frames, time_s, corrected,
                     [f"standard position: {standard_id}"])
    write_summary(root / "summary.csv", trial_ranges(ang, s_idx, e_idx), ang.description,
                  corrected=trial_ranges(corrected, s_idx, e_idx) if corrected is not None else None)
    offsets = [0, CAMERA2_OFFSET]
    if tracks:
        for c in range(2):
            _write_tracks(root / f"camera{c + 1}_tracks.csv", frames + offsets[c], uv[c], status[c], conf[c])
    if sync:
        (root / "sync.json").write_text(json.dumps({
            "offsets": offsets, "method": "auto",
            "evidence": {"camera1_frame": sync_frame, "camera2_frame": sync_frame + offsets[1], "score": 0.93},
            "unpaired": {"camera1": [], "camera2": []}}, indent=1))
    for c, cal in enumerate(cals):
        cal.save(root / f"calibration{c + 1}.json")
    tid = f"{subject.name}/{task}/{trial}"
    meta = {
        "schema_version": 1, "kind": "armcap.trial", "subject": subject.name, "task": task, "trial": trial,
        "fps": FPS, "every": every, "frames": [int(f) for f in frames], "start_frame": start, "end_frame": end,
        "m_ratio": subject.m_ratio, "ruler_mm": subject.wrist_width_mm, "units": "mm", "convention": "thesis",
        "videos": [f"raw/{tid}/camera1.mp4", f"raw/{tid}/camera2.mp4"],
        "calibrations": ["calibration1.json", "calibration2.json"], "offsets": offsets,
        "detect_settings": [{"method": "modern", "threshold": 180, "min_area": 20}] * 2,
        "track_settings": {"method": "gated", "gate_px": 25.0, "every": every},
        "software": f"armcap {__version__}", "created": "2026-01-01T00:00:00+00:00",
        "standard": ({"offset_deg": {c: float(o) for c, o in zip(ang.columns, offset)}, "take": standard_id}
                     if offset is not None else None),
    }
    (root / "trial.json").write_text(json.dumps(meta, indent=1))
    return BuiltTrial(root, tid, frames, P_true, rec.xyz, filled, s_idx, e_idx, gap4, fill7)


def build_trial(path: Path, seed: int = 0, task: str = "drinking", every: int = 2,
                with_standard: bool = True, **kw) -> BuiltTrial:
    """A single processed trial folder at ``path`` (with a corrected angle file)."""
    rng = np.random.default_rng(seed)
    subj = make_subjects(1, seed=seed + 3)[0]
    cams, cals = make_calibrations(rng)
    offset = None
    if with_standard:
        std = standard_motion(subj, rng=rng)
        P = markers_from_angles(subj, std)
        uv = np.stack([c.project(P) for c in cams]) + rng.normal(0, 0.3, (2, *P.shape[:2], 2))
        offset = initial_deviation(joint_angles(reconstruct(cals, uv).xyz, subj.m_ratio))
    motion = task_motion(task, subj, fps=FPS, rng=rng)
    return write_trial(path, subj, task, "1", motion, cams, cals, rng, every=every, offset=offset,
                       standard_id=f"{subj.name}/standard/1" if with_standard else None, **kw)


def build_study(path: Path, n_subjects: int = 2, tasks=("drinking", "fork"), n_trials: int = 1,
                every: int = 2, seed: int = 5, name: str = "synthetic feeding study") -> dict[str, BuiltTrial]:
    """A study folder: study.json plus results/<subject>/<task>/<trial>/ for
    every subject's standard take and task takes.  Returns id -> BuiltTrial."""
    path = Path(path)
    rng = np.random.default_rng(seed)
    cams, cals = make_calibrations(rng)
    subjects = make_subjects(n_subjects, seed=seed)
    built: dict[str, BuiltTrial] = {}
    entries = []
    for subj in subjects:
        std_id = f"{subj.name}/standard/1"
        std_motion = standard_motion(subj, rng=rng)
        b = write_trial(path / "results" / std_id, subj, "standard", "1", std_motion, cams, cals, rng,
                        every=every, gaps=False)
        built[std_id] = b
        std_ang = joint_angles(b.P, subj.m_ratio)
        offset = initial_deviation(std_ang)
        entries.append({"id": std_id, "subject": subj.name, "task": "standard", "trial": "1",
                        "path": f"results/{std_id}", "video_paths": [f"raw/{std_id}/camera1.mp4",
                                                                     f"raw/{std_id}/camera2.mp4"],
                        "standard": None})
        for task in tasks:
            for k in range(1, n_trials + 1):
                tid = f"{subj.name}/{task}/{k}"
                motion = task_motion(task, subj, fps=FPS, rng=rng)
                built[tid] = write_trial(path / "results" / tid, subj, task, str(k), motion, cams, cals, rng,
                                         every=every, offset=offset, standard_id=std_id)
                entries.append({"id": tid, "subject": subj.name, "task": task, "trial": str(k),
                                "path": f"results/{tid}", "video_paths": [f"raw/{tid}/camera1.mp4",
                                                                          f"raw/{tid}/camera2.mp4"],
                                "standard": std_id})
    study = {"schema_version": 1, "kind": "armcap.study", "name": name,
             "subjects": [s.name for s in subjects], "tasks": list(tasks), "trials": entries}
    (path / "study.json").write_text(json.dumps(study, indent=1))
    return built
