"""A rendered stand-in for real outdoor field footage.

What it imitates: a soccer kick filmed outdoors by two black-and-white
cameras about 45° apart, 720 × 220 pixels, 25 frames/s, where every frame is
*one interlaced field with its lines doubled* (rows ``2k`` and ``2k + 1``
both show line ``2k + parity`` of the full frame), 2–8 px markers, a
textured grey ground lit unevenly, white court lines, a bright ball with
dark dots, a sign board with lettering, and a 12-point calibration frame
(4 posts × 3 heights).

Geometry: world millimetres, Z up, the ground is Z = 0.  Each camera is a
:class:`~app.core.synthetic.cameras.SyntheticCamera` of 720 × 220 square
pixels (the full interlaced frame); the true image position of a point is
its ideal projection ``cam.project(xyz)``.  A field of parity 0 puts a
blob's centroid about +0.5 px lower (v) than the full frame would, parity 1
about −0.5 px: ``field_shift_v(parity)``.

Rendering: each frame is drawn at full-frame resolution (anti-aliased
shapes by 4 × 4 supersampled coverage, markers as shaded spheres), blurred
(optics), reduced to one field, given sensor noise per field line, and its
lines doubled.  Everything is deterministic for a seed.

Public entry points: :func:`field_cameras`, :func:`control_points`,
:func:`render_calibration_image`, :func:`render_take_frames` and
:func:`render_field_take` (writes a whole take folder: videos, calibration
images, control points, guesses, seeds, truth, take.json).

Offset convention (as everywhere in armcap): camera 1's frame ``N`` shows
the same instant as camera 2's frame ``N + offset``.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from app.core.synthetic.cameras import SyntheticCamera, look_at
from app.core.synthetic.render import RenderSettings, draw_sphere

WIDTH, HEIGHT = 720, 220
FPS = 25.0
SS = 4                                  # supersampling of the drawn shapes (per axis)

#: centre of the working volume (mm) both cameras look at
FIELD_CENTRE = np.array([750.0, 500.0, 560.0])
#: the calibration frame: 4 posts (x, y) mm, 3 marker heights (z) mm
POSTS_XY = np.array([[0.0, 0.0], [1500.0, 0.0], [1500.0, 1000.0], [0.0, 1000.0]])
HEIGHTS_Z = np.array([150.0, 600.0, 1050.0])
POST_RADIUS_MM = 22.0
POST_TOP_MM = 1150.0
CONTROL_RADIUS_MM = 15.0                # ~4-6 px across in these cameras
LEG_MARKER_RADIUS_MM = 11.0             # ~3-4 px across
BALL_RADIUS_MM = 110.0
GUESS_PX = 2.0                          # the operator's guesses: within +-2 px (uniform per axis)
SEED_CLICK_PX = 0.5
MJPEG_OPTIONS = {"qmin": "1", "qmax": "1"}     # doubled lines stay within ~1 grey level of each other
MARKER_NAMES = ("knee", "ankle")


@dataclass(frozen=True)
class FieldLook:
    """Grey levels (0..255) and blur/noise of the rendered footage."""
    ground: float = 100.0             # mean grey of the ground
    light: float = 30.0               # left-to-right brightening of the ground (uneven daylight)
    texture: float = 9.0              # standard deviation of the ground's texture
    line: float = 205.0               # court lines
    marker_peak: float = 250.0
    marker_rim: float = 150.0
    ball: float = 225.0
    ball_dots: float = 55.0
    sign: float = 230.0
    letters: float = 40.0
    post: float = 70.0
    speck: float = 165.0              # small bright specks (gravel, litter) on the ground
    specks: int = 60
    clothing: float = 62.0
    blur_sigma: float = 0.7
    noise_sigma: float = 3.0

    def to_dict(self) -> dict:
        return asdict(self)


# ----------------------------------------------------------------------------- geometry
def field_cameras(separation_deg: float = 45.0, distance_mm: float = 6000.0, f_px: float = 960.0,
                  elevation_deg: float = 9.0, centre=FIELD_CENTRE) -> list[SyntheticCamera]:
    """Two 720 × 220 cameras ``separation_deg`` apart about the −Y axis, each
    ``distance_mm`` from ``centre`` and looking at it."""
    cams = []
    for k, sgn in enumerate((-1, 1)):
        az = math.radians(-90.0 + sgn * separation_deg / 2)
        el = math.radians(elevation_deg)
        d = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
        pos = np.asarray(centre, float) + distance_mm * d
        cams.append(SyntheticCamera(f"camera {k + 1}", pos, look_at(pos, centre), f_px, WIDTH, HEIGHT))
    return cams


def control_points() -> tuple[list[str], np.ndarray]:
    """Names (``P<post><level>``, e.g. ``P1a`` the lowest on post 1) and (12, 3) mm."""
    names, xyz = [], []
    for i, (x, y) in enumerate(POSTS_XY):
        for j, z in enumerate(HEIGHTS_Z):
            names.append(f"P{i + 1}{'abc'[j]}")
            xyz.append([x, y, z])
    return names, np.array(xyz)


def field_shift_v(parity: int) -> float:
    """Mean v shift (px) of a blob's centroid in a line-doubled field of ``parity``."""
    return 0.5 if int(parity) % 2 == 0 else -0.5


def parity_sequence(n: int, pattern: str = "pairs", phase: int = 0) -> np.ndarray:
    """Field parity of frames ``0..n-1``: ``"pairs"`` 0,0,1,1,... (a 4-frame
    cycle), ``"alternate"`` 0,1,0,1,..., ``"even"`` / ``"odd"`` all 0 / all 1;
    ``phase`` shifts the pattern by that many frames."""
    i = np.arange(n) + int(phase)
    if pattern == "pairs":
        return (i // 2) % 2
    if pattern == "alternate":
        return i % 2
    if pattern in ("even", "odd"):
        return np.full(n, 0 if pattern == "even" else 1)
    raise ValueError(f"unknown field-parity pattern {pattern!r} (pairs, alternate, even, odd)")


# ----------------------------------------------------------------------------- drawing
def _ss_points(uv) -> np.ndarray:
    """Pixel (u, v) -> int32 points of the supersampled canvas (pixel centres at SS·u + (SS−1)/2)."""
    return np.round(np.asarray(uv, float) * SS + (SS - 1) / 2).astype(np.int32)


class _Coverage:
    """A supersampled drawing surface; :meth:`blend` composites it over a canvas."""

    def __init__(self, width=WIDTH, height=HEIGHT):
        self.m = np.zeros((height * SS, width * SS), np.uint8)
        self.w, self.h = width, height

    def poly(self, uv):
        cv2.fillPoly(self.m, [_ss_points(uv).reshape(-1, 1, 2)], 255, lineType=cv2.LINE_8)

    def line(self, a, b, width_px):
        p, q = _ss_points(a), _ss_points(b)
        cv2.line(self.m, tuple(int(x) for x in p), tuple(int(x) for x in q), 255,
                 thickness=max(int(round(width_px * SS)), 1), lineType=cv2.LINE_8)

    def disc(self, uv, r_px):
        c = _ss_points(uv)
        cv2.circle(self.m, (int(c[0]), int(c[1])), max(int(round(r_px * SS)), 1), 255, -1, lineType=cv2.LINE_8)

    def blend(self, canvas: np.ndarray, grey: float) -> None:
        cov = cv2.resize(self.m, (self.w, self.h), interpolation=cv2.INTER_AREA).astype(np.float32) / 255
        canvas *= 1.0 - cov
        canvas += np.float32(grey) * cov


def _ground(cam_index: int, seed: int, look: FieldLook) -> np.ndarray:
    """Static textured ground of one camera (float32 (H, W)): several scales of smooth noise plus light."""
    rng = np.random.default_rng([seed, 7, cam_index])
    tex = np.zeros((HEIGHT, WIDTH), np.float32)
    for sigma, weight in ((0.7, 0.55), (2.5, 0.6), (9.0, 0.8), (30.0, 0.7)):
        n = cv2.GaussianBlur(rng.standard_normal((HEIGHT, WIDTH)).astype(np.float32), (0, 0), sigma)
        tex += weight * n / max(float(n.std()), 1e-6)
    tex *= look.texture / max(float(tex.std()), 1e-6)
    x = np.linspace(-0.5, 0.5, WIDTH, dtype=np.float32)[None, :]
    y = np.linspace(-0.5, 0.5, HEIGHT, dtype=np.float32)[:, None]
    light = look.light * (x if cam_index == 0 else -x) + 0.3 * look.light * y
    return np.ascontiguousarray(look.ground + light + tex, dtype=np.float32)


def _ground_quad(cam: SyntheticCamera, x0, y0, x1, y1) -> np.ndarray:
    return cam.project(np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]]))


#: court lines on the ground, [x0, y0, x1, y1] mm rectangles (80 mm wide lines)
COURT_LINES = [(-2600.0, -1240.0, 4200.0, -1160.0), (2560.0, -2500.0, 2640.0, 3600.0),
               (-2600.0, 2960.0, 4200.0, 3040.0), (-1240.0, -2500.0, -1160.0, 3600.0)]
#: the sign board (vertical, facing the cameras): x0, x1, y, z0, z1 mm
SIGN = (4200.0, 5600.0, 3400.0, 250.0, 850.0)


def _static_scene(cam_index: int, cam: SyntheticCamera, seed: int, look: FieldLook) -> np.ndarray:
    """Ground, court lines and the sign (what does not move), float32 (H, W)."""
    canvas = _ground(cam_index, seed, look)
    lines = _Coverage()
    for x0, y0, x1, y1 in COURT_LINES:
        q = _ground_quad(cam, x0, y0, x1, y1)
        if np.all(cam.depth(np.array([[x0, y0, 0], [x1, y1, 0]])) > 0):
            lines.poly(q)
    lines.blend(canvas, look.line)
    sx0, sx1, sy, sz0, sz1 = SIGN
    board = _Coverage()
    board.poly(cam.project(np.array([[sx0, sy, sz0], [sx1, sy, sz0], [sx1, sy, sz1], [sx0, sy, sz1]])))
    board.blend(canvas, look.sign)
    letters = _Coverage()
    rng = np.random.default_rng([seed, 11])
    x = sx0 + 90.0
    while x < sx1 - 160.0:                    # a row of block letters, some with holes
        w = rng.uniform(70.0, 140.0)
        for z_lo, z_hi in ((sz0 + 120.0, sz0 + 180.0), (sz0 + 260.0, sz0 + 300.0), (sz0 + 380.0, sz0 + 480.0)):
            if rng.uniform() < 0.8:
                letters.poly(cam.project(np.array([[x, sy - 1, z_lo], [x + w, sy - 1, z_lo],
                                                   [x + w, sy - 1, z_hi], [x, sy - 1, z_hi]])))
        x += w + rng.uniform(40.0, 90.0)
    letters.blend(canvas, look.letters)
    # gravel and litter: small bright specks of marker size scattered on the ground
    specks = _Coverage()
    avoid = cam.project(control_points()[1])
    n = 0
    while n < look.specks:
        u, v = rng.uniform(0, WIDTH - 1), rng.uniform(0, HEIGHT - 1)
        if np.hypot(avoid[:, 0] - u, avoid[:, 1] - v).min() < 8.0:
            continue
        specks.disc((u, v), rng.uniform(0.5, 1.3))
        n += 1
    specks.blend(canvas, look.speck)
    return canvas


def _sphere_px(cam: SyntheticCamera, xyz, radius_mm) -> tuple[np.ndarray, np.ndarray]:
    P = np.asarray(xyz, float).reshape(-1, 3)
    return cam.project(P).reshape(-1, 2), cam.f_px * radius_mm / cam.depth(P).reshape(-1)


def _draw_ball(canvas, cam: SyntheticCamera, xyz, look: FieldLook, spin: float = 0.0) -> None:
    (uv,), (r,) = _sphere_px(cam, xyz, BALL_RADIUS_MM)
    draw_sphere(canvas, uv[0], uv[1], r, RenderSettings(peak=look.ball, rim=0.8 * look.ball, supersample=SS))
    dots = _Coverage()
    for k in range(9):                        # dark patches on the ball, turning with ``spin``
        a = spin + k * 2.399
        rho = 0.62 * math.sqrt((k + 0.5) / 9)
        dots.disc((uv[0] + r * rho * math.cos(a), uv[1] + r * rho * math.sin(a)), 0.17 * r)
    dots.blend(canvas, look.ball_dots)


def _draw_markers(canvas, cam: SyntheticCamera, xyz, radius_mm, look: FieldLook) -> None:
    uv, r = _sphere_px(cam, xyz, radius_mm)
    s = RenderSettings(peak=look.marker_peak, rim=look.marker_rim, supersample=SS)
    for i in np.argsort(-cam.depth(np.asarray(xyz, float).reshape(-1, 3)).reshape(-1), kind="stable"):
        draw_sphere(canvas, uv[i, 0], uv[i, 1], r[i], s)


def to_field(canvas: np.ndarray, parity: int, look: FieldLook, rng: np.random.Generator) -> np.ndarray:
    """Full-frame float canvas -> uint8 field of ``parity`` with doubled lines (blur, per-line noise)."""
    if look.blur_sigma > 0:
        canvas = cv2.GaussianBlur(canvas, (0, 0), look.blur_sigma, borderType=cv2.BORDER_REPLICATE)
    field = canvas[int(parity) % 2::2].copy()
    if look.noise_sigma > 0:
        field += rng.standard_normal(field.shape, dtype=np.float32) * np.float32(look.noise_sigma)
    return np.repeat(cv2.convertScaleAbs(field), 2, axis=0)


# ----------------------------------------------------------------------------- calibration
def as_built(seed: int = 0, sigma_mm: float = 2.0) -> np.ndarray:
    """(12, 3) mm: where the control markers really are - the nominal
    :func:`control_points` plus the frame's building error (Gaussian,
    ``sigma_mm`` per axis, fixed for a seed).  The control-point file
    carries the nominal values, as a measured frame's would."""
    xyz = control_points()[1]
    return xyz + np.random.default_rng([seed, 9]).normal(0.0, sigma_mm, xyz.shape) if sigma_mm > 0 else xyz


def render_calibration_image(cam_index: int, seed: int = 0, cams=None, parity: int = 0,
                             look: FieldLook | None = None, ball_xyz=(-300.0, 2300.0, BALL_RADIUS_MM),
                             control_xyz=None) -> np.ndarray:
    """(220, 720) uint8: camera ``cam_index`` (0/1) viewing the calibration frame on the court,
    its markers at ``control_xyz`` (12, 3) mm (default: the nominal :func:`control_points`)."""
    look = look or FieldLook()
    cams = cams or field_cameras()
    cam = cams[cam_index]
    canvas = _static_scene(cam_index, cam, seed, look)
    posts = _Coverage()
    for x, y in POSTS_XY:
        a, b = cam.project(np.array([[x, y, 0.0], [x, y, POST_TOP_MM]]))
        posts.line(a, b, 2 * cam.f_px * POST_RADIUS_MM / cam.depth(np.array([x, y, POST_TOP_MM / 2])))
    posts.blend(canvas, look.post)
    _draw_ball(canvas, cam, ball_xyz, look)
    _draw_markers(canvas, cam, control_points()[1] if control_xyz is None else control_xyz, CONTROL_RADIUS_MM, look)
    return to_field(canvas, parity, look, np.random.default_rng([seed, 3, cam_index]))


# ----------------------------------------------------------------------------- the take
def _smooth(t, keys):
    """Piecewise cosine-eased interpolation of (time, value) key pairs at times ``t``."""
    kt = np.array([k[0] for k in keys], float)
    kv = np.array([k[1] for k in keys], float)
    t = np.clip(np.asarray(t, float), kt[0], kt[-1])
    i = np.clip(np.searchsorted(kt, t, side="right") - 1, 0, len(kt) - 2)
    a = (t - kt[i]) / (kt[i + 1] - kt[i])
    a = 0.5 - 0.5 * np.cos(np.pi * a)
    return kv[i] + (kv[i + 1] - kv[i]) * a


KICK_S = 1.3          # time of ball contact in a "kick" take (s from the first instant)


def leg_motion(times_s, motion: str = "kick") -> dict:
    """3-D positions (mm) at ``times_s`` (T,): hip, knee, ankle, toe of the
    kicking leg, the standing leg's knee/ankle, the shoulder, the ball, and
    the markers (T, 2, 3) = knee and ankle markers (on the leg's outer side,
    towards the cameras).

    ``motion``: ``"kick"`` (run-up, back-swing, a fast forward swing hitting
    the ball at :data:`KICK_S`, follow-through), ``"periodic"`` (the leg
    swinging back and forth every 8 frames: no unique offset), ``"still"``.
    """
    t = np.asarray(times_s, float)
    y = 700.0
    if motion == "kick":
        hip_x = _smooth(t, [(0.0, -150.0), (0.9, 450.0), (KICK_S, 640.0), (2.0, 800.0), (3.5, 820.0)])
        thigh = _smooth(t, [(0.0, 0.0), (0.4, 15.0), (0.8, -10.0), (1.12, -32.0), (KICK_S, 25.0),
                            (1.55, 55.0), (2.1, 10.0), (2.6, 0.0), (3.5, 0.0)])
        knee = _smooth(t, [(0.0, 10.0), (0.4, 25.0), (0.8, 40.0), (1.12, 95.0), (KICK_S, 25.0),
                           (1.55, 5.0), (2.1, 20.0), (2.6, 8.0), (3.5, 8.0)])
    elif motion == "periodic":
        ph = 2 * np.pi * t * FPS / 8.0
        hip_x = np.full_like(t, 500.0)
        thigh = 20.0 * np.sin(ph)
        knee = 30.0 + 25.0 * np.sin(ph - 1.0)
    elif motion == "still":
        hip_x, thigh, knee = np.full_like(t, 500.0), np.zeros_like(t), np.full_like(t, 8.0)
    else:
        raise ValueError(f"unknown motion {motion!r} (kick, periodic, still)")
    hip = np.column_stack([hip_x, np.full_like(t, y), np.full_like(t, 900.0)])
    a1 = np.radians(thigh)
    a2 = np.radians(thigh - knee)
    knee_p = hip + 450.0 * np.column_stack([np.sin(a1), np.zeros_like(t), -np.cos(a1)])
    ankle_p = knee_p + 430.0 * np.column_stack([np.sin(a2), np.zeros_like(t), -np.cos(a2)])
    a3 = a2 + np.radians(90.0)
    toe_p = ankle_p + 200.0 * np.column_stack([np.sin(a3), np.zeros_like(t), -np.cos(a3)])
    stand_hip = hip + [0.0, 180.0, 0.0]
    stand_knee = stand_hip + [-30.0, 0.0, -450.0]
    stand_ankle = stand_hip + [-20.0, 0.0, -880.0]
    shoulder = hip + [-60.0, 90.0, 520.0]
    side = np.array([0.0, -70.0, 0.0])            # markers on the outer side of the leg
    markers = np.stack([knee_p + side, ankle_p + side], axis=1)
    ball0 = np.array([1180.0, 640.0, BALL_RADIUS_MM])
    if motion == "kick":
        dt = np.maximum(t - (KICK_S + 0.02), 0.0)
        ball = ball0 + np.column_stack([6000.0 * dt, -1200.0 * dt, 400.0 * dt - 4900.0 * dt * dt])
        ball[:, 2] = np.maximum(ball[:, 2], BALL_RADIUS_MM)
    else:
        ball = np.tile(ball0, (len(t), 1))
    return {"hip": hip, "knee": knee_p, "ankle": ankle_p, "toe": toe_p, "stand_hip": stand_hip,
            "stand_knee": stand_knee, "stand_ankle": stand_ankle, "shoulder": shoulder, "ball": ball,
            "markers": markers}


def render_take_frames(cam_index: int, times_s, parities, seed: int = 0, cams=None, motion: str = "kick",
                       look: FieldLook | None = None):
    """Yield the (220, 720) uint8 frames of one camera at ``times_s`` with field ``parities``."""
    look = look or FieldLook()
    cams = cams or field_cameras()
    cam = cams[cam_index]
    static = _static_scene(cam_index, cam, seed, look)
    body = leg_motion(times_s, motion)
    rng = np.random.default_rng([seed, 5, cam_index])
    for i in range(len(times_s)):
        canvas = static.copy()
        _draw_ball(canvas, cam, body["ball"][i], look, spin=float(body["ball"][i, 0]) / BALL_RADIUS_MM)
        person = _Coverage()
        d = lambda p: cam.depth(p[i])
        width = lambda mm, p: 2 * cam.f_px * mm / d(p)
        segs = [("stand_hip", "stand_knee", 75.0), ("stand_knee", "stand_ankle", 55.0),
                ("hip", "shoulder", 150.0), ("hip", "knee", 75.0), ("knee", "ankle", 55.0), ("ankle", "toe", 45.0)]
        for a, b, r in segs:
            pa, pb = body[a], body[b]
            person.line(cam.project(pa[i]), cam.project(pb[i]), width(r, pa))
        person.blend(canvas, look.clothing)
        _draw_markers(canvas, cam, body["markers"][i], LEG_MARKER_RADIUS_MM, look)
        yield to_field(canvas, int(parities[i]), look, rng)


def _write_csv(path, header, rows, comments=()):
    from app.core.files.tables import write_csv
    write_csv(path, header, rows, comments=list(comments))


def render_field_take(out_dir, seed: int = 0, offset: int = -4, n_frames=(64, 53), motion: str = "kick",
                      parity: str = "pairs", parity_phase=(0, 1), subframe: float = 0.0,
                      video_ext: str = ".avi", look: FieldLook | None = None, as_built_mm: float = 2.0) -> dict:
    """Render a whole two-camera take into ``out_dir``; return its take.json dict.

    ``offset``: camera 1's frame N shows the instant of camera 2's frame
    N + offset (−4: camera 2 started 4 frames later).  ``n_frames``: frames
    per camera (int: both).  ``parity`` / ``parity_phase``: field-parity
    pattern of each camera's frames (see :func:`parity_sequence`).
    ``subframe``: camera 2 additionally lags by this fraction of a frame.
    ``as_built_mm``: the calibration frame's building error (see
    :func:`as_built`; 0 = built exactly).  ``video_ext``: ``.avi`` (MJPEG at the finest quantiser: a doubled line
    pair stays within ~1 grey level) or ``.mp4`` (H.264, which blurs the
    pairs: a probe no longer sees them as doubled).

    Files: ``camera1<ext>``, ``camera2<ext>``, ``calib_camera1.png``,
    ``calib_camera2.png`` (field parity 0), ``control_points.csv``
    (name,X_mm,Y_mm,Z_mm), ``guess_camera1.csv`` / ``guess_camera2.csv``
    (name,u_px,v_px within ±2 px of the true image positions),
    ``seeds.csv`` (camera,frame,marker,u_px,v_px: both markers in each
    camera's first two paired frames, ≤ 0.5 px), ``truth.npz`` and
    ``take.json``.

    Truth (``truth.npz``): ``P1_mm``/``P2_mm`` (n, 2, 3) marker positions in
    each camera's frames, ``uv1_px``/``uv2_px`` (n, 2, 2) ideal projections,
    ``img_uv1_px``/``img_uv2_px`` the same plus the field shift (where a
    perfect detector finds the centre), ``parity1``/``parity2``, ``offset``,
    ``subframe``, ``fps``, ``L1``/``L2`` (the cameras' true DLT
    parameters), ``control_xyz_mm`` (nominal, as in control_points.csv),
    ``control_true_xyz_mm`` (as built), ``control_uv1_px``/``control_uv2_px``
    (ideal projections of the as-built markers), ``control_img_uv1_px``/``..2`` (plus the field
    shift of the calibration images), ``guess1_px``/``guess2_px``,
    ``kick_frame1`` (camera-1 frame of ball contact, −1 without a kick).
    """
    from app.core.files.atomic import atomic_write_bytes, atomic_write_text
    from app.core.synthetic.demo import write_npz
    from app.core.video.writer import write_video

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    look = look or FieldLook()
    cams = field_cameras()
    n1, n2 = (int(n_frames), int(n_frames)) if np.isscalar(n_frames) else (int(n_frames[0]), int(n_frames[1]))
    k = int(offset)
    s1, s2 = max(k, 0), max(-k, 0)               # first instant of each camera (camera-2 frame N + k = camera-1 N)
    t1 = (s1 + np.arange(n1)) / FPS
    t2 = (s2 + np.arange(n2) + float(subframe)) / FPS
    par = [parity_sequence(n1, parity, parity_phase[0]), parity_sequence(n2, parity, parity_phase[1])]
    rng = np.random.default_rng([seed, 1])

    names, cxyz = control_points()
    real_xyz = as_built(seed, as_built_mm)
    cal_files, guess_files, ctrl_uv, ctrl_img, guesses = [], [], [], [], []
    for c in range(2):
        img = render_calibration_image(c, seed, cams, parity=0, look=look, control_xyz=real_xyz)
        f = out / f"calib_camera{c + 1}.png"
        ok, buf = cv2.imencode(".png", img)
        atomic_write_bytes(f, buf.tobytes())
        uv = cams[c].project(real_xyz)
        img_uv = uv + [0.0, field_shift_v(0)]
        g = img_uv + rng.uniform(-GUESS_PX, GUESS_PX, uv.shape)
        _write_csv(out / f"guess_camera{c + 1}.csv", ["name", "u_px", "v_px"],
                   [[n, float(a), float(b)] for n, (a, b) in zip(names, g)],
                   [f"rough guesses of the control markers in {f.name} (within +-{GUESS_PX:g} px)"])
        cal_files.append(f.name)
        guess_files.append(f"guess_camera{c + 1}.csv")
        ctrl_uv.append(uv)
        ctrl_img.append(img_uv)
        guesses.append(g)
    _write_csv(out / "control_points.csv", ["name", "X_mm", "Y_mm", "Z_mm"],
               [[n, *map(float, p)] for n, p in zip(names, cxyz)],
               ["calibration frame: 4 posts x 3 heights, mm, Z up, ground Z = 0"])

    videos, P, uv, img_uv = [], [], [], []
    codec = "mjpeg" if video_ext == ".avi" else "h264"
    for c, (t, p) in enumerate(((t1, par[0]), (t2, par[1]))):
        body = leg_motion(t, motion)
        P.append(body["markers"])
        uv.append(cams[c].project(body["markers"]))
        img_uv.append(uv[c] + np.stack([np.zeros(len(t)), [field_shift_v(x) for x in p]], axis=1)[:, None, :])
        name = f"camera{c + 1}{video_ext}"
        write_video(out / name, render_take_frames(c, t, p, seed, cams, motion, look), FPS, codec,
                    options=MJPEG_OPTIONS if codec == "mjpeg" else None)
        videos.append(name)

    # seeds: both markers in the first two frames of camera 1 that camera 2 also has
    first = max(0, -k)
    seed_frames = [[first, first + 1], [first + k, first + k + 1]]
    rows = []
    for c in range(2):
        for f in seed_frames[c]:
            for m in range(2):
                a = rng.uniform(0, 2 * np.pi)
                rad = SEED_CLICK_PX * math.sqrt(rng.uniform())
                rows.append([c + 1, int(f), m + 1, float(img_uv[c][f, m, 0] + rad * math.cos(a)),
                             float(img_uv[c][f, m, 1] + rad * math.sin(a))])
    _write_csv(out / "seeds.csv", ["camera", "frame", "marker", "u_px", "v_px"], rows,
               ["operator's labels of markers 1 (knee) and 2 (ankle), within 0.5 px",
                "camera 1-based; frame = that camera's own 0-based frame number"])
    kick1 = int(round(KICK_S * FPS)) - s1 if motion == "kick" else -1
    write_npz(out / "truth.npz", {
        "P1_mm": P[0], "P2_mm": P[1], "uv1_px": uv[0], "uv2_px": uv[1],
        "img_uv1_px": img_uv[0], "img_uv2_px": img_uv[1], "parity1": par[0], "parity2": par[1],
        "offset": np.int64(k), "subframe": np.float64(subframe), "fps": np.float64(FPS),
        "L1": cams[0].L, "L2": cams[1].L, "control_xyz_mm": cxyz, "control_true_xyz_mm": real_xyz,
        "control_uv1_px": ctrl_uv[0], "control_uv2_px": ctrl_uv[1],
        "control_img_uv1_px": ctrl_img[0], "control_img_uv2_px": ctrl_img[1],
        "guess1_px": guesses[0], "guess2_px": guesses[1], "kick_frame1": np.int64(kick1)})
    take = {
        "schema_version": 1, "kind": "armcap.field-take", "seed": int(seed), "motion": motion,
        "fps": FPS, "size": [WIDTH, HEIGHT], "offset": k, "subframe": float(subframe),
        "offset_convention": "camera-1 frame N shows the same instant as camera-2 frame N + offset",
        "frames": [n1, n2], "videos": videos, "calibration_images": cal_files, "guesses": guess_files,
        "control_points": "control_points.csv", "seeds": "seeds.csv", "seed_frames": seed_frames,
        "truth": "truth.npz", "markers": len(MARKER_NAMES), "marker_names": list(MARKER_NAMES),
        "field_parity": {"pattern": parity, "phase": list(map(int, parity_phase)),
                         "note": "each frame is one field with its lines doubled; parity 0 = even lines"},
        "kick_frame1": kick1, "as_built_mm": float(as_built_mm),
        "cameras": [{"name": cam.name, "position_mm": cam.position.tolist(), "f_px": cam.f_px,
                     "L": cam.L.tolist()} for cam in cams],
        # leg markers: 6-14 px above threshold 120 in these fields, centres within ~0.2 px RMS
        "suggested_detection": {"threshold": 120, "min_area": 3, "max_area": 60, "min_roundness": 0.2,
                                "options": "--threshold 120 --min-area 3 --max-area 60 --min-roundness 0.2"},
        "look": look.to_dict(),
    }
    atomic_write_text(out / "take.json", json.dumps(take, indent=1) + "\n")
    return take
