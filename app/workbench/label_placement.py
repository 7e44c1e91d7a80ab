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


def candidate_boxes(centre, w: float, h: float, ring: float = RING_PX, gap: float = GAP_PX) -> tuple:
    """(C, 4) boxes x0, y0, x1, y1 of a (w, h) label around ``centre``, in the order tried, and (C,)
    True where a leader line is drawn.  The box's side (or corner) facing the marker lies on a
    circle of radius ``ring + gap`` (then 1.2, 2.6, 4.2 label heights farther)."""
    reach = np.array([ring + gap + (k - 1.0) * (h + gap) if k else ring + gap for k in _REACH])
    R = np.repeat(reach, len(_DIRS))                                    # (C,)
    D = np.tile(_DIRS, (len(reach), 1))                                 # (C, 2)
    ax, ay = centre[0] + D[:, 0] * R, centre[1] + D[:, 1] * R
    x0 = np.where(D[:, 0] > 0.3, ax, np.where(D[:, 0] < -0.3, ax - w, ax - w / 2))
    y0 = np.where(D[:, 1] > 0.3, ay, np.where(D[:, 1] < -0.3, ay - h, ay - h / 2))
    lead = np.repeat(np.arange(len(reach)) >= LEADER_FROM, len(_DIRS))
    return np.column_stack([x0, y0, x0 + w, y0 + h]), lead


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
    """(N,) how many of the (S, 2, 2) segments pass through each box (Liang–Barsky, vectorised)."""
    if not len(segs):
        return np.zeros(len(boxes))
    p, q = segs[None, :, 0], segs[None, :, 1]                            # (1, S, 2)
    d = q - p
    t0 = np.zeros((len(boxes), len(segs)))
    t1 = np.ones_like(t0)
    ok = np.ones_like(t0, bool)
    for pp, qq in ((-d[..., 0], p[..., 0] - boxes[:, None, 0]), (d[..., 0], boxes[:, None, 2] - p[..., 0]),
                   (-d[..., 1], p[..., 1] - boxes[:, None, 1]), (d[..., 1], boxes[:, None, 3] - p[..., 1])):
        pp = np.broadcast_to(pp, t0.shape)
        zero = pp == 0
        ok &= ~(zero & (qq < 0))
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(zero, 0.0, qq / np.where(zero, 1.0, pp))
        t0 = np.where(~zero & (pp < 0), np.maximum(t0, t), t0)
        t1 = np.where(~zero & (pp > 0), np.minimum(t1, t), t1)
    return (ok & (t0 <= t1)).sum(axis=1)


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
    per = [candidate_boxes(centres[m], *sizes[m], ring, gap) for m in shown]
    C = len(per[0][0])
    allc = np.concatenate([c for c, _ in per])                          # (n·C, 4), one static pass
    static = static_cost(allc, centres[shown], _segments(lines), bounds, ring, gap).reshape(len(shown), C)
    # the most crowded markers (fewest candidates free of rings, lines and edges) choose first
    order = sorted(range(len(shown)), key=lambda i: (int((static[i] == 0).sum()), int(shown[i])))
    placed = np.zeros((0, 4))
    for i in order:
        m = shown[i]
        cand, lead = per[i]
        cost = static[i] + label_cost(cand, placed, gap) if len(placed) else static[i]
        free = np.flatnonzero(cost == 0)
        k = int(free[0]) if len(free) else int(np.argmin(cost))
        boxes[m], leader[m], overlaps[m] = cand[k], lead[k], cost[k]
        placed = np.vstack([placed, cand[k:k + 1]])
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
