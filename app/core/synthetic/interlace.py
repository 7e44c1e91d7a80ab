"""Interlaced field footage: a stand-in for old B&W video cameras.

An interlaced camera records two *fields* per frame, half a frame apart in
time: the top field (the even lines) and the bottom field (the odd lines,
half a line lower).  Footage exported "one field per frame" keeps a single
field of every frame and doubles its lines to make up the height, so rows
``2k`` and ``2k + 1`` are identical.  With ``mode="alternate"`` frame ``i``
keeps field ``i % 2`` of interlaced frame ``i``: even frames show the top
field at ``t = i / fps``, odd frames the bottom field at
``t = (i + 1/2) / fps``, so successive frames are alternately 3 and 1 field
periods apart and half a line apart in space.  That makes the image change
between successive frames alternate with the field parity - the artefact
that fools a naive motion-energy sync.

``mode="top"``: always the top field (lines doubled, no alternation);
``mode="woven"``: full interlaced frames, both fields woven (comb artefacts
on anything that moves); ``mode="progressive"``: plain frames.

The scene: a textured grey ground with white lines and a bright sign (all
static), a few small bright markers (2-8 px across) on a leg that kicks
(``motion="kick"``), swings periodically (``"periodic"``: no distinct event)
or stays still (``"still"``), and a dotted ball that the kick sends away.
Two cameras ~45 degrees apart; camera 2's frame ``n + offset`` shows the
instant of camera 1's frame ``n`` (armcap's offset convention).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from app.core.synthetic.cameras import SyntheticCamera, thesis_cameras

WIDTH, HEIGHT, FPS = 720, 220, 25.0
MODES = ("alternate", "top", "woven", "progressive")
MJPEG_OPTIONS = {"qmin": "3", "qmax": "3"}   # fixed quality (the default rate control starts sharp, then blurs)


def field_cameras(width: int = WIDTH, height: int = HEIGHT, separation_deg: float = 45.0) -> list[SyntheticCamera]:
    """Two cameras ``separation_deg`` apart, 5 m from a point 0.52 m above the ground,
    4.2 m of the scene across the image width."""
    return thesis_cameras(separation_deg=separation_deg, distance_mm=5000.0, field_mm=4200.0, width=width,
                          height=height, centre=np.array([0.0, 0.0, 520.0]), bisector_azimuth_deg=90.0,
                          elevation_deg=8.0)


# ----------------------------------------------------------------------------- motion
@dataclass
class FieldScene:
    """Where the markers are (mm) at any time (s)."""
    motion: str = "kick"
    kick_s: float = 1.0               # start of the kick
    period_s: float = 0.32            # periodic swing (8 frames at 25 frames/s)
    n_markers: int = 3                # hip, knee, ankle (2: knee, ankle)
    seed: int = 0
    _sway: np.ndarray = field(default=None, repr=False)

    def __post_init__(self):
        rng = np.random.default_rng(self.seed)
        self._sway = rng.uniform(0, 2 * math.pi, 6)

    def swing(self, t: np.ndarray) -> np.ndarray:
        """Leg angle (rad, from vertical, + forward) at times ``t``."""
        t = np.asarray(t, float)
        a = 0.03 * np.sin(2 * math.pi * 0.7 * t + self._sway[0])           # slight sway at rest
        if self.motion == "kick":
            x = (t - self.kick_s) / 0.24                                    # back-swing + kick in 0.24 s
            back = -0.5 * np.sin(np.pi * np.clip(x / 0.5, 0, 1)) * (x < 0.5)
            fwd = np.where((x >= 0.5) & (x <= 1.0), 1.1 * np.sin(np.pi * (x - 0.5)), 0.0)
            settle = np.exp(-(x - 1.0) * 1.5) * np.cos(np.pi * 0.5 * np.clip(x - 1.0, 0, 1))
            follow = np.where(x > 1.0, 1.1 * settle, 0.0)
            a = a + np.where(x >= 0, back + fwd + follow, 0.0)
        elif self.motion == "periodic":
            a = a + 0.45 * np.sin(2 * math.pi * t / self.period_s)
        return a

    def points(self, t) -> np.ndarray:
        """(T, M, 3) mm: the leg markers (hip, knee, ankle or knee, ankle) and the ball last."""
        t = np.atleast_1d(np.asarray(t, float))
        a = self.swing(t)
        knee_bend = 0.25 + 0.35 * np.clip(-a, 0, None)
        hip = np.stack([np.zeros_like(t), np.zeros_like(t), np.full_like(t, 900.0)], -1)
        thigh, shank = 450.0, 430.0
        knee = hip + np.stack([np.zeros_like(t), thigh * np.sin(a), -thigh * np.cos(a)], -1)
        b = a - knee_bend
        ankle = knee + np.stack([np.zeros_like(t), shank * np.sin(b), -shank * np.cos(b)], -1)
        legs = [hip, knee, ankle][-self.n_markers:] if self.n_markers <= 3 else [hip, knee, ankle]
        # the ball: still until the foot reaches it, then rolling sideways, stopping within a second
        contact = self.kick_s + 0.20 if self.motion == "kick" else math.inf
        d = 700.0 * (1.0 - np.exp(-5.0 * np.clip(t - contact, 0, None)))    # 3.5 m/s, stopping within ~1 s
        ball = np.stack([60.0 + d, np.full_like(t, 250.0), np.full_like(t, 110.0)], -1)
        return np.stack([*legs, ball], axis=1)


# ----------------------------------------------------------------------------- rendering
def _ground(cam: SyntheticCamera, seed: int) -> np.ndarray:
    """Static float32 background: textured grey ground, white court lines, a bright sign."""
    rng = np.random.default_rng(seed)
    H, W = cam.height, cam.width
    tex = rng.normal(0, 1, (H, W)).astype(np.float32)
    tex = cv2.GaussianBlur(tex, (0, 0), 1.2)
    tex = 95.0 + 14.0 * tex / max(float(tex.std()), 1e-6)
    img = tex + np.linspace(-10, 10, H, dtype=np.float32)[:, None]
    # court lines on the ground (z = 0), projected; a sign on a post
    for y in (-1500.0, 800.0, 2500.0):
        xs = np.linspace(-6000, 6000, 400)
        uv = cam.project(np.stack([xs, np.full_like(xs, y), np.zeros_like(xs)], -1))
        pts = np.round(uv * 8).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(img, [pts], False, 205.0, thickness=2, lineType=cv2.LINE_AA, shift=3)
    for x in (-1200.0, 1400.0):
        ys = np.linspace(-4000, 6000, 400)
        uv = cam.project(np.stack([np.full_like(ys, x), ys, np.zeros_like(ys)], -1))
        pts = np.round(uv * 8).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(img, [pts], False, 200.0, thickness=2, lineType=cv2.LINE_AA, shift=3)
    sign = cam.project(np.array([[-1500.0, 2000.0, 300.0], [-700.0, 2000.0, 700.0]]))
    (u0, v0), (u1, v1) = sign
    cv2.rectangle(img, (int(min(u0, u1)), int(min(v0, v1))), (int(max(u0, u1)), int(max(v0, v1))), 180.0, -1)
    return img


def _disc(canvas: np.ndarray, u: float, v: float, r: float, level: float, dotted: bool = False) -> None:
    """Anti-aliased disc (4 x 4 samples per pixel) of grey ``level`` over ``canvas`` (in place)."""
    H, W = canvas.shape
    if not (np.isfinite(u) and np.isfinite(v)) or r <= 0:
        return
    x0, x1 = max(int(u - r - 2), 0), min(int(u + r + 3), W)
    y0, y1 = max(int(v - r - 2), 0), min(int(v + r + 3), H)
    if x0 >= x1 or y0 >= y1:
        return
    sub = (np.arange(4) + 0.5) / 4 - 0.5
    xs = (np.arange(x0, x1)[:, None] + sub).ravel() - u
    ys = (np.arange(y0, y1)[:, None] + sub).ravel() - v
    rho2 = (ys[:, None] ** 2 + xs[None, :] ** 2) / (r * r)
    inside = (rho2 < 1.0).astype(np.float32)
    val = np.full_like(inside, level)
    if dotted:      # dark dots on the ball
        val = np.where((np.sin(xs * 2.2)[None, :] * np.sin(ys * 2.2)[:, None]) > 0.55, 70.0, level).astype(np.float32)
    h, w = y1 - y0, x1 - x0
    cov = cv2.resize(inside, (w, h), interpolation=cv2.INTER_AREA)
    col = cv2.resize(inside * val, (w, h), interpolation=cv2.INTER_AREA)
    patch = canvas[y0:y1, x0:x1]
    patch *= 1.0 - cov
    patch += col


def render_scene(cam: SyntheticCamera, ground: np.ndarray, points: np.ndarray, radii_px, rng,
                 noise: float = 3.0) -> np.ndarray:
    """One full (progressive) float32 image of the markers ``points`` (M, 3) at that instant."""
    img = ground.copy()
    uv = cam.project(points)
    M = len(points)
    for m in range(M):
        ball = m == M - 1
        _disc(img, uv[m, 0], uv[m, 1], radii_px[m], 150.0 if ball else 240.0, dotted=ball)
    if noise > 0:
        img += rng.normal(0, noise, img.shape).astype(np.float32)
    return img


def _field(img: np.ndarray, parity: int) -> np.ndarray:
    """Field ``parity`` (0 = top = even lines) of ``img`` with its lines doubled."""
    rows = img[parity::2]
    return np.repeat(rows, 2, axis=0)[: img.shape[0]]


@dataclass
class FieldTake:
    """What was rendered: per camera the frame times (s) and the true marker pixels
    (F, M, 2) at those times (the projection of each 3-D centre, in full-height
    image pixels), the 3-D points (F, M, 3) and the truth offset (in frames; a half frame is
    an odd number of fields); ``scene`` gives the points at any instant (``scene.points(t)``)."""
    offset: float
    fps: float
    mode: str
    cameras: list
    times: list
    uv: list
    xyz: list
    paths: list = field(default_factory=list)
    scene: object = None


def frame_times(n: int, fps: float, mode: str, start_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(times of each frame's field, its field parity) for ``n`` frames starting at ``start_s``."""
    i = np.arange(n)
    if mode == "alternate":
        par = i % 2
    else:
        par = np.zeros(n, int)
    return start_s + (i + 0.5 * par) / fps, par


def render_field_frames(cam: SyntheticCamera, scene: FieldScene, n: int, fps: float = FPS, mode: str = "alternate",
                        start_s: float = 0.0, seed: int = 0, noise: float = 3.0, marker_radius_mm: float = 14.0,
                        ball_radius_mm: float = 110.0):
    """``(frames list of uint8 (H, W), times, true uv (n, M, 2), xyz (n, M, 3))`` of one camera."""
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}")
    rng = np.random.default_rng(seed)
    ground = _ground(cam, seed=1000 + seed)
    times, par = frame_times(n, fps, mode, start_s)
    frames, uvs, xyzs = [], [], []
    for t, p in zip(times, par):
        P = scene.points(t)[0]
        radii = cam.f_px * np.r_[np.full(len(P) - 1, marker_radius_mm), ball_radius_mm] / cam.depth(P)
        if mode == "woven":                       # top field at t, bottom field half a frame later
            img = render_scene(cam, ground, P, radii, rng, noise)
            P2 = scene.points(t + 0.5 / fps)[0]
            img2 = render_scene(cam, ground, P2, radii, rng, noise)
            img[1::2] = img2[1::2]
        else:
            img = render_scene(cam, ground, P, radii, rng, noise)
            if mode != "progressive":
                img = _field(img, int(p))
        frames.append(np.clip(np.rint(img), 0, 255).astype(np.uint8))
        uvs.append(cam.project(P))
        xyzs.append(P)
    return frames, times, np.array(uvs), np.array(xyzs)


def render_field_take(out_dir=None, offset: float = -4, n_frames=(64, 53), fps: float = FPS, mode: str = "alternate",
                      motion: str = "kick", codec: str = "mjpeg", seed: int = 0, n_markers: int = 3,
                      kick_s: float | None = None, cameras=None) -> FieldTake:
    """Render a two-camera take; with ``out_dir`` write ``cam1``/``cam2`` videos there
    (``.avi`` for mjpeg, ``.mp4`` for h264) and list them in ``paths``.

    Camera 2's frame ``n + offset`` shows camera 1's frame ``n``'s instant
    (each camera keeps its own field parity, so with an odd offset the paired
    fields are half a frame apart).  ``offset`` may be a half frame (``-3.5``: camera 2 starts
    7 fields late; with ``mode="woven"`` camera 1's top field then meets camera 2's bottom field).
    """
    from pathlib import Path

    from app.core.video.writer import write_video
    cams = cameras or field_cameras()
    n1, n2 = n_frames
    if kick_s is None:
        kick_s = 0.45 * n1 / fps
    scene = FieldScene(motion=motion, kick_s=kick_s, n_markers=n_markers, seed=seed)
    take = FieldTake(offset=offset, fps=fps, mode=mode, cameras=cams, times=[], uv=[], xyz=[], scene=scene)
    for c, (cam, n, start) in enumerate(zip(cams, (n1, n2), (0.0, -offset / fps))):
        frames, times, uv, xyz = render_field_frames(cam, scene, n, fps, mode, start_s=start, seed=seed + 17 * c)
        take.times.append(times)
        take.uv.append(uv)
        take.xyz.append(xyz)
        if out_dir is not None:
            ext = ".avi" if codec == "mjpeg" else ".mp4"
            path = Path(out_dir) / f"cam{c + 1}{ext}"
            write_video(path, frames, fps, codec, options=MJPEG_OPTIONS if codec == "mjpeg" else None)
            take.paths.append(path)
        else:
            take.paths.append(frames)
    return take
