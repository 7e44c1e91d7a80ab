"""Fresh recordings for the study tests and benchmark (not the demo's): a "lab" folder with the
calibration frame's control points, each camera's calibration image (and a calibration video),
the operator's rough clicks on it, and short two-camera takes of the synthetic arm with their
seeds.  Frame ``k`` of camera 1 shows the arm at motion sample ``s0 + k``; camera 2 started
``offset`` frames earlier (its frame ``k + offset`` shows the same instant)."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from app.core.files.tables import write_csv
from app.core.synthetic.arm import Subject, markers_from_angles
from app.core.synthetic.cameras import thesis_cameras
from app.core.synthetic.demo import _standard_with_sync
from app.core.synthetic.motions import SYNC_S, task_motion
from app.core.video.writer import write_video

#: the corners of a 460 x 400 x 280 mm calibration frame (a few mm as built), inside both views
CONTROL_XYZ = np.array([[-20.0, 100.0, 160.0], [-21.5, 102.0, 440.5], [-18.0, 500.0, 161.0], [-20.5, 498.5, 440.0],
                        [441.0, 100.5, 159.0], [440.0, 99.0, 441.5], [438.5, 500.0, 160.5], [440.5, 501.5, 438.0]])
NAMES = [f"ball{i + 1}" for i in range(8)]
MARKER_RADIUS_MM = 10.0
CONTROL_RADIUS_MM = 14.0
AZIMUTH_DEG = 25.0          # no two markers merge in either view (tests/gui/make_trial.py)


def cameras():
    return thesis_cameras(bisector_azimuth_deg=AZIMUTH_DEG)


def _frame(cam, P, radius_mm, rng, width=640, height=480) -> np.ndarray:
    img = np.clip(np.full((height, width), 35.0) + rng.normal(0.0, 3.0, (height, width)), 0, 255).astype(np.uint8)
    uv = cam.project(P)
    r = cam.f_px * radius_mm / np.maximum(cam.depth(P), 1.0)
    for (u, v), rr in zip(uv, r):
        cv2.circle(img, (int(round(u * 16)), int(round(v * 16))), int(round(rr * 16)), 235, -1, cv2.LINE_AA, 4)
    return img


def make_calibration(folder, seed: int = 0) -> dict:
    """Control points CSV, per camera a calibration PNG, a 3-frame calibration video and rough clicks."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    write_csv(folder / "control_points.csv", ["name", "X_mm", "Y_mm", "Z_mm"],
              [[n, *xyz] for n, xyz in zip(NAMES, CONTROL_XYZ)], digits=2)
    out = {"points": folder / "control_points.csv", "images": [], "videos": [], "guesses": []}
    for c, cam in enumerate(cameras()):
        img = _frame(cam, CONTROL_XYZ, CONTROL_RADIUS_MM, rng)
        cv2.imwrite(str(folder / f"calib{c + 1}.png"), img)
        write_video(folder / f"calib{c + 1}.avi", [img, img, img], 30.0, codec="mjpeg")
        guess = cam.project(CONTROL_XYZ) + rng.uniform(-3, 3, (8, 2))
        write_csv(folder / f"guess{c + 1}.csv", ["name", "u_px", "v_px"],
                  [[n, *uv] for n, uv in zip(NAMES, guess)], digits=1)
        out["images"].append(folder / f"calib{c + 1}.png")
        out["videos"].append(folder / f"calib{c + 1}.avi")
        out["guesses"].append(folder / f"guess{c + 1}.csv")
    return out


def make_take(folder, task: str = "drinking", frames: int = 30, offset: int = 3, cam2_short: int = 2,
              seed: int = 0, lead: int = 2) -> dict:
    """Two MJPEG videos and the seeds (each camera's first two frames) of a short take that starts
    ``lead`` frames before the sync jerk (the hand up and down), so the automatic offset has it."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    subject = Subject()
    if task == "standard":
        motion = _standard_with_sync(subject, 30.0, np.random.default_rng(seed))
    else:
        motion = task_motion(task if task in ("drinking", "fork", "spoon") else "drinking", subject,
                             rng=np.random.default_rng(seed))
    s0 = int(motion.events["sync"]) - int(round(SYNC_S * 30.0)) - lead      # < 0: held at rest before
    P = markers_from_angles(subject, motion)
    counts = [frames, frames + offset - cam2_short]
    offs = [0, offset]
    videos, rows = [], []
    for c, cam in enumerate(cameras()):
        idx = [int(np.clip(s0 + k - offs[c], 0, len(P) - 1)) for k in range(counts[c])]
        path = folder / f"camera{c + 1}.avi"
        write_video(path, (_frame(cam, P[i], MARKER_RADIUS_MM, rng) for i in idx), 30.0, codec="mjpeg")
        videos.append(path)
        for k in (offs[c], offs[c] + 1):           # the camera's own frames showing camera-1 frames 0, 1
            uv = cam.project(P[idx[k]])
            rows += [[c + 1, k, m + 1, uv[m, 0], uv[m, 1]] for m in range(7)]
    write_csv(folder / "seeds.csv", ["camera", "frame", "marker", "u_px", "v_px"], rows, digits=3)
    return {"videos": videos, "seeds": folder / "seeds.csv", "offset": offset, "task": task}
