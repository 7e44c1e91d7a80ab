"""Render what the thesis's black-and-white cameras would record.

Grey ``(H, W)`` uint8 frames: a dark background with a slight gradient,
markers as shaded spheres (bright centre, darker rim, like a lit
table-tennis ball), a slight Gaussian blur, sensor noise, optional
whole-image shifts (the frame grabber's, SPEC §4 step 7) and markers left
out (occluded).

Geometry: a sphere of radius ``R`` mm at depth ``d`` mm from the camera is
drawn as a disc of radius ``f·R/d`` pixels centred exactly on the
projection of its 3-D centre, symmetric about it (pixel centres at integer
``(u, v)``, ``u`` = column, ``v`` = row, top-left pixel centre ``(0, 0)``),
so an unbiased centroid of the blob is the projection.  The disc is
anti-aliased by ``supersample``² samples per pixel.  Spheres are drawn far to
near, so a nearer one hides a farther one where they overlap.

Speed: the spheres are drawn and blurred in small patches; the noise is a
crop at a random offset of a fixed noise pool, so a 640 × 480 frame with a
dozen markers renders in about a millisecond or two.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import cv2
import numpy as np

from app.core.detect.blobs import merge_rects  # one rectangle-union routine for detector and renderer
from app.core.synthetic.cameras import SyntheticCamera

#: Radius (mm) of a body marker and of a calibration-frame (control) marker.
MARKER_RADIUS_MM = 12.0
CONTROL_RADIUS_MM = 20.0
_POOL_PAD = 96          # noise pool is (H + pad, W + pad)


@dataclass(frozen=True)
class RenderSettings:
    """Look of a rendered frame (grey levels 0..255, pixels)."""
    background_lo: float = 15.0     # darkest corner of the background gradient
    background_hi: float = 25.0     # brightest corner
    peak: float = 235.0             # grey level at a sphere's centre
    rim: float = 60.0               # grey level at its rim (falls off as sqrt(1 - rho²) between)
    blur_sigma: float = 0.6         # Gaussian blur of the optics, px (0 = none)
    noise_sigma: float = 2.0        # sensor noise, grey levels (0 = none)
    supersample: int = 4            # anti-aliasing samples per pixel and axis

    def to_dict(self) -> dict:
        return asdict(self)


_BACKGROUNDS: dict = {}
_POOLS: dict = {}


def _background(width: int, height: int, s: RenderSettings, variant: int = 0) -> np.ndarray:
    """Smooth float32 background: a diagonal gradient plus a faint vignette."""
    key = (width, height, s.background_lo, s.background_hi, variant)
    bg = _BACKGROUNDS.get(key)
    if bg is None:
        x = np.linspace(0.0, 1.0, width, dtype=np.float32)[None, :]
        y = np.linspace(0.0, 1.0, height, dtype=np.float32)[:, None]
        a = 0.65 if variant % 2 == 0 else 0.35          # direction of the gradient differs per camera
        g = a * (x if variant % 2 == 0 else 1 - x) + (1 - a) * y
        vig = 1.0 - 0.15 * ((x - 0.5) ** 2 + (y - 0.5) ** 2) * 2
        bg = (s.background_lo + (s.background_hi - s.background_lo) * g) * vig
        bg = np.ascontiguousarray(bg, dtype=np.float32)
        bg.flags.writeable = False
        if len(_BACKGROUNDS) > 16:
            _BACKGROUNDS.clear()
        _BACKGROUNDS[key] = bg
    return bg


def _noise_pool(width: int, height: int) -> np.ndarray:
    """A fixed (H + pad, W + pad) float32 pool of unit Gaussian noise (same for every run)."""
    key = (width, height)
    pool = _POOLS.get(key)
    if pool is None:
        pool = np.random.default_rng(0x5EED).standard_normal((height + _POOL_PAD, width + _POOL_PAD),
                                                             dtype=np.float32)
        pool.flags.writeable = False
        if len(_POOLS) > 4:
            _POOLS.clear()
        _POOLS[key] = pool
    return pool


def sphere_radius_px(cam: SyntheticCamera, points_mm, radii_mm) -> np.ndarray:
    """Image radius (px) of spheres of ``radii_mm`` at ``points_mm`` (N, 3): f·R/depth."""
    d = cam.depth(np.asarray(points_mm, float).reshape(-1, 3))
    r = np.broadcast_to(np.asarray(radii_mm, float), d.shape)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(d > 0, cam.f_px * r / d, np.nan)


def draw_sphere(canvas: np.ndarray, u0: float, v0: float, r: float, s: RenderSettings):
    """Composite one shaded disc over ``canvas`` (float32, in place); return its patch rect or None."""
    H, W = canvas.shape
    if not (np.isfinite(u0) and np.isfinite(v0) and np.isfinite(r)) or r <= 0.3:
        return None
    x0, x1 = max(int(math.floor(u0 - r - 1)), 0), min(int(math.ceil(u0 + r + 1)) + 1, W)
    y0, y1 = max(int(math.floor(v0 - r - 1)), 0), min(int(math.ceil(v0 + r + 1)) + 1, H)
    if x0 >= x1 or y0 >= y1:
        return None
    n = s.supersample
    sub = (np.arange(n, dtype=np.float32) + 0.5) / n - 0.5            # symmetric about the pixel centre
    xs = ((np.arange(x0, x1, dtype=np.float32)[:, None] + sub[None, :]).ravel() - np.float32(u0)) / np.float32(r)
    ys = ((np.arange(y0, y1, dtype=np.float32)[:, None] + sub[None, :]).ravel() - np.float32(v0)) / np.float32(r)
    rho2 = ys[:, None] ** 2 + xs[None, :] ** 2
    inside = (rho2 < 1.0).astype(np.float32)
    shade = inside * (np.float32(s.rim) + np.float32(s.peak - s.rim) * np.sqrt(np.maximum(1.0 - rho2, 0.0)))
    h, w = y1 - y0, x1 - x0
    if n > 1:   # block means (INTER_AREA with an integer factor averages n x n blocks exactly)
        cov = cv2.resize(inside, (w, h), interpolation=cv2.INTER_AREA)
        val = cv2.resize(shade, (w, h), interpolation=cv2.INTER_AREA)
    else:
        cov, val = inside, shade
    patch = canvas[y0:y1, x0:x1]
    patch *= 1.0 - cov
    patch += val
    return [x0, y0, x1, y1]


def _blur_patches(canvas: np.ndarray, rects, sigma: float) -> None:
    """Gaussian blur of the union of ``rects`` (grown by 3σ), in place; the background is smooth anyway."""
    if sigma <= 0 or not rects:
        return
    H, W = canvas.shape
    g = int(math.ceil(3 * sigma)) + 1
    grown = [[max(x0 - g, 0), max(y0 - g, 0), min(x1 + g, W), min(y1 + g, H)] for x0, y0, x1, y1 in rects]
    src = canvas.copy() if len(grown) > 1 else canvas
    for x0, y0, x1, y1 in merge_rects(grown):
        # blur a crop with g extra pixels of context, write back the inner part
        cx0, cy0, cx1, cy1 = max(x0 - g, 0), max(y0 - g, 0), min(x1 + g, W), min(y1 + g, H)
        blurred = cv2.GaussianBlur(src[cy0:cy1, cx0:cx1], (0, 0), sigma, borderType=cv2.BORDER_REPLICATE)
        canvas[y0:y1, x0:x1] = blurred[y0 - cy0:y1 - cy0, x0 - cx0:x1 - cx0]


def _finish(canvas: np.ndarray, s: RenderSettings, rng: np.random.Generator | None) -> np.ndarray:
    H, W = canvas.shape
    if s.noise_sigma > 0:
        rng = rng if rng is not None else np.random.default_rng(0)
        pool = _noise_pool(W, H)
        oy, ox = (int(x) for x in rng.integers(0, _POOL_PAD + 1, size=2))
        noise = pool[oy:oy + H, ox:ox + W]
        canvas = cv2.scaleAdd(noise, float(s.noise_sigma), canvas)
    return cv2.convertScaleAbs(canvas)      # rounds and saturates to 0..255


class Renderer:
    """Frames of one camera; keeps the background and settings between frames.

    ``reference_xyz``: the reference marker's 3-D position (mm), fixed at the
    table edge; drawn in every frame (radius ``reference_radius_mm``) and
    shifted with the image.
    """

    def __init__(self, cam: SyntheticCamera, settings: RenderSettings | None = None, reference_xyz=None,
                 reference_radius_mm: float = MARKER_RADIUS_MM, variant: int = 0):
        self.cam = cam
        self.settings = settings or RenderSettings()
        self.variant = int(variant)
        self.reference_xyz = None if reference_xyz is None else np.asarray(reference_xyz, float).reshape(3)
        self.reference_radius_mm = float(reference_radius_mm)

    @property
    def reference_uv(self) -> tuple[float, float] | None:
        """Unshifted image position of the reference marker (px), or None."""
        if self.reference_xyz is None:
            return None
        u, v = self.cam.project(self.reference_xyz)
        return (float(u), float(v))

    def spheres(self, points_mm, radii_mm, visible=None):
        """(uv (N, 2), r_px (N,), depth (N,)) of the drawn spheres, reference marker last."""
        P = np.asarray(points_mm, float).reshape(-1, 3)
        R = np.broadcast_to(np.asarray(radii_mm, float), (len(P),)).copy()
        vis = np.ones(len(P), bool) if visible is None else np.asarray(visible, bool).reshape(len(P))
        P, R = P[vis], R[vis]
        if self.reference_xyz is not None:
            P = np.vstack([P, self.reference_xyz])
            R = np.append(R, self.reference_radius_mm)
        uv = self.cam.project(P).reshape(-1, 2)
        return uv, sphere_radius_px(self.cam, P, R), self.cam.depth(P).reshape(-1)

    def render(self, points_mm, radii_mm=MARKER_RADIUS_MM, visible=None, shift_px=(0.0, 0.0),
               rng: np.random.Generator | None = None, extra_uv_r=None, underlay=None) -> np.ndarray:
        """One (H, W) uint8 frame of spheres at ``points_mm`` (N, 3).

        ``radii_mm``: scalar or (N,); ``visible`` (N,) bool, False = not drawn
        (occluded); ``shift_px`` (du, dv): the whole image is shifted by it
        (content at ``(u, v)`` appears at ``(u + du, v + dv)``); ``rng``
        drives the noise (deterministic for a seeded generator).
        ``underlay``: optional ``f(canvas)`` that draws into the float32
        background (in place) before the spheres, e.g. the body and room of
        :class:`Clutter` (the spheres are drawn over it; it is not shifted).
        """
        s = self.settings
        cam = self.cam
        canvas = _background(cam.width, cam.height, s, self.variant).copy()
        if underlay is not None:
            underlay(canvas)
        uv, r, depth = self.spheres(points_mm, radii_mm, visible)
        uv = uv + np.asarray(shift_px, float).reshape(1, 2)
        order = np.argsort(-depth, kind="stable")          # far to near
        rects = []
        for i in order:
            if depth[i] > 0:
                rect = draw_sphere(canvas, uv[i, 0], uv[i, 1], r[i], s)
                if rect is not None:
                    rects.append(rect)
        _blur_patches(canvas, rects, s.blur_sigma)
        return _finish(canvas, s, rng)


@dataclass(frozen=True)
class ClutterSettings:
    """Look of a cluttered scene (grey levels): a textured arm and trunk under
    the markers, a bright window, a table with a lit edge.  The body and table
    stay below a sensible threshold; the window is far above it but much
    bigger than a marker."""
    body_grey: float = 95.0         # mean grey of skin/clothes
    texture_grey: float = 12.0      # amplitude of the body's texture
    texture_px: float = 6.0         # grain of the texture (smoothing sigma, px)
    upper_arm_mm: float = 45.0      # radii of the drawn segments, mm
    forearm_mm: float = 36.0
    hand_mm: float = 30.0
    trunk_depth_mm: float = 220.0   # front-to-back thickness of the drawn torso
    window_grey: float = 228.0      # the bright window's grey (a gentle gradient across it)
    window_rect: tuple | None = None    # (x0, y0, x1, y1) px; None: no window
    table_grey: float = 50.0
    edge_grey: float = 112.0
    edge_px: int = 2
    table_mm: tuple | None = ((-400.0, 250.0), (1200.0, 1300.0))   # table top Z = 0: (X0, Y0), (X1, Y1); None: none

    def to_dict(self) -> dict:
        return asdict(self)


class Clutter:
    """Static room (window, table) and a per-frame textured body for one camera.

    ``underlay(markers_mm, m_ratio)`` returns the function for
    :meth:`Renderer.render`'s ``underlay``: it paints the room and then the
    trunk (markers 1-3 and a torso below them), upper arm (3-4), forearm
    (4-wrist) and hand (wrist-7) as thick anti-aliased segments of the
    texture, so every marker is drawn over the body.
    """

    def __init__(self, cam: SyntheticCamera, settings: ClutterSettings | None = None,
                 render_settings: RenderSettings | None = None, variant: int = 0, seed: int = 0):
        self.cam = cam
        self.settings = settings or ClutterSettings()
        rs = render_settings or RenderSettings()
        W, H = cam.width, cam.height
        cs = self.settings
        room = _background(W, H, rs, variant).copy()
        if cs.table_mm is not None:
            (x0, y0), (x1, y1) = cs.table_mm
            corners = np.array([[x0, y0, 0.0], [x1, y0, 0.0], [x1, y1, 0.0], [x0, y1, 0.0]])
            if np.all(cam.depth(corners) > 0):
                uv = cam.project(corners)
                pts = np.round(uv * 16).astype(np.int32).reshape(-1, 1, 2)
                cv2.fillPoly(room, [pts], float(cs.table_grey), lineType=cv2.LINE_8, shift=4)
                edge = np.round(uv[:2] * 16).astype(np.int32)
                cv2.line(room, tuple(int(x) for x in edge[0]), tuple(int(x) for x in edge[1]), float(cs.edge_grey),
                         thickness=int(cs.edge_px), lineType=cv2.LINE_8, shift=4)
        if cs.window_rect is not None:
            wx0, wy0, wx1, wy1 = (int(round(x)) for x in cs.window_rect)
            wx0, wy0, wx1, wy1 = max(wx0, 0), max(wy0, 0), min(wx1, W), min(wy1, H)
            if wx1 > wx0 and wy1 > wy0:
                g = np.linspace(-1.0, 1.0, wx1 - wx0, dtype=np.float32)[None, :]
                room[wy0:wy1, wx0:wx1] = np.float32(cs.window_grey) + np.float32(8.0) * g
        if rs.blur_sigma > 0:
            room = cv2.GaussianBlur(room, (0, 0), rs.blur_sigma, borderType=cv2.BORDER_REPLICATE)
        self.room = room
        tex = np.random.default_rng(seed).standard_normal((H, W)).astype(np.float32)
        tex = cv2.GaussianBlur(tex, (0, 0), cs.texture_px, borderType=cv2.BORDER_REFLECT)
        tex *= np.float32(cs.texture_grey / max(float(tex.std()), 1e-6))
        self.body = np.clip(tex + np.float32(cs.body_grey), 0.0, 255.0)

    def _body_mask(self, P: np.ndarray, m_ratio: float) -> np.ndarray:
        cam, cs = self.cam, self.settings
        mask = np.zeros((cam.height, cam.width), np.uint8)
        P = np.asarray(P, float).reshape(7, 3)
        M = (1.0 - m_ratio) * P[4] + m_ratio * P[5]
        down = np.array([0.0, 0.0, -1.0])
        flat = np.array([P[0] + 60 * -down, P[2] + 40 * -down, P[2] + 420 * down, P[1] + 380 * down])
        depth_axis = np.array([0.0, 1.0, 0.0])          # the trunk's front-back thickness (the subject faces +Y)
        torso = np.vstack([flat + cs.trunk_depth_mm * 0.5 * depth_axis, flat - cs.trunk_depth_mm * 0.5 * depth_axis])
        if np.any(cam.depth(np.vstack([torso, P, M[None]])) <= 0):
            return mask
        uv = cam.project(torso)
        hull = cv2.convexHull(np.round(uv * 16).astype(np.int32).reshape(-1, 1, 2))
        cv2.fillConvexPoly(mask, hull, 255, lineType=cv2.LINE_AA, shift=4)
        for a, b, r_mm in ((P[2], P[3], cs.upper_arm_mm), (P[3], M, cs.forearm_mm), (M, P[6], cs.hand_mm)):
            ends = cam.project(np.array([a, b]))
            r = float(np.mean(sphere_radius_px(cam, np.array([a, b]), r_mm)))
            p, q = (tuple(int(x) for x in np.round(e * 16)) for e in ends)
            cv2.line(mask, p, q, 255, thickness=max(int(round(2 * r)), 1), lineType=cv2.LINE_AA, shift=4)
        return mask

    def underlay(self, markers_mm, m_ratio: float = 1.0 / 3.0):
        def draw(canvas: np.ndarray) -> None:
            canvas[:] = self.room
            a = self._body_mask(markers_mm, m_ratio)
            x0, y0, w_, h_ = cv2.boundingRect(a)
            if w_ > 0 and h_ > 0:
                y1, x1 = y0 + h_, x0 + w_
                w = a[y0:y1, x0:x1].astype(np.float32) * np.float32(1.0 / 255.0)
                sub = canvas[y0:y1, x0:x1]
                sub += w * (self.body[y0:y1, x0:x1] - sub)
        return draw


def render_frame(cam: SyntheticCamera, points_mm, radii_mm=MARKER_RADIUS_MM, visible=None,
                 shift_px=(0.0, 0.0), rng: np.random.Generator | None = None,
                 settings: RenderSettings | None = None, reference_xyz=None,
                 reference_radius_mm: float = MARKER_RADIUS_MM) -> np.ndarray:
    """One grey (H, W) uint8 frame of ``cam`` showing spheres at ``points_mm`` (N, 3) mm.

    See :meth:`Renderer.render`; ``reference_xyz`` adds the camera's
    reference marker.
    """
    return Renderer(cam, settings, reference_xyz, reference_radius_mm).render(
        points_mm, radii_mm, visible, shift_px, rng)


def box_edges(corners_xyz) -> list[tuple[int, int]]:
    """Index pairs of the 12 edges of a box given by its 8 corners (any order):
    the pairs that differ along exactly one principal direction."""
    c = np.asarray(corners_xyz, float).reshape(-1, 3)
    if len(c) != 8:
        return []
    ctr = c - c.mean(axis=0)
    _, _, vt = np.linalg.svd(ctr)
    sgn = np.sign(ctr @ vt.T)                                   # corner's side along each axis
    return [(i, j) for i in range(8) for j in range(i + 1, 8) if int((sgn[i] != sgn[j]).sum()) == 1]


def render_calibration_image(cam: SyntheticCamera, control_xyz, radius_mm: float = CONTROL_RADIUS_MM,
                             reference_xyz=None, reference_radius_mm: float = MARKER_RADIUS_MM,
                             shift_px=(0.0, 0.0), rng: np.random.Generator | None = None,
                             settings: RenderSettings | None = None, rods: bool = True,
                             rod_grey: float = 45.0) -> np.ndarray:
    """The calibration frame seen by ``cam``: control markers (bigger spheres)
    at ``control_xyz`` (N, 3) mm, the reference marker, and (``rods``) the
    frame's dim rods joining the corners of a box-shaped frame (well below any
    sensible threshold, drawn behind the markers)."""
    s = settings or RenderSettings()
    ctrl = np.asarray(control_xyz, float).reshape(-1, 3)
    canvas = _background(cam.width, cam.height, s, 0).copy()
    du, dv = (float(x) for x in shift_px)
    if rods:
        uv = cam.project(ctrl) + (du, dv)
        for i, j in box_edges(ctrl):
            # fixed-point (shift=4) coordinates keep the sub-pixel positions of the ends
            p = tuple(int(round(x * 16)) for x in uv[i])
            q = tuple(int(round(x * 16)) for x in uv[j])
            cv2.line(canvas, p, q, float(rod_grey), thickness=3, lineType=cv2.LINE_8, shift=4)
    ren = Renderer(cam, s, reference_xyz, reference_radius_mm)
    uvs, r, depth = ren.spheres(ctrl, radius_mm)
    uvs = uvs + (du, dv)
    for i in np.argsort(-depth, kind="stable"):
        if depth[i] > 0:
            draw_sphere(canvas, uvs[i, 0], uvs[i, 1], r[i], s)
    if s.blur_sigma > 0:
        canvas = cv2.GaussianBlur(canvas, (0, 0), s.blur_sigma, borderType=cv2.BORDER_REPLICATE)
    return _finish(canvas, s, rng)
