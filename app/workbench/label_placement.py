"""Where each marker's label goes in a video view (no Qt).

Labels ("5  0.02 px") are boxes of fixed screen size beside markers drawn in
image pixels.  :func:`place_labels` puts every label at one of the candidate
positions around its marker — the eight compass points just off the marker's
ring, then the same directions two and three times farther (those get a
leader line back to the marker) — choosing for each the first position that
overlaps no other label, no marker ring, no line of the stick (or any other
polyline given) and stays inside the image.  Markers with the fewest free
positions are placed first.  When no candidate is free (a crowd of markers
in a corner) the least-overlapping one is taken, so a label is never lost.

Everything is in **screen pixels** (x right, y down): the caller converts
image pixels with the view's scale (screen px per image px) and back.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

RING_PX = 7.0            # radius the marker ring covers on screen (the ring plus its edge)
GAP_PX = 3.0             # free space between a label and what it must not touch
#: unit directions tried in order: right, upper right, up, upper left, left, lower left, down, lower right
_DIRS = np.array([(1, 0), (1, -1), (0, -1), (-1, -1), (-1, 0), (-1, 1), (0, 1), (1, 1)], float)
_DIRS[1::2] /= np.sqrt(2.0)
_REACH = (1.0, 2.2, 3.6, 5.2)    # distances, in units of (ring + gap + half the label's height)
LEADER_FROM = 1                  # reach index from which a leader line is drawn


@dataclass
class Placement:
    """``boxes`` (M, 4) x0, y0, x1, y1 screen px of each label (NaN: no marker);
    ``leader`` (M,) True where a line joins the label to its marker; ``overlaps`` (M,) the
    overlapping area (px²) left where no free position existed (0 almost always)."""
    boxes: np.ndarray
    leader: np.ndarray
    overlaps: np.ndarray


_D = np.tile(_DIRS, (len(_REACH), 1))                                # (C, 2) direction of each candidate
_LEVEL = np.repeat(np.arange(len(_REACH)), len(_DIRS))                 # (C,) its distance level
_LEAD = _LEVEL >= LEADER_FROM                                           # (C,) drawn with a leader line


def candidate_boxes(centres, sizes, ring: float = RING_PX, gap: float = GAP_PX) -> tuple:
    """(n, C, 4) boxes x0, y0, x1, y1 of labels of ``sizes`` (n, 2) (w, h) around ``centres`` (n, 2),
    in the order tried, and (C,) True where a leader line is drawn.  The box's side (or corner)
    facing the marker lies on a circle of radius ``ring + gap`` (then 1.2, 2.6, 4.2 label
    heights farther)."""
    c = np.asarray(centres, float).reshape(-1, 1, 2)
    w = np.asarray(sizes, float).reshape(-1, 1, 2)[..., 0]
    h = np.asarray(sizes, float).reshape(-1, 1, 2)[..., 1]
    steps = np.array([0.0 if k == 0 else r - 1.0 for k, r in enumerate(_REACH)])[_LEVEL]     # (C,)
    R = ring + gap + steps[None] * (h + gap)                                                  # (n, C)
    ax, ay = c[..., 0] + _D[None, :, 0] * R, c[..., 1] + _D[None, :, 1] * R
    x0 = np.where(_D[:, 0] > 0.3, ax, np.where(_D[:, 0] < -0.3, ax - w, ax - w / 2))
    y0 = np.where(_D[:, 1] > 0.3, ay, np.where(_D[:, 1] < -0.3, ay - h, ay - h / 2))
    return np.stack([x0, y0, x0 + w, y0 + h], axis=-1), _LEAD


def _overlap_area(boxes: np.ndarray, others: np.ndarray) -> np.ndarray:
    """(N,) summed overlap area of each box with the (K, 4) others."""
    if not len(others):
        return np.zeros(len(boxes))
    dx = np.minimum(boxes[:, None, 2], others[None, :, 2]) - np.maximum(boxes[:, None, 0], others[None, :, 0])
    dy = np.minimum(boxes[:, None, 3], others[None, :, 3]) - np.maximum(boxes[:, None, 1], others[None, :, 1])
    return (np.clip(dx, 0, None) * np.clip(dy, 0, None)).sum(axis=1)


def _ring_depth(boxes: np.ndarray, centres: np.ndarray, r: float) -> np.ndarray:
    """(N,) summed depth (px) by which circles of radius r at the (K, 2) centres reach into each box."""
    if not len(centres):
        return np.zeros(len(boxes))
    cx, cy = centres[None, :, 0], centres[None, :, 1]
    nx = np.clip(cx, boxes[:, None, 0], boxes[:, None, 2])
    ny = np.clip(cy, boxes[:, None, 1], boxes[:, None, 3])
    d = np.hypot(cx - nx, cy - ny)
    inside = d == 0
    return np.where(inside, r + 1.0, np.clip(r - d, 0, None)).sum(axis=1)


def _lines_crossed(boxes: np.ndarray, segs: np.ndarray) -> np.ndarray:
    """(N,) how many of the (S, 2, 2) segments pass through each box (separating-axis test: the
    segment's and the box's extents overlap on x and y, and the box's corners are not all on one
    side of the segment's line)."""
    if not len(segs):
        return np.zeros(len(boxes))
    p, q = segs[:, 0], segs[:, 1]                                        # (S, 2)
    bx0, by0, bx1, by1 = (boxes[:, k:k + 1] for k in range(4))           # (N, 1)
    hit = (np.minimum(p[:, 0], q[:, 0]) <= bx1) & (np.maximum(p[:, 0], q[:, 0]) >= bx0) \
        & (np.minimum(p[:, 1], q[:, 1]) <= by1) & (np.maximum(p[:, 1], q[:, 1]) >= by0)
    nx, ny = -(q[:, 1] - p[:, 1]), q[:, 0] - p[:, 0]                     # the line's normal (S,)
    c = nx * p[:, 0] + ny * p[:, 1]
    s = [nx * x + ny * y - c for x in (bx0, bx1) for y in (by0, by1)]    # 4 × (N, S)
    lo = np.minimum(np.minimum(s[0], s[1]), np.minimum(s[2], s[3]))
    hi = np.maximum(np.maximum(s[0], s[1]), np.maximum(s[2], s[3]))
    return (hit & (lo <= 0) & (hi >= 0)).sum(axis=1)


def _segments(polylines) -> np.ndarray:
    out = []
    for pl in polylines or ():
        if pl is None:
            continue
        pl = np.asarray(pl, float).reshape(-1, 2)
        for a, b in zip(pl[:-1], pl[1:]):
            if np.isfinite(a).all() and np.isfinite(b).all():
                out.append((a, b))
    return np.array(out, float).reshape(-1, 2, 2)


def static_cost(boxes: np.ndarray, centres: np.ndarray, segs: np.ndarray, bounds, ring: float = RING_PX,
                gap: float = GAP_PX) -> np.ndarray:
    """(N,) the collision cost of label boxes with everything but the other labels: the marker rings
    they cover (50 per px of depth), stick segments they cross (100 each), px outside ``bounds``
    (20 each).  0 = free."""
    grown = boxes + np.array([-gap, -gap, gap, gap]) / 2
    cost = 50.0 * _ring_depth(boxes, centres, ring + gap) + 100.0 * _lines_crossed(grown, segs)
    if bounds is not None:
        b = np.asarray(bounds, float)
        cost += 20.0 * (np.clip(b[0] - boxes[:, 0], 0, None) + np.clip(b[1] - boxes[:, 1], 0, None)
                        + np.clip(boxes[:, 2] - b[2], 0, None) + np.clip(boxes[:, 3] - b[3], 0, None))
    return cost


def label_cost(boxes: np.ndarray, others: np.ndarray, gap: float = GAP_PX) -> np.ndarray:
    """(N,) overlapped area (px², with ``gap`` kept free around each) of the boxes with the other labels."""
    g = np.array([-gap, -gap, gap, gap]) / 2
    return _overlap_area(boxes + g, np.asarray(others, float).reshape(-1, 4) + g)


def collisions(pl: "Placement", centres, lines=(), bounds=None, ring: float = RING_PX,
               gap: float = GAP_PX) -> np.ndarray:
    """(M,) the cost each placed label still has (0: it touches no label, ring, line or edge)."""
    centres = np.asarray(centres, float).reshape(-1, 2)
    shown = np.isfinite(pl.boxes).all(axis=1)
    out = np.zeros(len(pl.boxes))
    b = pl.boxes[shown]
    if not len(b):
        return out
    cost = static_cost(b, centres[np.isfinite(centres).all(axis=1)], _segments(lines), bounds, ring, gap)
    g = np.array([-gap, -gap, gap, gap]) / 2
    bb = b + g
    dx = np.minimum(bb[:, None, 2], bb[None, :, 2]) - np.maximum(bb[:, None, 0], bb[None, :, 0])
    dy = np.minimum(bb[:, None, 3], bb[None, :, 3]) - np.maximum(bb[:, None, 1], bb[None, :, 1])
    area = np.clip(dx, 0, None) * np.clip(dy, 0, None)
    np.fill_diagonal(area, 0.0)
    out[shown] = cost + area.sum(axis=1)
    return out


def place_labels(centres: np.ndarray, sizes: np.ndarray, lines=(), bounds=None, ring: float = RING_PX,
                 gap: float = GAP_PX) -> Placement:
    """Label boxes for markers at ``centres`` (M, 2) screen px (NaN rows: not shown) with label
    ``sizes`` (M, 2) (width, height) px; ``lines``: polylines (K, 2) px labels must not cross (the
    stick); ``bounds`` (x0, y0, x1, y1) px labels should stay inside (the image)."""
    centres = np.asarray(centres, float).reshape(-1, 2)
    sizes = np.asarray(sizes, float).reshape(-1, 2)
    M = len(centres)
    shown = np.flatnonzero(np.isfinite(centres).all(axis=1))
    boxes = np.full((M, 4), np.nan)
    leader = np.zeros(M, bool)
    overlaps = np.zeros(M)
    if not len(shown):
        return Placement(boxes=boxes, leader=leader, overlaps=overlaps)
    allc, lead = candidate_boxes(centres[shown], sizes[shown], ring, gap)     # (n, C, 4)
    segs = _segments(lines)
    cs = centres[shown]
    n0 = len(_DIRS)                                                     # the positions next to the ring
    near = allc[:, :n0].reshape(-1, 4)                                  # one static pass for all of them
    static0 = static_cost(near, cs, segs, bounds, ring, gap).reshape(len(shown), n0)
    # the most crowded markers (fewest free positions next to their ring) choose first
    order = sorted(range(len(shown)), key=lambda i: (int((static0[i] == 0).sum()), int(shown[i])))
    buf = np.zeros((len(shown), 4))
    for n_placed, i in enumerate(order):
        placed = buf[:n_placed]
        m = shown[i]
        cand = allc[i]
        cost = static0[i] + (label_cost(cand[:n0], placed, gap) if len(placed) else 0.0)
        free = np.flatnonzero(cost == 0)
        if not len(free):                                               # farther out (with a leader line)
            far = static_cost(cand[n0:], cs, segs, bounds, ring, gap)
            if len(placed):
                far = far + label_cost(cand[n0:], placed, gap)
            cost = np.concatenate([cost, far])
            free = np.flatnonzero(cost == 0)
        k = int(free[0]) if len(free) else int(np.argmin(cost))
        boxes[m], leader[m], overlaps[m] = cand[k], lead[k], cost[k]
        buf[n_placed] = cand[k]
    return Placement(boxes=boxes, leader=leader, overlaps=overlaps)


def label_size(text: str, char_px: float = 7.0, height_px: float = 15.0, pad_px: float = 4.0) -> tuple[float, float]:
    """An estimate of a label's (width, height) screen px for ``text`` in the views' 9 pt font
    (the window measures with the real font; tests use this)."""
    return len(text) * char_px + 2 * pad_px, height_px


def label_text(m: int, residual: float | None) -> str:
    """Marker ``m`` (0-based)'s label: its number, and its reprojection residual when known."""
    text = str(m + 1)
    if residual is not None and np.isfinite(residual):
        text += f"  {residual:.2f} px"
    return text
