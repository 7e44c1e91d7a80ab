"""Windowed marker detection for the tracking loop, one labelling pass per frame.

The tracker knows where every marker should be, so a frame is searched only
in windows around the predictions (and the reference marker's search
area).  The windows are labelled in one compiled pass (numba: runs of white
pixels joined row to row) that also sums the intensity-weighted centres: per frame a fixed handful of Python operations
whatever the number of markers — the per-window and per-blob Python work of
a window-by-window search is what made tracking cost several times the
decoding.

The blobs are the modern detector's (:func:`app.core.detect.blobs.detect_modern`):
the same centroid (weights grey − threshold, 8-connected blobs) and area
limits, each blob found whole: a blob cut by a window edge gets a window of
its own, widened until it holds the blob.  With no reference marker in view,
a mask, or the thesis method, ``None`` is returned and the caller runs the
full detector.  The size limits (``min_area``/``max_area``) and the local
background (``background="local"``: the threshold applies to the frame's
white top-hat, :func:`app.core.detect.settings.contrast_image`, computed only
inside the windows the search reads, with the values of the whole frame's,
by :class:`app.core.detect.blobs.LocalContrast`) are honoured exactly as the
full detector honours them.
"""
from __future__ import annotations

import functools
import math

import numpy as np

from app.core.detect.blobs import CONTRAST_BLOCK, local_contrast
from app.core.detect.settings import DetectSettings

REHINT_PX = 1.0     # windows placed with a shift guess this far off are placed again
GROW_STEPS = 8      # times a window over a cut blob is widened before the full detector decides


def _rects_py(p, hx, hy, half, W, H):
    """Windows [x0, y0, x1, y1) of side 2·half[i] around the points ``p + (hx, hy)``, clipped to the image."""
    out = np.empty((p.shape[0], 4), np.int64)
    n = 0
    for i in range(p.shape[0]):
        x0 = int(np.round(p[i, 0] + hx)) - half[i]
        y0 = int(np.round(p[i, 1] + hy)) - half[i]
        r0, r1, r2, r3 = max(x0, 0), max(y0, 0), min(x0 + 2 * half[i], W), min(y0 + 2 * half[i], H)
        if r0 < r2 and r1 < r3:
            out[n, 0], out[n, 1], out[n, 2], out[n, 3] = r0, r1, r2, r3
            n += 1
    return out[:n]


def _select_py(t, n_body, min_area, max_area, grow_large):
    """Rows of the blob table ``t`` (see :func:`_tile_blobs_py`) that are body
    detections: whole, size-passing blobs of the first ``n_body`` tiles, each
    blob once (overlapping windows hold it twice).  Returns (those rows, the
    rows of blobs cut by their window that no window holds whole: the caller
    grows a window over each and looks again; without ``grow_large``, not over
    a blob whose part in some window is already over ``max_area``)."""
    n = t.shape[0]
    keep = np.zeros(n, np.bool_)
    unheld = np.zeros(n, np.bool_)
    for i in range(n):
        if t[i, 3] >= n_body:
            continue
        if t[i, 8] > 0:
            if not grow_large and t[i, 2] > max_area:
                continue
            held = False
            for j in range(n):
                # held whole by another window - or, without grow_large, known too large: a part
                # over max_area in another window covers this part's box
                if t[j, 3] < n_body and (t[j, 8] == 0 or (not grow_large and t[j, 2] > max_area)) \
                        and t[j, 4] <= t[i, 4] and t[j, 5] <= t[i, 5] \
                        and t[j, 6] >= t[i, 6] and t[j, 7] >= t[i, 7]:
                    held = True
                    break
            unheld[i] = not held
            continue
        if not (min_area <= t[i, 2] <= max_area and t[i, 9] > 0):
            continue
        dup = False
        for j in range(i):
            if keep[j] and t[j, 2] == t[i, 2] and t[j, 4] == t[i, 4] and t[j, 5] == t[i, 5] \
                    and t[j, 6] == t[i, 6] and t[j, 7] == t[i, 7]:
                dup = True
                break
        keep[i] = not dup
    return np.flatnonzero(keep), np.flatnonzero(unheld)


def _emit_py(out, n, k, x0, y0, x1, y1, W, H, rs, re, ry, parent, sw, su, sv, nr):
    """The rows of tile ``k``'s blobs from its ``nr`` runs (start, end, row in the tile, union-find
    parent, weight sums), appended to ``out`` from row ``n``: one row per blob, in the order of its
    first run, centres divided out.  Returns the new row count (-1: ``out`` too small)."""
    w, h = x1 - x0, y1 - y0
    slot = np.full(nr, -1, np.int64)
    for i in range(nr):
        r = i
        while parent[r] != r:
            r = parent[r]
        if slot[r] < 0:
            if n >= out.shape[0]:
                return -1
            slot[r] = n
            out[n, 0] = 0.0
            out[n, 1] = 0.0
            out[n, 2] = 0.0
            out[n, 3] = k
            out[n, 4] = x0 + rs[i]
            out[n, 5] = y0 + ry[i]
            out[n, 6] = x0 + re[i]
            out[n, 7] = y0 + ry[i]
            out[n, 8] = 0.0
            out[n, 9] = 0.0
            n += 1
        b = slot[r]
        out[b, 0] += su[i]
        out[b, 1] += sv[i]
        out[b, 2] += re[i] - rs[i] + 1
        out[b, 4] = min(out[b, 4], x0 + rs[i])
        out[b, 6] = max(out[b, 6], x0 + re[i])
        out[b, 7] = max(out[b, 7], y0 + ry[i])
        out[b, 9] += sw[i]
        if (rs[i] == 0 and x0 > 0) or (re[i] == w - 1 and x1 < W) or (ry[i] == 0 and y0 > 0) \
                or (ry[i] == h - 1 and y1 < H):
            out[b, 8] = 1.0
    for b in range(n):
        if out[b, 3] == k:
            s = out[b, 9]
            out[b, 0] = out[b, 0] / s if s > 0 else np.nan
            out[b, 1] = out[b, 1] / s if s > 0 else np.nan
    return n


def _tile_blobs_py(img, R, threshold, out):
    """Label the white 8-connected blobs of each rectangle ``R[k]`` = [x0, y0,
    x1, y1) of ``img`` separately and write one row per blob to ``out``
    (rows, 10): u, v (intensity-weighted centre, weights grey − threshold,
    image px), area, tile, box x0, y0, x1, y1 (inclusive), cut (the blob
    touches an edge of its rectangle that lies inside the image), sum of
    weights.  Blobs come in the raster order of their first pixel.  Returns
    the number of rows (−1: ``out`` too small).

    Runs of white pixels per row, joined to the runs they touch in the row
    above (union-find), carry the sums — one pass over the pixels.  Compiled
    with numba (this is the tracking loop's inner work)."""
    H, W = img.shape
    n = 0
    cap = 1                                   # the most runs a rectangle can hold: buffers for all
    for k in range(R.shape[0]):
        cap = max(cap, (R[k, 3] - R[k, 1]) * ((R[k, 2] - R[k, 0]) // 2 + 1))
    rs = np.empty(cap, np.int64)              # run start (tile x)
    re = np.empty(cap, np.int64)              # run end (inclusive)
    ry = np.empty(cap, np.int64)              # run row
    parent = np.empty(cap, np.int64)
    sw = np.empty(cap)                        # (each run's slots are written as it is found)
    su = np.empty(cap)
    sv = np.empty(cap)
    for k in range(R.shape[0]):
        x0, y0, x1, y1 = R[k, 0], R[k, 1], R[k, 2], R[k, 3]
        h, w = y1 - y0, x1 - x0
        nr = 0
        prev0 = 0                             # runs of the row above: prev0 .. prev1 - 1
        prev1 = 0
        for yy in range(h):
            row0 = nr
            gy = y0 + yy
            line = img[gy, x0:x1]
            top = 0                           # a row with no white pixel (most rows): one quick pass
            for xx in range(w):
                top = max(top, line[xx])
            if top < threshold:
                prev0, prev1 = row0, nr
                continue
            xx = 0
            while xx < w:
                if line[xx] < threshold:
                    xx += 1
                    continue
                a = xx
                s0 = 0.0
                s1 = 0.0
                while xx < w and line[xx] >= threshold:
                    g = line[xx] - threshold
                    s0 += g
                    s1 += g * (x0 + xx)
                    xx += 1
                rs[nr] = a
                re[nr] = xx - 1
                ry[nr] = yy
                parent[nr] = nr
                sw[nr] = s0
                su[nr] = s1
                sv[nr] = s0 * gy
                for p in range(prev0, prev1):          # 8-connected to a run above?
                    if rs[p] <= xx and re[p] >= a - 1:
                        ra = p
                        while parent[ra] != ra:
                            ra = parent[ra]
                        rb = nr
                        while parent[rb] != rb:
                            rb = parent[rb]
                        if ra != rb:                   # the older run is the root
                            if ra < rb:
                                parent[rb] = ra
                            else:
                                parent[ra] = rb
                nr += 1
            prev0, prev1 = row0, nr
        n = _emit(out, n, k, x0, y0, x1, y1, W, H, rs, re, ry, parent, sw, su, sv, nr)
        if n < 0:
            return -1
    return n


def _tile_blobs_np(img, R, threshold, out):
    """:func:`_tile_blobs_py` with the pixel loop done by numpy (for the kernels run as plain
    Python, ``NUMBA_DISABLE_JIT``: the demo's first trial on a fresh install).  The runs come
    from the row differences of the white mask, their sums from integer cumulative sums - the
    grey values and positions are integers, so the sums are exact and the table is the same,
    bit for bit; only the joining of runs into blobs is a Python loop (a few runs per tile)."""
    H, W = img.shape
    n = 0
    for k in range(R.shape[0]):
        x0, y0, x1, y1 = (int(v) for v in R[k])
        h, w = y1 - y0, x1 - x0
        if h <= 0 or w <= 0:
            continue
        tile = np.asarray(img[y0:y1, x0:x1], np.int64)
        white = tile >= threshold
        if not white.any():
            continue
        edge = np.zeros((h, w + 2), np.int8)
        edge[:, 1:-1] = white
        d = np.diff(edge, axis=1)
        ry, rs = np.nonzero(d == 1)                  # run rows and starts, raster order
        re = np.nonzero(d == -1)[1] - 1              # inclusive ends, the same order
        g = np.where(white, tile - threshold, 0)
        c0 = np.zeros((h, w + 1), np.int64)
        c1 = np.zeros((h, w + 1), np.int64)
        np.cumsum(g, axis=1, out=c0[:, 1:])
        np.cumsum(g * np.arange(x0, x1), axis=1, out=c1[:, 1:])
        sw = (c0[ry, re + 1] - c0[ry, rs]).astype(float)
        su = (c1[ry, re + 1] - c1[ry, rs]).astype(float)
        sv = sw * (ry + y0)
        nr = len(rs)
        parent = list(range(nr))
        rsl, rel, ryl = rs.tolist(), re.tolist(), ry.tolist()
        rs, re, ry = rs.astype(np.int64), re.astype(np.int64), ry.astype(np.int64)
        first = {}
        for i, y in enumerate(ryl):
            first.setdefault(y, i)
        for i in range(nr):
            y = ryl[i]
            if y - 1 not in first:
                continue
            p = first[y - 1]
            while p < nr and ryl[p] == y - 1:
                if rsl[p] <= rel[i] + 1 and rel[p] >= rsl[i] - 1:
                    ra = p
                    while parent[ra] != ra:
                        ra = parent[ra]
                    rb = i
                    while parent[rb] != rb:
                        rb = parent[rb]
                    if ra != rb:
                        if ra < rb:
                            parent[rb] = ra
                        else:
                            parent[ra] = rb
                p += 1
        n = _emit(out, n, k, x0, y0, x1, y1, W, H, rs, re, ry, np.asarray(parent, np.int64), sw, su, sv, nr)
        if n < 0:
            return -1
    return n


try:
    from numba import config as _nb_config
    from numba import njit as _njit
except ImportError:                                  # pragma: no cover - numba is a dependency
    _nb_config = None

    def _njit(**_):
        return lambda f: f
_rects = _njit(cache=True, nogil=True)(_rects_py)
_emit = _njit(cache=True, nogil=True)(_emit_py)
if _nb_config is None or _nb_config.DISABLE_JIT:     # plain Python: the pixel loop in numpy
    _tile_blobs = _tile_blobs_np
else:
    _tile_blobs = _njit(cache=True, nogil=True)(_tile_blobs_py)
_select = _njit(cache=True, nogil=True)(_select_py)


def _blob_table(img, R, threshold):
    """The ``(n, 10)`` blob table of :func:`_tile_blobs_py` for the rectangles ``R``."""
    size = 64
    while True:
        out = np.empty((size, 10))
        n = _tile_blobs(img, R, threshold, out)
        if n >= 0:
            return out[:n]
        size *= 4


def _grown_py(rows, W, H):
    """Windows over the cut blobs ``rows`` of a blob table: each blob's box
    widened on every side by its larger side (at least 8 px)."""
    out = np.empty((rows.shape[0], 4), np.int64)
    for i in range(rows.shape[0]):
        g = int(max(max(rows[i, 6] - rows[i, 4], rows[i, 7] - rows[i, 5]) + 1, 8))
        out[i, 0] = max(int(rows[i, 4]) - g, 0)
        out[i, 1] = max(int(rows[i, 5]) - g, 0)
        out[i, 2] = min(int(rows[i, 6]) + 1 + g, W)
        out[i, 3] = min(int(rows[i, 7]) + 1 + g, H)
    return out


def _new_rects_py(grown, R):
    """The rows of ``grown (n, 4)`` that are neither in ``R`` nor earlier in ``grown`` (exact boxes)."""
    keep = np.zeros(grown.shape[0], np.bool_)
    for i in range(grown.shape[0]):
        seen = False
        for k in range(R.shape[0]):
            if R[k, 0] == grown[i, 0] and R[k, 1] == grown[i, 1] and R[k, 2] == grown[i, 2] \
                    and R[k, 3] == grown[i, 3]:
                seen = True
                break
        for k in range(i):
            if not seen and keep[k] and grown[k, 0] == grown[i, 0] and grown[k, 1] == grown[i, 1] \
                    and grown[k, 2] == grown[i, 2] and grown[k, 3] == grown[i, 3]:
                seen = True
                break
        keep[i] = not seen
    return grown[keep]


def _covered_py(R, done, block):
    """Whether every rectangle of ``R (n, 4)`` lies in blocks marked in ``done`` (blocks of
    ``block`` px; ``block`` = 0: the whole image is valid)."""
    if block == 0:
        return True
    for k in range(R.shape[0]):
        for by in range(R[k, 1] // block, (R[k, 3] + block - 1) // block):
            for bx in range(R[k, 0] // block, (R[k, 2] + block - 1) // block):
                if done[by, bx] == 0:
                    return False
    return True


def _detect_py(img, p, half, hx, hy, ref_rect, rx, ry, ref_radius, threshold, min_area, max_area, done, block,
               grow_large=True):
    """The whole windowed detection (see :func:`detect_windows_fast`) in one
    compiled call.  ``ref_rect (4,)`` is the reference marker's search area
    (x1 = 0: no reference).  ``img`` is valid only in the blocks ``done`` marks
    (blocks of ``block`` px; 0: valid throughout).  Returns ``(uv (N, 2) raw
    px, du, dv, status, rects)`` with status 0 = found, 1 = no usable
    reference blob, 2 = a cut blob that growing did not make whole, 3 = the
    rectangles ``rects`` must be made valid first (then call again).  ``grow_large``: see
    :func:`_select_py`."""
    H, W = img.shape
    use_ref = ref_rect[2] > 0
    du = 0.0
    dv = 0.0
    empty = np.zeros((0, 2))
    none = np.zeros((0, 4), np.int64)
    for attempt in range(2):
        body = _rects(p, hx, hy, half, W, H)
        n_body = body.shape[0]
        if use_ref and attempt == 0:
            R = np.empty((n_body + 1, 4), np.int64)
            R[:n_body] = body
            R[n_body] = ref_rect
        else:
            R = body
        if not _covered(R, done, block):
            return empty, du, dv, 3, R
        t = _blob_table(img, R, threshold)
        if use_ref and attempt == 0:
            best = -1
            bd = ref_radius
            for i in range(t.shape[0]):
                if t[i, 3] == n_body and min_area <= t[i, 2] <= max_area and t[i, 9] > 0:
                    d = np.hypot(t[i, 0] - rx, t[i, 1] - ry)
                    if d <= bd and (best < 0 or d < bd):
                        best = i
                        bd = d
            if best < 0 or t[best, 8] > 0:
                return empty, du, dv, 1, none
            du = t[best, 0] - rx
            dv = t[best, 1] - ry
            if max(abs(du - hx), abs(dv - hy)) > REHINT_PX:
                hx = du                                 # the windows were placed for another shift
                hy = dv
                continue
        keep, unheld = _select(t, n_body, min_area, max_area, grow_large)
        if use_ref and attempt == 0:                    # the growing windows are body windows only
            t = t[t[:, 3] < n_body]
            R = R[:n_body]
        for _grow in range(GROW_STEPS):                 # a blob cut by a window: a window over it
            if unheld.shape[0] == 0:
                break
            # only the new windows are labelled (each window is labelled on its own, so the table of
            # the old ones stands), and a window already there (the same box grown again, or two cut
            # parts of one blob giving one box) is not added twice: the same blobs, once
            grown = _new_rects(_grown(t[unheld], W, H), R)
            if grown.shape[0] == 0:                     # nothing new to label: it stays cut
                break
            if not _covered(grown, done, block):
                R2 = np.empty((n_body + grown.shape[0], 4), np.int64)
                R2[:n_body] = R
                R2[n_body:] = grown
                return empty, du, dv, 3, R2
            tn = _blob_table(img, grown, threshold)
            tn[:, 3] += n_body
            R2 = np.empty((n_body + grown.shape[0], 4), np.int64)
            R2[:n_body] = R
            R2[n_body:] = grown
            R = R2
            n_body = R.shape[0]
            t2 = np.empty((t.shape[0] + tn.shape[0], t.shape[1]))
            t2[:t.shape[0]] = t
            t2[t.shape[0]:] = tn
            t = t2
            keep, unheld = _select(t, n_body, min_area, max_area, grow_large)
        if unheld.shape[0] > 0:
            return empty, du, dv, 2, none
        uv = np.empty((keep.shape[0], 2))
        n = 0
        for i in keep:
            u = t[i, 0]
            v = t[i, 1]
            if use_ref and np.hypot(u - (rx + du), v - (ry + dv)) <= 0.5:
                continue                                # the reference marker itself
            uv[n, 0] = u - du
            uv[n, 1] = v - dv
            n += 1
        return uv[:n], du, dv, 0, none
    return empty, du, dv, 2, none


_blob_table = _njit(cache=True, nogil=True)(_blob_table)
_covered = _njit(cache=True, nogil=True)(_covered_py)
_grown = _njit(cache=True, nogil=True)(_grown_py)
_new_rects = _njit(cache=True, nogil=True)(_new_rects_py)
_detect = _njit(cache=True, nogil=True)(_detect_py)


def detect_windows_fast(image, settings: DetectSettings, predictions, window, shift_hint=(0.0, 0.0),
                        grow_large: bool = True):
    """Detections near the predictions, for the tracking loop.

    ``predictions (M, 2)`` px in corrected coordinates (all finite);
    ``window`` px square windows around them (one size, or one per
    prediction).  With ``use_reference`` the reference marker is found in
    the same pass, the windows being placed at ``prediction + shift_hint``
    (the previous frame's shift; placed again if the measured shift differs
    by more than REHINT_PX).  Returns ``(uv (N, 2) corrected px, shift (du,
    dv))``, or None when the full detector must decide (see the module
    docstring).  ``grow_large`` False: a blob cut by its window whose part
    is already over ``max_area`` is not grown over (its whole is no marker):
    on cluttered ground the windows no longer grow over texture and lines,
    but a marker that joined bright ground is then missed rather than left
    to the full detector - for a tracker that may lose a marker (each camera
    tracked alone for the offset search), not for the take's own tracking.
    """
    s = settings
    if s.method != "modern" or s.mask is not None or s.threshold < 1:
        return None
    H, W = image.shape
    p = np.ascontiguousarray(predictions, float).reshape(-1, 2)
    w = np.asarray(window, np.int64)
    if w.ndim == 0:
        half = np.full(len(p), int(w) // 2, np.int64)
    elif w.shape == (len(p),):
        half = np.ascontiguousarray(w // 2)
    else:
        half = np.ascontiguousarray(np.broadcast_to(w // 2, (len(p),)))
    ref_rect = _NO_REF
    rx = ry = 0.0
    hx = hy = 0.0
    if s.use_reference:
        rx, ry = float(s.reference_uv[0]), float(s.reference_uv[1])
        ref_rect = _ref_rect(rx, ry, float(s.reference_radius), int(s.window), W, H)
        if ref_rect is None:
            return None
        hx, hy = float(shift_hint[0]), float(shift_hint[1])
    img = image if image.flags.c_contiguous else np.ascontiguousarray(image)
    lc = local_contrast(img, s)
    if lc is None:
        done, block = _ALL_DONE, 0
    else:                                 # the top-hat where the windows are, then wherever the search goes
        first = _rects(p, hx, hy, half, W, H)
        img = lc.cover(first.tolist() + ([ref_rect.tolist()] if s.use_reference else []))
    for _ in range(4 * GROW_STEPS):
        if lc is not None:
            done, block = lc.done, CONTRAST_BLOCK
        uv, du, dv, status, need = _detect(img, p, half, hx, hy, ref_rect, rx, ry, float(s.reference_radius),
                                           int(s.threshold), float(s.min_area), float(s.max_area), done, block,
                                           bool(grow_large))
        if status != 3:
            break
        img = lc.cover(need.tolist())
    return (uv, (du, dv)) if status == 0 else None


_ALL_DONE = np.ones((1, 1), np.uint8)


_NO_REF = np.zeros(4, np.int64)


@functools.lru_cache(maxsize=64)
def _ref_rect(rx: float, ry: float, radius: float, window: int, W: int, H: int):
    """The reference marker's search area (None when it lies outside the image)."""
    pad = radius + window // 2                   # a reference blob cut by it: the full detector decides
    r = np.array([max(math.floor(rx - pad), 0), max(math.floor(ry - pad), 0),
                  min(math.ceil(rx + pad) + 1, W), min(math.ceil(ry + pad) + 1, H)], np.int64)
    r.flags.writeable = False
    return None if r[0] >= r[2] or r[1] >= r[3] else r


def _misses_py(p, uv, gate):
    """For each prediction ``p (M, 2)``: no detection of ``uv (N, 2)`` within its ``gate (M,)``."""
    out = np.ones(p.shape[0], np.bool_)
    for i in range(p.shape[0]):
        g2 = gate[i] * gate[i]
        for k in range(uv.shape[0]):
            du = p[i, 0] - uv[k, 0]
            dv = p[i, 1] - uv[k, 1]
            if du * du + dv * dv <= g2:
                out[i] = False
                break
    return out


_misses = _njit(cache=True, nogil=True)(_misses_py)


def misses(predictions, uv, gate) -> np.ndarray:
    """``(M,)`` True where a prediction has no detection within its gate."""
    return _misses(np.ascontiguousarray(predictions, float), np.ascontiguousarray(uv, float).reshape(-1, 2),
                   np.ascontiguousarray(gate, float))
