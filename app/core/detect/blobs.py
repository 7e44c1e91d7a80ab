"""Marker detection in one grey frame (SPEC §4).

Input: a grey ``(H, W)`` uint8 image; a pixel is *white* when its grey level
is ``>= threshold``.  Output: :class:`Detections`, ``(N,)`` arrays of
sub-pixel centres ``u`` (column) and ``v`` (row) in pixels (centre of the
top-left pixel = ``(0, 0)``), area (px), roundness (0..1), peak/mean grey.

* ``"thesis"`` (:func:`detect_thesis`): the 1987 procedure - coarse scan,
  windows around seeds, white runs per row, run centroid, merge, size limit.
* ``"modern"`` (:func:`detect_modern`, default): connected components,
  intensity-weighted centroid, area/roundness limits, mask, and a search
  restricted to windows around predicted positions (much cheaper).

:func:`detect` dispatches and subtracts the reference marker's shift (§4 step 7).
"""
from __future__ import annotations

import bisect
import math
import threading
from dataclasses import fields

import cv2

# Marker windows are small images: OpenCV's worker threads cost more than they
# give there (measured 3x slower connected components on a busy 2-core machine).
cv2.setNumThreads(1)
import numpy as np

from app.core.detect.settings import (
    Detections,
    DetectSettings,
    axis_ratio,
    background_kernel,
    binary_mask,
    check_image,
    check_mask,
    clusters,
    contrast_image,
    reject_blobs,
)
from app.core.errors import ArmcapError

_CONTRAST_KEEP = 4                 # frames whose contrast is kept (two cameras, a frame and the next)
_contrast_kept: list = []          # [(frame array, settings key, LocalContrast)], newest last
_contrast_lock = threading.Lock()
CONTRAST_BLOCK = 16                # px: the local contrast is computed and remembered in blocks this size


class LocalContrast:
    """The local background's white top-hat of one frame (:func:`contrast_image`), computed
    only where detection looks: windows around the tracker's predictions cost a few per cent
    of a large frame's top-hat, which costs more than all of the detection.

    The top-hat is ``img − dilate(erode(img))`` with a ``k × k`` square, so its value at a pixel
    depends on the pixels within ``2·(k//2) = k − 1`` of it (the erosion's half kernel, then
    the dilation's).  A region is computed from a crop of the frame that reaches ``k − 1`` px
    beyond it on every side inside the frame (at a frame edge the crop's edge is the frame's,
    replicated the same way), so its values are the whole frame's top-hat's, bit for bit.
    ``image`` is a whole-frame array whose computed blocks (``CONTRAST_BLOCK`` px square)
    hold the top-hat; the rest is not yet computed."""

    def __init__(self, img: np.ndarray, settings: DetectSettings):
        self.frame = img
        self.settings = settings
        self.margin = background_kernel(settings) - 1
        self.image = np.zeros_like(img)
        H, W = img.shape
        B = CONTRAST_BLOCK
        self.done = np.zeros((-(-H // B), -(-W // B)), np.uint8)    # 1 = block computed
        self._lock = threading.Lock()

    def whole(self) -> np.ndarray:
        """The whole frame's top-hat (computed once)."""
        with self._lock:
            if not self.done.all():
                self.image = contrast_image(self.frame, self.settings)
                self.done[:] = 1
        return self.image

    def cover(self, rects) -> np.ndarray:
        """Make the top-hat valid inside every ``[x0, y0, x1, y1)`` of ``rects`` (the union
        of a sample's windows: one crop per group of windows whose margins meet); returns
        :attr:`image`."""
        B, m = CONTRAST_BLOCK, self.margin
        H, W = self.frame.shape
        need = []
        for x0, y0, x1, y1 in rects:
            x0, y0, x1, y1 = max(int(x0), 0), max(int(y0), 0), min(int(x1), W), min(int(y1), H)
            if x0 >= x1 or y0 >= y1:
                continue
            bx0, by0, bx1, by1 = x0 // B, y0 // B, -(-x1 // B), -(-y1 // B)
            if not self.done[by0:by1, bx0:bx1].all():
                need.append([bx0 * B - m, by0 * B - m, min(bx1 * B, W) + m, min(by1 * B, H) + m])
        if not need:
            return self.image
        with self._lock:
            for x0, y0, x1, y1 in merge_rects(need):          # crops whose margins meet: one crop
                ix0, iy0, ix1, iy1 = x0 + m, y0 + m, x1 - m, y1 - m      # the block-aligned part
                cx0, cy0, cx1, cy1 = max(x0, 0), max(y0, 0), min(x1, W), min(y1, H)
                c = contrast_image(self.frame[cy0:cy1, cx0:cx1], self.settings)
                ix0, iy0 = max(ix0, 0), max(iy0, 0)
                self.image[iy0:iy1, ix0:ix1] = c[iy0 - cy0:iy1 - cy0, ix0 - cx0:ix1 - cx0]
                self.done[iy0 // B:-(-iy1 // B), ix0 // B:-(-ix1 // B)] = 1
        return self.image


def local_contrast(img: np.ndarray, settings: DetectSettings) -> LocalContrast | None:
    """The :class:`LocalContrast` of a frame with the local background (None with the global
    threshold), one per frame: the tracking loop detects in the same frame several times
    (windows, wider windows, the whole frame for a lost marker).  The last few frames' are
    kept with the frames themselves (the same array object, which is never changed in place
    once decoded)."""
    if settings.background == "global":
        return None
    key = (background_kernel(settings), img.shape)
    with _contrast_lock:
        for frame, k, c in reversed(_contrast_kept):
            if frame is img and k == key:
                return c
        c = LocalContrast(img, settings)
        _contrast_kept.append((img, key, c))
        del _contrast_kept[:-_CONTRAST_KEEP]
    return c


def frame_contrast(img: np.ndarray, settings: DetectSettings) -> np.ndarray:
    """:func:`contrast_image` of a whole frame, computed once per frame (see :func:`local_contrast`);
    the global threshold: the frame itself."""
    lc = local_contrast(img, settings)
    return img if lc is None else lc.whole()


def cover_rects(img: np.ndarray, settings: DetectSettings, rects) -> np.ndarray:
    """The image the threshold applies to, valid inside the rectangles ``rects``
    (``[x0, y0, x1, y1)``): the frame itself with the global threshold, else the frame's
    :class:`LocalContrast` computed there."""
    lc = local_contrast(img, settings)
    return img if lc is None else lc.cover(rects)


# --------------------------------------------------------------------------- thesis
def detect_thesis(image, settings: DetectSettings | None = None) -> Detections:
    """The thesis procedure (SPEC §4 steps 1-6, 8) on a ``(H, W)`` uint8 frame.

    Seeds are the white pixels of a coarse scan at rows/columns
    ``0, k, 2k, ...`` (``k = scan_step``).  Around each seed ``(u, v)`` the
    window is columns ``u - w//2 .. u - w//2 + w - 1`` and likewise for rows
    (clipped to the frame; the 1987 program required markers >= 24 px from the
    edges).  Each row of the window is split into white runs; a run of
    ``delta`` pixels whose last white pixel is column ``e`` has its right edge
    at ``x_end = e + 0.5`` (pixel ``j`` covers ``[j - 0.5, j + 0.5]``), so
    ``x_end - delta/2`` is the run's centre and a blob symmetric about column
    ``c`` gives ``Xc = c`` exactly::

        Xc = sum((x_end_k - delta_k / 2) * delta_k) / sum(delta_k)
        Yc = sum(y_k * delta_k) / sum(delta_k)

    Windows with fewer than ``min_area`` (or more than ``max_area``) white
    pixels are dropped, as is a window that is white throughout (it cannot be
    a marker smaller than the window, e.g. an over-exposed frame).  Of the
    detections closer than ``merge_px`` to each other (single linkage) the one
    with most white pixels is kept (the 1987 program kept the last one).
    No roundness limit (the thesis had none).  With ``background="local"``
    the threshold applies to the grey level above the local background
    (:func:`contrast_image`).
    """
    s = settings or DetectSettings(method="thesis")
    return _thesis(contrast_image(check_image(image), s), s)


def _thesis(img: np.ndarray, s: DetectSettings) -> Detections:
    """:func:`detect_thesis` on the image the threshold applies to (see :func:`contrast_image`)."""
    mask = check_mask(s, img.shape)
    b = binary_mask(img, s, mask)
    H, W = b.shape
    k, win = s.scan_step, s.window
    rej: dict = {}
    sv, su = np.nonzero(b[::k, ::k])
    if sv.size == 0:
        return Detections.empty("thesis", rej)
    sv, su = sv * k, su * k
    h = win // 2
    # Zero padding makes out-of-frame parts of a window black (= clipped window).
    bp = np.pad(b, ((h, win), (h, win)))
    gp = np.pad(img, ((h, win), (h, win)))
    parts = [_thesis_windows(bp, gp, sv[i:i + 2048], su[i:i + 2048], win, h, (H, W))
             for i in range(0, len(sv), 2048)]
    n, xc, yc, rnd, peak, meang, on_edge = (np.concatenate(a) for a in zip(*parts))
    x0, y0 = su - h, sv - h
    inside = ((np.minimum(x0 + win, W) - np.maximum(x0, 0))
              * (np.minimum(y0 + win, H) - np.maximum(y0, 0)))
    full = n >= inside
    small, big = n < max(s.min_area, 1), n > s.max_area
    reject_blobs(rej, "window_full", full.sum())
    reject_blobs(rej, "too_small", (small & ~full).sum())
    reject_blobs(rej, "too_large", (big & ~full).sum())
    ok = ~(full | small | big)
    if not ok.any():
        return Detections.empty("thesis", rej)
    idx = np.flatnonzero(ok)
    rows = np.column_stack([xc[idx], yc[idx], n[idx], rnd[idx], peak[idx], meang[idx], on_edge[idx]])
    lab = clusters(rows[:, :2], s.merge_px)
    keep = []
    for c in np.unique(lab):
        members = np.flatnonzero(lab == c)
        keep.append(members[np.argmax(rows[members, 2])])   # argmax: first of ties (scan order)
    reject_blobs(rej, "merged", len(rows) - len(keep))
    keep = np.sort(np.asarray(keep))
    return Detections.from_rows(rows[keep], "thesis", rej)


def _thesis_windows(bp, gp, sv, su, win, h, shape):
    """Run centroids (and statistics) of the windows at seeds (sv, su) of the padded frames."""
    stack = np.lib.stride_tricks.sliding_window_view(bp, (win, win))[sv, su]   # (S, win, win)
    grey = np.lib.stride_tricks.sliding_window_view(gp, (win, win))[sv, su]
    x0 = (su - h).astype(float)          # column of the window's first pixel
    y0 = (sv - h).astype(float)          # row of the window's first pixel
    # Runs per row: diff is +1 at a run's first pixel and -1 one past its last pixel.
    d = np.diff(np.pad(stack.astype(np.int8), ((0, 0), (0, 0), (1, 1))), axis=2)
    _, sr, sc = np.nonzero(d == 1)
    ei, er, ec = np.nonzero(d == -1)     # same (row-major) order as the starts
    delta = (ec - sc).astype(float)
    x_end = x0[ei] + (ec - 1) + 0.5      # right edge of the run's last white pixel
    y_k = y0[ei] + er
    S = len(sv)
    n = np.bincount(ei, delta, S)
    sum_x = np.bincount(ei, (x_end - delta / 2) * delta, S)
    sum_y = np.bincount(ei, y_k * delta, S)
    with np.errstate(invalid="ignore", divide="ignore"):
        xc, yc = sum_x / n, sum_y / n
        # Shape and grey statistics of the window's white pixels (reported, not used by the thesis).
        jj = np.arange(win, dtype=float)
        wr = stack.sum(axis=2, dtype=float)            # white pixels per window row
        wc = stack.sum(axis=1, dtype=float)            # ... per window column
        ax, ay = x0[:, None] + jj, y0[:, None] + jj
        sxx = (wc * ax * ax).sum(1)
        syy = (wr * ay * ay).sum(1)
        sxy = (np.einsum("sij,sj->si", stack, ax) * ay).sum(1)
        rnd = axis_ratio(sxx / n - xc * xc, syy / n - yc * yc, sxy / n - xc * yc)
        white_grey = np.where(stack, grey, 0)
        peak = white_grey.max(axis=(1, 2)).astype(float)
        meang = white_grey.sum(axis=(1, 2), dtype=float) / n
    H, W = shape
    on_edge = (((wc * ((ax == 0) | (ax == W - 1))).sum(1) > 0)
               | ((wr * ((ay == 0) | (ay == H - 1))).sum(1) > 0))
    return n, xc, yc, rnd, peak, meang, on_edge


# --------------------------------------------------------------------------- modern
# A detection table is (K, 8) float: u, v, area, roundness, peak, mean, at_border, weight sum.

def _label_table(lab, stats, grey, dx, dy, s, shape, rej) -> np.ndarray:
    """Gated detection table of the components ``1..`` of the label image ``lab``.

    ``grey`` is the grey image matching ``lab``; ``dx``/``dy`` (per label, index
    0 unused) map a component's ``lab`` coordinates to frame pixels.
    """
    area = stats[:, 4]
    amin = max(s.min_area, 1)
    small, big = area < amin, area > s.max_area
    small[0] = big[0] = False
    reject_blobs(rej, "too_small", small.sum())
    reject_blobs(rej, "too_large", big.sum())
    ok = ~(small | big)
    ok[0] = False
    labs = np.flatnonzero(ok)
    if labs.size == 0:
        return np.zeros((0, 8))
    if labs.size <= 64 and lab.size > 20000:
        # Large frame, few blobs: gather each blob's pixels from its bounding box.
        parts = []
        for i in labs:
            x0, y0, w, h = stats[i, :4]
            r, c = np.nonzero(lab[y0:y0 + h, x0:x0 + w] == i)
            parts.append((r + y0, c + x0))
        rr_i = np.concatenate([p[0] for p in parts])
        cc_i = np.concatenate([p[1] for p in parts])
    else:
        flat = lab.ravel()
        idx = np.flatnonzero(flat)
        L = flat[idx]
        sel = ok[L]
        idx, L = idx[sel], L[sel]
        idx = idx[np.argsort(L, kind="stable")]
        rr_i, cc_i = np.divmod(idx, lab.shape[1])
    F = np.empty((len(rr_i), 9))                  # per-pixel terms, summed per blob below
    cc, rr = F[:, 0], F[:, 1]
    cc[:], rr[:] = cc_i, rr_i
    g = F[:, 8]
    g[:] = grey[rr_i, cc_i]
    np.multiply(cc, cc, out=F[:, 2])
    np.multiply(rr, rr, out=F[:, 3])
    np.multiply(cc, rr, out=F[:, 4])
    wt = F[:, 5]
    np.subtract(g, s.threshold, out=wt)
    np.multiply(wt, cc, out=F[:, 6])
    np.multiply(wt, rr, out=F[:, 7])
    n = area[labs].astype(float)
    starts = np.zeros(len(labs), int)
    np.cumsum(area[labs][:-1], out=starts[1:])
    S = np.add.reduceat(F, starts, axis=0)
    T = np.empty((len(labs), 8))                # the detection table
    mx, my = S[:, 0] / n, S[:, 1] / n
    T[:, 3] = rnd = axis_ratio(S[:, 2] / n - mx * mx, S[:, 3] / n - my * my, S[:, 4] / n - mx * my)
    flat_blob = S[:, 5] <= 0                    # exactly at threshold: plain centroid
    T[:, 7] = sw = np.where(flat_blob, n, S[:, 5])
    T[:, 0] = np.where(flat_blob, mx, S[:, 6] / sw) + dx[labs]
    T[:, 1] = np.where(flat_blob, my, S[:, 7] / sw) + dy[labs]
    T[:, 2] = n
    T[:, 4] = np.maximum.reduceat(g, starts)
    T[:, 5] = S[:, 8] / n
    H, W = shape
    gx0, gy0 = stats[labs, 0] + dx[labs], stats[labs, 1] + dy[labs]
    T[:, 6] = (gx0 == 0) | (gy0 == 0) | (gx0 + stats[labs, 2] == W) | (gy0 + stats[labs, 3] == H)
    round_ok = rnd >= s.min_roundness
    reject_blobs(rej, "not_round", (~round_ok).sum())
    return T[round_ok]


def _windowed_table(img, s, mask, rects, grow, rej, cover=None) -> np.ndarray:
    """Detection table from the crops ``rects`` ([x0, y0, x1, y1), disjoint).

    All crops are stacked into one mosaic (one black row between crops) so a
    single connected-components call labels them all.  A crop whose inner
    edge (not a frame edge) is touched by a white component is grown by
    ``grow`` px on that side and the crops are merged again, until every blob
    lies whole inside one crop - then each blob is seen exactly once.
    (Few crops and components: plain Python on lists is the fast way here.)
    ``cover(rects)``, when given, returns the image valid inside ``rects``
    (the local contrast computed only where the crops are).
    """
    H, W = img.shape
    t = s.threshold
    for it in range(33):
        if not rects:
            return np.zeros((0, 8))
        if cover is not None:
            img = cover(rects)
        row0, y = [], 0
        for r in rects:
            row0.append(y)
            y += r[3] - r[1] + 1
        gm = np.zeros((y - 1, max(r[2] - r[0] for r in rects)), np.uint8)
        valid = None if (mask is None and t > 0) else np.zeros(gm.shape, bool)   # padding is black
        for (x0, y0, x1, y1), r0 in zip(rects, row0):
            gm[r0:r0 + y1 - y0, :x1 - x0] = img[y0:y1, x0:x1]
            if valid is not None:
                valid[r0:r0 + y1 - y0, :x1 - x0] = True if mask is None else mask[y0:y1, x0:x1]
        bm = gm >= t if valid is None else (gm >= t) & valid
        n_lab, lab, stats, _ = cv2.connectedComponentsWithStats(bm.view(np.uint8), connectivity=8,
                                                                ltype=cv2.CV_32S)
        grown = [list(r) for r in rects]
        dx, dy, touched = [0], [0], False
        for c0, top, w, h, _a in stats[1:].tolist():
            k = bisect.bisect_right(row0, top) - 1        # the crop holding this component
            x0, y0, x1, y1 = rects[k]
            top -= row0[k]
            dx.append(x0)
            dy.append(y0 - row0[k])
            for side, hit, frame_edge in ((0, c0 == 0, x0 == 0), (1, top == 0, y0 == 0),
                                          (2, c0 + w == x1 - x0, x1 == W), (3, top + h == y1 - y0, y1 == H)):
                if hit and not frame_edge:
                    touched = True
                    lim = (W, H)[side % 2]
                    g = grown[k]
                    g[side] = max(g[side] - grow, 0) if side < 2 else min(g[side] + grow, lim)
        if touched and it < 32:
            rects = merge_rects(grown)
            continue
        return _label_table(lab, stats, gm, np.array(dx), np.array(dy), s, (H, W), rej)


def merge_rects(rects):
    """Merge overlapping or touching [x0, y0, x1, y1) rectangles until all are apart."""
    out = []
    for r in rects:
        r = list(r)
        i = 0
        while i < len(out):                      # absorb every rectangle r meets, then recheck
            a = out[i]
            if a[0] <= r[2] and r[0] <= a[2] and a[1] <= r[3] and r[1] <= a[3]:
                r = [min(a[0], r[0]), min(a[1], r[1]), max(a[2], r[2]), max(a[3], r[3])]
                out.pop(i)
                i = 0
            else:
                i += 1
        out.append(r)
    return out


def _combine(table, merge_px):
    """Merge detections closer than ``merge_px``: weighted centre, summed area."""
    if len(table) < 2 or merge_px <= 0:
        return table
    lab = clusters(table[:, :2], merge_px)
    if lab.max() + 1 == len(table):
        return table
    out = []
    for c in np.unique(lab):
        g = table[lab == c]
        w = g[:, 7] / g[:, 7].sum()
        out.append([w @ g[:, 0], w @ g[:, 1], g[:, 2].sum(), g[:, 3].min(), g[:, 4].max(),
                    g[:, 5] @ g[:, 2] / g[:, 2].sum(), g[:, 6].any(), g[:, 7].sum()])
    return np.asarray(out)


def detect_modern(image, settings: DetectSettings | None = None, predictions=None,
                  window: int | None = None) -> Detections:
    """Connected-component detection with intensity-weighted sub-pixel centres.

    ``image``: ``(H, W)`` uint8.  ``predictions``: optional ``(M, 2)`` pixel
    ``(u, v)`` positions (NaN rows ignored); when given, only ``window`` x
    ``window`` boxes around them are searched (default ``settings.window``).
    Overlapping boxes are merged into one crop, and a crop is grown while a
    white component touches one of its inner edges, so every blob is found
    whole and once - the same answer as a full-frame pass for blobs that reach
    into a window.  With predictions given but none finite, nothing is found.

    Centre = sum(w * x) / sum(w) over the component's pixels with
    ``w = grey - threshold``.  Components outside ``[min_area, max_area]`` or
    with roundness (minor/major axis ratio) below ``min_roundness`` are
    dropped; components whose centres are closer than ``merge_px`` are merged.
    With ``background="local"`` all this is done on the grey level above
    the local background (:func:`contrast_image`, computed over the whole
    frame, so the windowed search agrees with the full-frame pass).
    """
    s = settings or DetectSettings()
    return _modern(contrast_image(check_image(image), s), s, predictions, window)


def _modern(img: np.ndarray, s: DetectSettings, predictions=None, window=None, cover=None) -> Detections:
    """:func:`detect_modern` on the image the threshold applies to (valid inside the windows
    only when ``cover`` is given: see :func:`_windowed_table`)."""
    mask = check_mask(s, img.shape)
    H, W = img.shape
    rej: dict = {}
    if predictions is None:
        n_lab, lab, stats, _ = cv2.connectedComponentsWithStats(
            binary_mask(img, s, mask), connectivity=8, ltype=cv2.CV_32S)
        z = np.zeros(n_lab, int)
        table = _label_table(lab, stats, img, z, z, s, (H, W), rej)
    else:
        p = np.asarray(predictions, float).reshape(-1, 2)
        p = p[np.isfinite(p).all(axis=1)]
        win = int(window or s.window)
        h = win // 2
        rects = []
        for cu, cv in (np.round(p).astype(int) - h).tolist():
            r = [max(cu, 0), max(cv, 0), min(cu + win, W), min(cv + win, H)]
            if r[0] < r[2] and r[1] < r[3]:
                rects.append(r)
        table = _windowed_table(img, s, mask, merge_rects(rects), h, rej, cover)
    n0 = len(table)
    table = _combine(table, s.merge_px)
    reject_blobs(rej, "merged", n0 - len(table))
    table = table[np.lexsort((table[:, 0], table[:, 1]))]
    return Detections.from_rows(table[:, :7], "modern", rej)


# --------------------------------------------------------------------------- reference & dispatch
def _contour_centroids(crop: np.ndarray, s: DetectSettings, inner_edges=(False,) * 4):
    """Intensity-weighted centres [(u, v), ...] (crop pixels) of the white
    8-connected blobs of a small crop that pass the area limits — the modern
    method's centroid (weights grey − threshold) without its bookkeeping.

    Blobs are found by their outer borders (cv2.findContours), several times
    cheaper than labelling on small crops.  ``inner_edges`` = (left, top,
    right, bottom) edges of the crop that lie inside the image: a blob
    touching one of them is cut, and None is returned.
    """
    binary = (crop >= s.threshold).astype(np.uint8)
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    ch, cw = crop.shape
    thr = float(s.threshold)
    out = []
    for cnt in contours:
        x, y, w, hh = cv2.boundingRect(cnt)
        if (x == 0 and inner_edges[0]) or (y == 0 and inner_edges[1]) or (x + w == cw and inner_edges[2]) \
                or (y + hh == ch and inner_edges[3]):
            return None
        inside = np.zeros((hh, w), np.uint8)
        cv2.drawContours(inside, [cnt], 0, 1, thickness=-1, offset=(-x, -y))
        sub = crop[y:y + hh, x:x + w]
        blob = (inside > 0) & (sub >= s.threshold)
        area = int(blob.sum())
        if not s.min_area <= area <= s.max_area:
            continue
        wts = np.where(blob, sub - thr, 0.0)
        tot = wts.sum()
        if tot > 0:
            out.append((x + (wts.sum(axis=0) @ np.arange(w)) / tot, y + (wts.sum(axis=1) @ np.arange(hh)) / tot))
    return out


def reference_shift(image, settings: DetectSettings) -> tuple[float, float]:
    """``(du, dv)`` pixels: measured minus original position of the reference marker.

    The marker is the blob (found with ``settings.method``, ignoring the mask)
    nearest ``settings.reference_uv`` within ``settings.reference_radius``;
    ``(nan, nan)`` when there is none.
    """
    return _reference_shift(contrast_image(check_image(image), settings), settings)


def _reference_shift(img: np.ndarray, s: DetectSettings) -> tuple[float, float]:
    """:func:`reference_shift` on the image the threshold applies to."""
    if s.reference_uv is None:
        raise ArmcapError("detection setting 'reference_uv': no original reference-marker position set")
    ref = np.asarray(s.reference_uv)
    x0, y0, x1, y1 = _reference_crop(s, img.shape)
    crop = np.ascontiguousarray(img[y0:max(y1, y0), x0:max(x1, x0)])
    if crop.size == 0:                           # reference position outside the frame
        return (math.nan, math.nan)
    if s.method == "thesis":
        sub = DetectSettings(**{**{f.name: getattr(s, f.name) for f in fields(s)},
                                "mask": None, "use_reference": False})
        found = _thesis(crop, sub).as_uv() + (x0, y0)
    else:
        found = np.array(_contour_centroids(crop, s), float).reshape(-1, 2) + (x0, y0)
    d = np.hypot(*(found - ref).T)
    if not d.size or d.min() > s.reference_radius:
        return (math.nan, math.nan)
    du, dv = found[np.argmin(d)] - ref
    return (float(du), float(dv))


def _reference_crop(s: DetectSettings, shape) -> list[int]:
    """``[x0, y0, x1, y1)`` of the crop searched for the reference marker (clipped to the frame)."""
    ref = np.asarray(s.reference_uv)
    pad = s.reference_radius + s.window
    x0, y0 = np.maximum(np.floor(ref - pad).astype(int), 0)
    x1, y1 = np.minimum(np.ceil(ref + pad).astype(int) + 1, shape[::-1])
    return [int(x0), int(y0), int(x1), int(y1)]


def detect(image, settings: DetectSettings | None = None, predictions=None) -> Detections:
    """Detect markers with ``settings.method`` (predictions: modern method only, ``(M, 2)`` px).

    With ``use_reference`` the reference marker's shift (SPEC §4 step 7) is
    subtracted from every detection, the reference blob itself is removed
    from the list, and the shift is reported in ``reference_shift``.
    ``predictions`` are in corrected coordinates; the windows are placed at
    ``prediction + shift`` in the raw frame.  When the reference marker is
    not found the shift is ``(nan, nan)`` and nothing is subtracted.
    """
    s = settings or DetectSettings()
    s.validate()
    frame = check_image(image)
    windowed = s.method == "modern" and predictions is not None
    if windowed:                          # the local contrast only where the search looks
        def cover(rects):
            return cover_rects(frame, s, rects)
        img = cover([_reference_crop(s, frame.shape)]) if s.use_reference else cover([])
    else:
        cover, img = None, frame_contrast(frame, s)
    shift = _reference_shift(img, s) if s.use_reference else (0.0, 0.0)
    found_ref = s.use_reference and math.isfinite(shift[0])
    if s.method == "thesis":
        res = _thesis(img, s)
    else:
        p = None if predictions is None else np.asarray(predictions, float).reshape(-1, 2)
        res = _modern(img, s, p + shift if found_ref and p is not None else p, cover=cover)
    if found_ref:
        ref_u, ref_v = np.add(s.reference_uv, shift)
        res = res.subset(np.hypot(res.u - ref_u, res.v - ref_v) > 0.5)   # not a body marker
        res.u, res.v = res.u - shift[0], res.v - shift[1]
    res.reference_shift = shift
    return res


