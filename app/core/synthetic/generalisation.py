"""A generalisation set: independently rendered takes the tracker has never seen.

The demo study (:mod:`app.core.synthetic.demo`) is what the tracker and the
identification were tuned on.  This module renders takes that differ from it
in one or two ways each (:data:`VARIANTS`), with every parameter drawn from a
*range* by the take's seed, so that a fresh seed makes a take nobody tuned
for.  :func:`make_take` writes a take folder (videos, calibrations, the
operator's natural seeds, the truth); :func:`evaluate` scores a processed
take (a pipeline ``TrialResult``) against that truth.

What every take has, unless its variant changes it: the demo's cameras
(:func:`~app.core.synthetic.cameras.thesis_cameras` geometry, 40° apart,
bisector at azimuth 10°, 640 × 480, 30 frames/s, MJPEG), one of the study's
three feeding tasks by a subject of random build, a camera offset of a few
frames with camera 2 starting late, a moderate sync jerk (hand up and down at
0.8-1.2 m/s) *inside* the video — the videos start with the subject at rest,
then the jerk, then the task — and about 3.5-4 s of take.

Take folder::

    camera1.avi, camera2.avi    (camera1.mp4, camera2.mp4 for H.264 variants)
    calibration1.json, calibration2.json
                                DLT of each camera from the 8 demo control points
                                projected with ~0.2 px noise (not the exact truth)
    seeds.csv                   camera,frame,marker,u_px,v_px: the operator's natural
                                seeds, frames 0 and `every` of EACH video in its own
                                frame numbers (true projection + <= 0.45 px)
    seeds_paired.csv            diagnostic: the same clicks on the frames that pair
                                (camera 2 = camera 1 + offset) from the first frame both
                                cameras recorded
    truth.npz                   see :func:`make_take`
    take.json                   variant, seed, the drawn parameters, offset (camera-2
                                frame = camera-1 frame + offset), every, fps, m_ratio, ...

Frame conventions: ``offset`` = camera-2 frame − camera-1 frame for the same
instant (> 0: camera 2 started first, i.e. camera 1 is late; < 0: camera 2
is late).  Truth ``P_mm`` / ``angles_deg`` are indexed by camera-1 frame
0..n1−1 (as in the demo); ``*_all`` arrays cover every instant either camera
recorded, with ``frame1_all`` their camera-1 frame numbers (negative before
camera 1 started).
"""
from __future__ import annotations

import itertools
import json
import time
from pathlib import Path

import numpy as np

from app.core.errors import ArmcapError
from app.core.files.atomic import atomic_write_text
from app.core.files.tables import write_csv
from app.core.synthetic.arm import Motion, Subject, markers_from_angles
from app.core.synthetic.cameras import FIELD_CENTRE, SyntheticCamera, look_at
from app.core.synthetic.motions import SYNC_S, TASKS, min_jerk, task_motion
from app.core.synthetic.render import (
    MARKER_RADIUS_MM,
    Clutter,
    ClutterSettings,
    Renderer,
    RenderSettings,
    sphere_radius_px,
)

VERSION = "generalisation-v1"
ANGLE_COLUMNS = ["shoulder_phi", "shoulder_theta", "shoulder_psi", "elbow_phi", "elbow_psi",
                 "wrist_phi", "wrist_theta", "wrist_psi"]
SEED_CLICK_PX = 0.45            # operator's click error (radius, px)
CALIB_NOISE_PX = 0.05           # sigma of the control-point pixel noise per axis: automatic sub-pixel centres of a lit calibration frame (the demo wizard measures 0.006 px RMS); at 0.2 px the calibration alone put the 3-D floor above the 0.4 mm bar in a third of the takes, at 0.1 px still near it in some (evaluate: rms_3d_floor_mm)
MJPEG_OPTIONS = {"qmin": "1", "qmax": "3"}
#: Reference marker of each camera on the table edge (as in the demo), mm.
REFERENCE_XYZ = (np.array([340.0, 720.0, 0.0]), np.array([60.0, 620.0, 0.0]))

# ----------------------------------------------------------------------------- parameter ranges
# A range is (lo, hi) of floats (uniform), ("int", lo, hi) (inclusive), ("choice", a, b, ...), or a
# fixed value.  The defaults are the demo's set-up; each variant overrides one or two of them.
BASE: dict = {
    "task": ("choice", *TASKS),
    "offset": ("int", -6, -2),             # camera-2 frame − camera-1 frame (< 0: camera 2 starts late)
    "tail1": ("int", 0, 4),                # frames each camera stops before the end of the motion
    "tail2": ("int", 0, 4),
    "width": 640, "height": 480,
    "fps": 30.0,
    "every": 1,
    "codec": "mjpeg",
    "crf": None,
    "noise_sigma": 2.0,
    "clutter": False,
    "size": (0.93, 1.07),                  # segment-length scale of the subject
    "wrist_width_mm": (105.0, 115.0),
    "shoulder_dx_mm": (-20.0, 20.0), "shoulder_dy_mm": (-20.0, 20.0), "shoulder_dz_mm": (-15.0, 15.0),
    "speed": (0.95, 1.12),
    "amplitude": (0.9, 1.1),
    "jerk_speed_mps": (0.8, 1.2),          # peak speed of marker 7 (hand) in the sync jerk
    "separation_deg": 40.0,
    "azimuth_deg": (5.0, 15.0),
    "elevation1_deg": (12.0, 18.0), "elevation2_deg": (12.0, 18.0),
    "distance_mm": 2000.0,
    "field_mm": 800.0,
    "centre_z_mm": 300.0,
    "merge_radii": None,                   # min 5-6 distance in one view, marker radii (merge variant)
    "calib_noise_px": CALIB_NOISE_PX,      # sigma per axis of the control points' pixel noise
}

VARIANTS: dict[str, dict] = {
    "baseline": {},
    "cam1_late": {"offset": ("int", 3, 9)},
    "cam2_late": {"offset": ("int", -9, -3)},
    "hires": {"width": 1280, "height": 1024},
    "fps60": {"fps": 60.0},
    "cluttered": {"clutter": True, "noise_sigma": (5.5, 6.5), "codec": "h264", "crf": 23,
                  "body_grey": (88.0, 102.0), "window_grey": (215.0, 240.0)},
    "combing": {"task": "combing", "amplitude": (0.98, 1.06), "field_mm": (1180.0, 1250.0),
                "centre_z_mm": (470.0, 500.0)},
    "small_subject": {"size": (0.80, 0.86), "wrist_width_mm": (92.0, 100.0), "shoulder_dz_mm": (-70.0, -50.0)},
    "large_subject": {"size": (1.14, 1.20), "wrist_width_mm": (118.0, 126.0), "shoulder_dz_mm": (30.0, 50.0),
                      "field_mm": (860.0, 900.0)},
    "wide_up": {"separation_deg": (68.0, 72.0), "low_camera": ("choice", 1, 2), "low_elevation_deg": (-30.0, -22.0),
                "field_mm": (880.0, 920.0)},
    "merge": {"merge_radii": (0.6, 1.5)},
    "every5": {"every": 5},
    "fast_jerk": {"jerk_speed_mps": (1.6, 2.4)},
    # a camera pair at 15 frames/s: the hand moves twice as far between frames as at 30
    "fps15": {"fps": 15.0},
    # combing the back of the head: the hand higher and further back than `combing`, the cameras
    # framing higher still
    "combing_back": {"task": "combing_back", "amplitude": (0.98, 1.04), "field_mm": (1300.0, 1380.0),
                     "centre_z_mm": (540.0, 580.0)},
}

#: The fixed set: one take per variant with a fixed seed.
FIXED_SEEDS = {name: 1000 + i for i, name in enumerate(VARIANTS)}


def fixed_set() -> list[tuple[str, int]]:
    return list(FIXED_SEEDS.items())


def _draw(spec, rng: np.random.Generator):
    if isinstance(spec, tuple) and spec and spec[0] == "int":
        return int(rng.integers(spec[1], spec[2] + 1))
    if isinstance(spec, tuple) and spec and spec[0] == "choice":
        v = spec[1 + int(rng.integers(0, len(spec) - 1))]
        return v.item() if hasattr(v, "item") else v
    if isinstance(spec, tuple) and len(spec) == 2 and all(isinstance(x, (int, float)) for x in spec):
        return round(float(rng.uniform(spec[0], spec[1])), 4)
    return spec


def draw_params(variant: str, rng: np.random.Generator) -> dict:
    """The take's parameters: the variant's ranges over the defaults, drawn in a fixed order."""
    if variant not in VARIANTS:
        raise ArmcapError(f"unknown variant '{variant}'; choose {', '.join(VARIANTS)}")
    ranges = {**BASE, **VARIANTS[variant]}
    return {k: _draw(v, rng) for k, v in ranges.items()}


# ----------------------------------------------------------------------------- scene
def make_cameras(p: dict) -> list[SyntheticCamera]:
    """The thesis geometry (two cameras about a horizontal bisector), each with its own elevation."""
    W, H = int(p["width"]), int(p["height"])
    dist, field = float(p["distance_mm"]), float(p["field_mm"])
    centre = np.array([FIELD_CENTRE[0], FIELD_CENTRE[1], float(p["centre_z_mm"])])
    f = 0.5 * W * dist / (0.5 * field)
    elev = [float(p["elevation1_deg"]), float(p["elevation2_deg"])]
    if p.get("low_camera"):
        elev[int(p["low_camera"]) - 1] = float(p["low_elevation_deg"])
    cams = []
    for k, sgn in enumerate((-1, 1)):
        az = np.radians(float(p["azimuth_deg"]) + sgn * float(p["separation_deg"]) / 2)
        el = np.radians(elev[k])
        d = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        pos = centre + dist * d
        cams.append(SyntheticCamera(f"camera {k + 1}", pos, look_at(pos, centre), f, W, H))
    return cams


def make_subject(p: dict) -> Subject:
    k = float(p["size"])
    return Subject(
        name="G01", upper_arm_mm=300.0 * k, forearm_mm=260.0 * k, hand_mm=80.0 * k,
        wrist_width_mm=float(p["wrist_width_mm"]),
        shoulder_xyz_mm=(350.0 + p["shoulder_dx_mm"], 150.0 + p["shoulder_dy_mm"], 450.0 + p["shoulder_dz_mm"]),
        marker2_offset=(0.0, -100.0 * k, -180.0 * k), marker1_offset=(0.0, 50.0 * k, -180.0 * k),
        standard_bias_deg={}, speed=float(p["speed"]), amplitude=float(p["amplitude"]))


def _slice(m: Motion, idx) -> Motion:
    return Motion(m.fps, m.trunk[idx], m.trunk_shift[idx], m.shoulder[idx], m.elbow[idx], m.wrist[idx], {})


def _hand_peak_speed(subject: Subject, m: Motion, lo: int, hi: int) -> float:
    P = markers_from_angles(subject, _slice(m, np.arange(lo, hi)))
    return float(np.max(np.linalg.norm(np.diff(P[:, 6], axis=0), axis=-1)) * m.fps / 1000.0)


def make_motion(p: dict, subject: Subject, pre: int, rng: np.random.Generator) -> Motion:
    """The task with its sync jerk scaled to the drawn hand speed, ``pre`` rest frames before it,
    cut a few frames after the task ends.  Events in instants (rows of the motion)."""
    fps = float(p["fps"])
    seed = int(rng.integers(0, 2 ** 31))
    n_sync = int(round(SYNC_S * fps))
    deg = 35.0
    for _ in range(3):               # hand speed is proportional to the jerk's amplitude; refine twice
        m = task_motion(p["task"], subject, fps=fps, rng=np.random.default_rng(seed), sync_deg=deg)
        v = _hand_peak_speed(subject, m, 0, n_sync + 1)
        deg *= float(p["jerk_speed_mps"]) / v
    m = task_motion(p["task"], subject, fps=fps, rng=np.random.default_rng(seed), sync_deg=deg)
    end = min(m.n_frames, m.events["end"] + int(round(0.15 * fps)) + 1)
    idx = np.concatenate([np.zeros(pre, int), np.arange(end)])
    out = _slice(m, idx)
    out.events = {k: v + pre for k, v in m.events.items()}
    out.events["jerk"] = pre
    p["jerk_deg"] = round(deg, 4)
    return out


def _merge_motion(subject: Subject, m: Motion, cams, target_radii: float):
    """Turn the forearm (elbow ψ, a smooth bump) so that markers 5 and 6 line up
    with one camera's ray at one frame of the task, their image distance
    reaching ``target_radii`` marker radii there (one passes in front of the
    other; their blobs merge for a few frames)."""
    from app.core.synthetic.demo import aligned_pass

    ci, f = aligned_pass(subject, m, cams, margin=8)
    cam = cams[ci]
    deltas = np.arange(-120.0, 120.0 + 1e-9, 0.1)
    many = _slice(m, np.full(len(deltas), f))
    many.elbow = many.elbow.copy()
    many.elbow[:, 1] += deltas
    Pm = markers_from_angles(subject, many)
    uv = cam.project(Pm)
    d = np.hypot(*(uv[:, 4] - uv[:, 5]).T)
    r = sphere_radius_px(cam, Pm[:, 4], MARKER_RADIUS_MM)
    i_min = int(np.argmin(d + 1e3 * (np.abs(deltas) > 100)))
    side = np.arange(len(deltas))
    side = side[(np.sign(deltas) == np.sign(deltas[i_min])) & (np.abs(deltas) <= abs(deltas[i_min]))]
    j = side[int(np.argmin(np.abs(d[side] / r[side] - target_radii)))]
    delta = float(deltas[j])
    width = 0.5 * m.fps
    t = np.arange(m.n_frames)
    out = _slice(m, np.arange(m.n_frames))
    out.elbow = out.elbow.copy()
    out.elbow[:, 1] += delta * min_jerk(1.0 - np.abs(t - f) / width)
    out.events = dict(m.events)
    return out, ci, f, delta


def _visibility(cam: SyntheticCamera, P: np.ndarray, ref) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(uv (F, 7, 2), radius px (F, 7), visible (F, 7)): in the image, in front of the camera and the
    centre not covered by a nearer sphere (another marker or the reference marker)."""
    F = len(P)
    uv = cam.project(P)
    r = sphere_radius_px(cam, P.reshape(-1, 3), MARKER_RADIUS_MM).reshape(F, 7)
    depth = cam.depth(P)
    W, H = cam.width, cam.height
    vis = np.all((uv > -0.5) & (uv < np.array([W - 0.5, H - 0.5])), axis=-1) & (depth > 0)
    allp = np.concatenate([P, np.broadcast_to(np.asarray(ref, float), (F, 1, 3))], axis=1)
    uva = cam.project(allp)
    ra = sphere_radius_px(cam, allp.reshape(-1, 3), MARKER_RADIUS_MM).reshape(F, 8)
    da = cam.depth(allp)
    dd = np.linalg.norm(uv[:, :, None] - uva[:, None], axis=-1)               # (F, 7, 8)
    covered = (dd < ra[:, None, :]) & (da[:, None, :] < depth[:, :, None])
    vis &= ~covered.any(axis=-1)
    return uv, r, vis


def _close_pairs(uv, r, vis, cam_no, limit=2.0) -> list[dict]:
    """Marker pairs whose blobs touch (centres within ``limit`` radii + 1 px) somewhere."""
    out = []
    for a, b in itertools.combinations(range(7), 2):
        d = np.hypot(*(uv[:, a] - uv[:, b]).T)
        lim = limit * np.maximum(r[:, a], r[:, b]) + 1.0
        near = (d < lim) & vis[:, a] & vis[:, b] | (d < lim) & (vis[:, a] ^ vis[:, b])
        if near.any():
            f = int(np.argmin(np.where(near, d, np.inf)))
            out.append({"camera": cam_no, "markers": [a + 1, b + 1], "frame": f,
                        "distance_px": round(float(d[f]), 3), "radius_px": round(float(max(r[f, a], r[f, b])), 3),
                        "frames": np.flatnonzero(near).tolist()})
    return out


def _seed_rows(cam_no, frames, uv, rng) -> list[list]:
    from app.core.synthetic.demo import seed_rows
    return seed_rows(cam_no, frames, uv, rng, click_px=SEED_CLICK_PX)


def _window_rect(cam, tracks_uv: np.ndarray, rng) -> tuple[list[int], float]:
    """A bright window where no marker goes: the candidate rectangle farthest from every marker track."""
    W, H = cam.width, cam.height
    w, h = int(0.2 * W), int(0.24 * H)
    pts = tracks_uv.reshape(-1, 2)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    best = None
    for x0 in np.linspace(4, W - w - 4, 9):
        for y0 in np.linspace(4, H - h - 4, 7):
            dx = np.maximum(np.maximum(x0 - pts[:, 0], pts[:, 0] - (x0 + w)), 0)
            dy = np.maximum(np.maximum(y0 - pts[:, 1], pts[:, 1] - (y0 + h)), 0)
            margin = float(np.hypot(dx, dy).min()) if len(pts) else np.inf
            if best is None or margin > best[0]:
                best = (margin, [int(x0), int(y0), int(x0) + w, int(y0) + h])
    return best[1], best[0]


def control_frame(p: dict) -> tuple[list[str], np.ndarray]:
    """The 8 demo control points, where the lab puts the calibration frame for this take: the demo's
    frame for the demo's field; for a bigger or higher field (combing, large subjects, wide_up) the
    frame scaled by field/800 about its centre and raised with the field centre."""
    from app.core.synthetic.demo import control_points
    names, xyz = control_points()
    s = float(p["field_mm"]) / 800.0
    dz = float(p["centre_z_mm"]) - 300.0
    if s != 1.0 or dz != 0.0:
        c = xyz.mean(axis=0)
        xyz = c + (xyz - c) * s + np.array([0.0, 0.0, dz])
    return names, xyz


def _calibrate(cam: SyntheticCamera, p: dict, rng):
    from app.core.calib.calibration import calibrate
    names, xyz = control_frame(p)
    uv = cam.project(xyz) + rng.normal(0.0, float(p.get("calib_noise_px", CALIB_NOISE_PX)), size=(len(xyz), 2))
    cal = calibrate(names, xyz, uv, image_size=(cam.width, cam.height), camera_name=cam.name)
    inside = bool(np.all((uv > 0) & (uv < np.array([cam.width - 1, cam.height - 1]))))
    return cal, inside


def _json_text(obj) -> str:
    return json.dumps(obj, indent=1, allow_nan=False) + "\n"


# ----------------------------------------------------------------------------- a take
def _plan(variant: str, seed: int, attempt: int) -> dict:
    """Everything but the pixels: parameters, cameras, motion, per-camera truth (raises if unusable)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, attempt, 0x6E5]))
    p = draw_params(variant, rng)
    p["variant"] = variant
    cams = make_cameras(p)
    subj = make_subject(p)
    every = int(p["every"])
    k = int(p["offset"])
    pre = abs(k) + every + 4
    motion = make_motion(p, subj, pre, rng)
    merge = None
    if p.get("merge_radii") is not None:
        motion, ci, f, delta = _merge_motion(subj, motion, cams, float(p["merge_radii"]))
        merge = {"camera": ci + 1, "instant": int(f), "elbow_psi_bump_deg": round(delta, 3)}
    P_all = markers_from_angles(subj, motion)
    A_all = motion.true_angles()
    T = motion.n_frames
    a = [max(k, 0), max(-k, 0)]                      # first instant of camera 1, camera 2
    # camera-2 frame = camera-1 frame + offset  <=>  offset = a1 - a2
    assert a[0] - a[1] == k
    n = [T - a[0] - int(p["tail1"]), T - a[1] - int(p["tail2"])]
    P_cam, uv_cam, r_cam, vis_cam = [], [], [], []
    for c in range(2):
        P = P_all[a[c]:a[c] + n[c]]
        uv, r, vis = _visibility(cams[c], P, REFERENCE_XYZ[c])
        P_cam.append(P), uv_cam.append(uv), r_cam.append(r), vis_cam.append(vis)
    seed_frames = [[0, every], [0, every]]
    f0 = max(0, -k)
    paired = [[f0, f0 + every], [f0 + k, f0 + k + every]]
    for c in range(2):
        for f in set(seed_frames[c]) | set(paired[c]):
            if not vis_cam[c][f].all():
                raise _Redraw(f"camera {c + 1} frame {f}: markers "
                              f"{(np.flatnonzero(~vis_cam[c][f]) + 1).tolist()} not visible in a seed frame")
            d = np.hypot(*(uv_cam[c][f][:, None] - uv_cam[c][f][None]).transpose(2, 0, 1))
            np.fill_diagonal(d, np.inf)
            if d.min() < 2.5 * r_cam[c][f].max() + 2:
                raise _Redraw(f"camera {c + 1} frame {f}: two markers touch in a seed frame")
        if vis_cam[c].mean() < 0.97:
            raise _Redraw(f"camera {c + 1}: markers leave the image in {100 * (1 - vis_cam[c].mean()):.1f} % "
                          "of the marker-frames")
    if merge is not None:
        c = merge["camera"] - 1
        d = np.hypot(*(uv_cam[c][:, 4] - uv_cam[c][:, 5]).T)
        rr = np.maximum(r_cam[c][:, 4], r_cam[c][:, 5])
        fm = int(np.argmin(d))
        merge.update({"frame": fm, "distance_px": round(float(d[fm]), 3), "radius_px": round(float(rr[fm]), 3),
                      "distance_radii": round(float(d[fm] / rr[fm]), 3),
                      "frames_merged": np.flatnonzero(d < 2 * rr + 1.0).tolist(),
                      "frames_hidden": {str(mm + 5): np.flatnonzero(~vis_cam[c][:, mm + 4]).tolist()
                                        for mm in range(2)}})
        if not d[fm] < 2 * rr[fm]:
            raise _Redraw("the 5-6 pass does not merge")
    return dict(p=p, cams=cams, subj=subj, motion=motion, P_all=P_all, A_all=A_all, T=T, a=a, n=n, k=k,
                every=every, P_cam=P_cam, uv_cam=uv_cam, r_cam=r_cam, vis_cam=vis_cam, seed_frames=seed_frames,
                paired=paired, merge=merge, rng=rng)


class _Redraw(Exception):
    pass


def plan_take(variant: str, seed: int) -> dict:
    """A take without its pixels: drawn parameters ``p``, cameras, subject, motion, and per camera
    the true points ``P_cam``, projections ``uv_cam``, radii ``r_cam`` and visibility ``vis_cam``
    on its own frames (``a``: first instant of each camera, ``k``: the offset, ``n``: frames).
    A draw whose seed frames do not show all seven markers well apart is drawn again."""
    why = []
    for attempt in range(25):
        try:
            plan = _plan(variant, int(seed), attempt)
            plan["redraws"] = why
            return plan
        except _Redraw as err:
            why.append(str(err))
    raise ArmcapError(f"variant {variant} seed {seed}: no usable draw ({why[-1]})")


def make_take(variant: str, seed: int, out_dir) -> dict:
    """Render one take of ``variant`` for ``seed`` into ``out_dir``; return its take.json dict.

    The parameters come from the variant's ranges with generators seeded by
    ``seed`` (a draw whose seed frames would not show all seven markers apart,
    or whose markers leave the image, is drawn again, deterministically).

    truth.npz: ``P_mm`` (n1, 7, 3), ``angles_deg`` (n1, 8) by camera-1 frame;
    ``P_all_mm``, ``angles_all_deg``, ``frame1_all`` over every recorded
    instant; per camera c = 1, 2 on its own frames: ``uv{c}_px`` (n_c, 7, 2)
    true projections, ``visible{c}`` (n_c, 7), ``radius{c}_px`` (n_c, 7),
    ``P{c}_mm``; ``angle_columns``, ``offset``, ``fps``, ``every``, events.
    """
    from app.core.synthetic.demo import write_npz
    from app.core.video.writer import write_video

    t_start = time.perf_counter()
    plan = plan_take(variant, seed)
    why = plan["redraws"]
    p, cams, rng = plan["p"], plan["cams"], plan["rng"]
    k, a, n, every = plan["k"], plan["a"], plan["n"], plan["every"]
    fps = float(p["fps"])
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    r_cam_noise = [np.random.default_rng(s) for s in np.random.SeedSequence([seed, 0xCA]).spawn(2)]
    r_click, r_cal = (np.random.default_rng(s) for s in np.random.SeedSequence([seed, 0xC1]).spawn(2))

    settings = RenderSettings(noise_sigma=float(p["noise_sigma"]))
    clutter_info = []
    ext = "mp4" if p["codec"] == "h264" else "avi"
    videos = [f"camera1.{ext}", f"camera2.{ext}"]
    for c in range(2):
        ren = Renderer(cams[c], settings, reference_xyz=REFERENCE_XYZ[c], variant=c)
        clutter = None
        if p["clutter"]:
            rect, margin = _window_rect(cams[c], plan["uv_cam"][c], rng)
            cs = ClutterSettings(body_grey=float(p["body_grey"]), window_grey=float(p["window_grey"]),
                                 window_rect=tuple(rect))
            clutter = Clutter(cams[c], cs, settings, variant=c, seed=int(seed) * 2 + c)
            clutter_info.append({"camera": c + 1, "window_rect_px": rect, "window_margin_px": round(margin, 1),
                                 **{kk: vv for kk, vv in cs.to_dict().items() if kk != "window_rect"}})
        P = plan["P_cam"][c]

        def frames(c=c, ren=ren, clutter=clutter, P=P):
            for i in range(len(P)):
                under = clutter.underlay(P[i], plan["subj"].m_ratio) if clutter is not None else None
                yield ren.render(P[i], MARKER_RADIUS_MM, None, (0.0, 0.0), r_cam_noise[c], underlay=under)

        if p["codec"] == "h264":
            write_video(out / videos[c], frames(), fps, "h264", options={"crf": str(int(p["crf"]))})
        else:
            write_video(out / videos[c], frames(), fps, "mjpeg", options=MJPEG_OPTIONS)

    cal_info = []
    for c in range(2):
        cal, inside = _calibrate(cams[c], p, r_cal)
        cal.save(out / f"calibration{c + 1}.json")
        cal_info.append({"rms_px": round(float(cal.rms_px), 4), "control_points_in_image": inside})

    uv_cam = plan["uv_cam"]
    header = ["camera", "frame", "marker", "u_px", "v_px"]
    conv = ["camera 1-based; frame = that camera's own 0-based frame number",
            "pixels: u = column, v = row, centre of the top-left pixel = (0, 0)"]
    rows = [r for c in range(2) for r in _seed_rows(c + 1, plan["seed_frames"][c], uv_cam[c], r_click)]
    write_csv(out / "seeds.csv", header, rows,
              comments=["operator's labels of markers 1-7 in the first two sampled frames of each video "
                        "(generalisation set: true projection + <= 0.45 px)", *conv])
    rows_p = [r for c in range(2) for r in _seed_rows(c + 1, plan["paired"][c], uv_cam[c], r_click)]
    write_csv(out / "seeds_paired.csv", header, rows_p,
              comments=["diagnostic seeds on paired frames (camera-2 frame = camera-1 frame + offset)", *conv])

    T = plan["T"]
    frame1_all = np.arange(T) - a[0]
    events = {name: int(f - a[0]) for name, f in plan["motion"].events.items()}
    names = list(events)
    P_all, A_all = plan["P_all"], plan["A_all"]
    write_npz(out / "truth.npz", {
        "P_mm": plan["P_cam"][0], "angles_deg": A_all[a[0]:a[0] + n[0]],
        "P_all_mm": P_all, "angles_all_deg": A_all, "frame1_all": frame1_all.astype(np.int64),
        "angle_columns": np.array(ANGLE_COLUMNS),
        "P1_mm": plan["P_cam"][0], "P2_mm": plan["P_cam"][1],
        "uv1_px": uv_cam[0], "uv2_px": uv_cam[1],
        "visible1": plan["vis_cam"][0], "visible2": plan["vis_cam"][1],
        "radius1_px": plan["r_cam"][0], "radius2_px": plan["r_cam"][1],
        "offset": np.int64(k), "fps": np.float64(fps), "every": np.int64(every),
        "event_names": np.array(names), "event_frames": np.array([events[x] for x in names], np.int64),
    })
    P7 = P_all[:, 6]
    js, je = plan["motion"].events["jerk"], plan["motion"].events["sync"]
    v7 = np.linalg.norm(np.diff(P7[js:je + 1], axis=0), axis=-1) * fps / 1000.0
    close = []
    for c in range(2):
        close += _close_pairs(uv_cam[c], plan["r_cam"][c], plan["vis_cam"][c], c + 1)
    params = {kk: (vv.item() if hasattr(vv, "item") else vv) for kk, vv in p.items()}
    take = {
        "schema_version": 1, "kind": "armcap.generalisation-take", "version": VERSION,
        "variant": variant, "seed": int(seed), "params": params, "task": p["task"],
        "offset": int(k),
        "offset_convention": "camera-2 frame = camera-1 frame + offset (offset > 0: camera 1 started late)",
        "every": int(every), "fps": fps, "m_ratio": float(plan["subj"].m_ratio),
        "ruler_mm": float(plan["subj"].wrist_width_mm),
        "frames": [int(x) for x in n], "image_size": [int(p["width"]), int(p["height"])],
        "events": events, "seed_frames": plan["seed_frames"], "paired_seed_frames": plan["paired"],
        "videos": videos, "calibrations": ["calibration1.json", "calibration2.json"],
        "seeds": "seeds.csv", "seeds_paired": "seeds_paired.csv", "truth": "truth.npz",
        "codec": p["codec"], "calibration": cal_info,
        "jerk_peak_speed_mps": round(float(v7.max()), 4) if len(v7) else None,
        "merge": plan["merge"], "close_pairs": close, "clutter": clutter_info,
        "visible_fraction": [round(float(v.mean()), 4) for v in plan["vis_cam"]],
        "cameras": [{"name": cam.name, "position_mm": cam.position.round(3).tolist(), "f_px": cam.f_px,
                     "width": cam.width, "height": cam.height} for cam in cams],
        "redraws": why,
        "render_s": round(time.perf_counter() - t_start, 3),
    }
    atomic_write_text(out / "take.json", _json_text(take))
    return take


def take_inputs(take_dir, paired: bool = False) -> dict:
    """Keyword arguments for :func:`app.core.pipeline.runner.run_take` (true offset and step)."""
    d = Path(take_dir)
    take = json.loads((d / "take.json").read_text())
    return {"calibrations": [str(d / x) for x in take["calibrations"]],
            "videos": [str(d / x) for x in take["videos"]],
            "seeds": str(d / (take["seeds_paired"] if paired else take["seeds"])),
            "offset": str(take["offset"]), "every": int(take["every"]), "m_ratio": float(take["m_ratio"]),
            "ruler_mm": float(take["ruler_mm"])}
