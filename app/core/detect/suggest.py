"""Detection settings suggested from where the markers are.

The operator's first labelled markers, or the rough guesses of a calibration
frame's control points, say where markers are; :func:`suggest_detection`
finds the threshold at which each of them is a compact blob of its own
(not lost, not part of the background), and the size limits that take all
of them, trying the global threshold first and the threshold above the
local background (a white top-hat) when the global one cannot take them all.
:func:`blob_near` and :func:`advice_for` turn "no marker near the guess" into
the cause and the setting that would take it.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from app.core.detect.blobs import detect
from app.core.detect.settings import DetectSettings, background_kernel, check_image, contrast_image

#: a labelled point is taken by a blob whose centre is this close (px); guesses are ~2 px off
NEAR_PX = 4.0
#: a threshold that makes more than this fraction of the image white has turned background white
BACKGROUND_FRACTION = 0.2


def _raw(settings: DetectSettings) -> DetectSettings:
    """``settings`` without the size, shape and merge gates (to see every blob), same top-hat square."""
    k = background_kernel(settings) if settings.background == "local" else settings.background_px
    return replace(settings, min_area=0.0, max_area=1e12, min_roundness=0.0, merge_px=0.0,
                   use_reference=False, reference_uv=None, method="modern", background_px=k)


def blob_near(image, uv, settings: DetectSettings, radius: float = 40.0):
    """The blob (any size or shape) nearest ``uv`` at ``settings``' threshold
    and background, within ``radius`` px, as a dict (distance, u, v, area,
    peak, roundness, at_border), or None.  ``image`` is the grey frame."""
    img = check_image(image)
    u, v = float(uv[0]), float(uv[1])
    H, W = img.shape
    pad = int(radius) + 2
    x0, y0 = max(int(u) - pad, 0), max(int(v) - pad, 0)
    x1, y1 = min(int(u) + pad + 1, W), min(int(v) + pad + 1, H)
    if x0 >= x1 or y0 >= y1:
        return None
    c = contrast_image(img, settings)[y0:y1, x0:x1]
    s = _raw(replace(settings, background="global", mask=None))
    d = detect(np.ascontiguousarray(c), s)
    if not len(d):
        return None
    dist = np.hypot(d.u + x0 - u, d.v + y0 - v)
    i = int(np.argmin(dist))
    if dist[i] > radius:
        return None
    # a blob cut by the crop edge is bigger than it looks: say so by its area over the crop
    return {"distance": float(dist[i]), "u": float(d.u[i] + x0), "v": float(d.v[i] + y0),
            "area": float(d.area[i]), "peak": float(d.peak[i]), "roundness": float(d.roundness[i]),
            "cut": bool(d.at_border[i])}


def white_fraction(image, settings: DetectSettings) -> float:
    """Fraction of the frame at or above the threshold (with the local background if set)."""
    return float((contrast_image(check_image(image), settings) >= settings.threshold).mean())


def local_levels(img: np.ndarray, uv, r_in: float = 5.0, r_out: float = 12.0):
    """(peak grey within 3 px, background median, background MAD-sigma) around each point."""
    H, W = img.shape
    out = []
    for u, v in np.asarray(uv, float).reshape(-1, 2):
        x0, y0 = max(int(u - r_out), 0), max(int(v - r_out), 0)
        x1, y1 = min(int(u + r_out) + 2, W), min(int(v + r_out) + 2, H)
        if x0 >= x1 or y0 >= y1:
            out.append((math.nan, math.nan, math.nan))
            continue
        patch = img[y0:y1, x0:x1].astype(float)
        yy, xx = np.mgrid[y0:y1, x0:x1]
        r = np.hypot(xx - u, yy - v)
        inner, ring = patch[r <= NEAR_PX - 1], patch[(r >= r_in) & (r <= r_out)]
        peak = float(inner.max()) if inner.size else math.nan
        bg = float(np.median(ring)) if ring.size else math.nan
        mad = float(np.median(np.abs(ring - bg))) * 1.4826 if ring.size else math.nan
        out.append((peak, bg, mad))
    return np.array(out).reshape(-1, 3)


def _taken(img, uv, s: DetectSettings, area_cap: float):
    """Per point: (area, roundness) of the compact blob taking it at ``s``, NaN where none does."""
    d = detect(img, _raw(s))
    res = np.full((len(uv), 2), np.nan)
    if not len(d):
        return res
    for k, (u, v) in enumerate(uv):
        dist = np.hypot(d.u - u, d.v - v)
        i = int(np.argmin(dist))
        if dist[i] <= NEAR_PX and d.area[i] <= area_cap:
            res[k] = d.area[i], d.roundness[i]
    return res


def _best_threshold(img, uv, base: DetectSettings, candidates, area_cap: float, position: float = 1 / 3):
    """(threshold, taken (n, 2), number taken, band) at ``position`` (0 = its lowest, 1 = its
    highest) in the widest band of thresholds that take the most points, background not white."""
    scores = []
    for t in candidates:
        s = replace(base, threshold=int(t))
        if white_fraction(img, s) > BACKGROUND_FRACTION:
            scores.append((t, None, -1))
            continue
        tk = _taken(img, uv, s, area_cap)
        scores.append((t, tk, int(np.isfinite(tk[:, 0]).sum())))
    best = max(n for _, _, n in scores)
    if best <= 0:
        return None, None, 0, None
    # widest run of consecutive candidates reaching the best count; its middle
    runs, cur = [], []
    for t, tk, n in scores:
        if n == best:
            cur.append((t, tk))
        elif cur:
            runs.append(cur)
            cur = []
    if cur:
        runs.append(cur)
    run = max(runs, key=len)
    t, tk = run[min(len(run) - 1, int(len(run) * position))]
    return int(t), tk, best, (int(run[0][0]), int(run[-1][0]))


def suggest_detection(image, points_uv, base: DetectSettings | None = None, position: float = 1 / 3):
    """Detection settings that find markers at ``points_uv`` (N, 2) px in ``image``.

    ``points_uv``: labelled markers or guesses (within ~2 px).  Returns
    ``(DetectSettings, explanation)``: a threshold a third of the way up
    the widest band of thresholds that take the most points as compact blobs
    of their own without turning the background white (low in the band: the
    blobs keep more pixels, the centres are steadier), ``min_area`` /
    ``max_area`` around the blobs' areas (half the smallest, twice the
    largest; wider from fewer than 6 points), ``min_roundness`` low enough
    for the least round of them, and ``background="local"`` when the global
    threshold cannot take them all but the local one takes more.  A point
    where nothing stands out from the background as much as at the others
    (a bad guess) is left out.  The explanation (a few lines) gives the
    evidence: the band, peak grey, local background, blob areas, the points
    left out or not taken (numbered from 1 in the order given), and the
    settings as command-line options.
    """
    img = check_image(image)
    uv = np.asarray(points_uv, float).reshape(-1, 2)
    H, W = img.shape
    inside = (np.isfinite(uv).all(axis=1) & (uv[:, 0] > -0.5) & (uv[:, 1] > -0.5) & (uv[:, 0] < W - 0.5)
              & (uv[:, 1] < H - 0.5))
    outside, number = np.flatnonzero(~inside), np.flatnonzero(inside)      # numbers of the points used
    uv = uv[inside]
    base = base or DetectSettings()
    if not len(uv):
        return base, "no labelled points inside the image to suggest detection settings from"
    levels = local_levels(img, uv)
    # a point where nothing stands out from the ground as much as the others do is no marker (a bad guess):
    # left out of the suggestion, and named
    contrast = levels[:, 0] - levels[:, 1]
    stands = np.isfinite(contrast) & (contrast >= max(0.4 * np.nanmedian(contrast), 10.0))
    if stands.sum() >= max(1, len(uv) // 2) and not stands.all():
        odd = number[~stands]
        uv, levels, number = uv[stands], levels[stands], number[stands]
    else:
        odd = np.zeros(0, int)
    peak, bg, noise = levels[:, 0], levels[:, 1], levels[:, 2]
    # blobs larger than ~4x the largest plausible marker disc are background, not markers
    area_cap = max(60.0, 4.0 * math.pi * 12 ** 2 / 4)
    lo = int(np.clip(np.nanmin(bg + 2 * noise), 1, 254))
    hi = int(np.clip(np.nanmax(peak), lo + 1, 255))
    glob = replace(base, background="global")
    t_g, tk_g, n_g, band_g = _best_threshold(img, uv, glob, range(lo, hi + 1, max(1, (hi - lo) // 40)), area_cap,
                                             position)
    choice = ("global", t_g, tk_g, n_g, band_g)
    if n_g < len(uv):
        contrast_peak = np.nanmax(peak - bg)
        k = base.background_px or max(9, int(math.ceil(1.5 * _diameter_guess(img, uv, peak, bg))) + 4)
        loc = replace(base, background="local", background_px=int(k) | 1)
        c = contrast_image(img, loc)
        clo = int(np.clip(np.nanmin(local_levels(c, uv)[:, 1] + 2 * local_levels(c, uv)[:, 2]), 1, 254))
        chi = int(np.clip(contrast_peak, clo + 1, 255))
        t_l, tk_l, n_l, band_l = _best_threshold(img, uv, loc, range(clo, chi + 1, max(1, (chi - clo) // 40)),
                                                 area_cap, position)
        if n_l > n_g:
            choice = ("local", t_l, tk_l, n_l, band_l)
            base = loc
    kind, t, tk, n, band = choice
    if t is None:
        s = replace(base, background=kind)
        why = (f"none of the {len(uv)} points is a blob of its own at any threshold: peak grey "
               f"{_span(peak)}, local background {_span(bg)}; the markers do not stand out")
        return s, why
    ok = np.isfinite(tk[:, 0])
    areas, rnd = tk[ok, 0], tk[ok, 1]
    few = len(areas) < 6                       # few samples of the markers' sizes: wider margins
    min_area = float(max(1, math.floor((0.35 if few else 0.5) * areas.min())))
    max_area = float(math.ceil((3.0 if few else 2.0) * areas.max()) + 4)
    min_round = float(min(base.min_roundness, math.floor((0.7 if few else 0.8) * rnd.min() * 20) / 20))
    if areas.min() < 12:                       # a blob of a few pixels (2 rows in a line-doubled field) is
        min_round = min(min_round, 0.3)        # as round as its pixel grid allows: 3 x 2 px is 0.45
    s = replace(base, background=kind, threshold=int(t), min_area=min_area, max_area=max_area,
                min_roundness=max(min_round, 0.0))
    opts = settings_as_options(s)
    level = "above the local background" if kind == "local" else "grey"
    lines = [f"{n} of {len(uv)} points taken at thresholds {band[0]}–{band[1]} ({level}), chose {t}"
             f": peak grey {_span(peak)}, local background {_span(bg)} (noise ±{np.nanmedian(noise):.0f}), "
             f"blob areas {_span(areas)} px",
             f"suggested: {opts}"]
    if len(outside):
        lines.append(f"outside the image: point(s) {', '.join(str(i + 1) for i in outside)}")
    if len(odd):
        lines.append(f"left out: point(s) {', '.join(str(i + 1) for i in odd)} - nothing there stands out from "
                     "the background as the other markers do (check those guesses)")
    if n < len(uv):
        lost = [int(number[i]) for i in range(len(uv)) if not ok[i]]
        lines.append(f"not taken: point(s) {', '.join(str(i + 1) for i in lost)} (no compact blob within "
                     f"{NEAR_PX:g} px at that threshold)")
    return s, "\n".join(lines)


def _diameter_guess(img, uv, peak, bg) -> float:
    """Largest marker diameter (px) from the pixels above half-way between background and peak."""
    H, W = img.shape
    best = 2.0
    for (u, v), p, b in zip(uv, peak, bg):
        if not (np.isfinite(p) and np.isfinite(b)) or p <= b:
            continue
        x0, y0 = max(int(u) - 10, 0), max(int(v) - 10, 0)
        patch = img[y0:min(int(v) + 11, H), x0:min(int(u) + 11, W)]
        n = int((patch >= 0.5 * (p + b)).sum())
        best = max(best, min(2 * math.sqrt(n / math.pi), 20.0))
    return best


def _span(x) -> str:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if not x.size:
        return "-"
    a, b = x.min(), x.max()
    return f"{a:.0f}" if round(a) == round(b) else f"{a:.0f}–{b:.0f}"


def settings_as_options(s: DetectSettings) -> str:
    """The command-line options (see :mod:`app.cli.detect_options`) that give ``s``'s detection."""
    parts = [f"--threshold {s.threshold}", f"--min-area {s.min_area:g}", f"--max-area {s.max_area:g}"]
    if s.min_roundness != DetectSettings.min_roundness:
        parts.append(f"--min-roundness {s.min_roundness:g}")
    if s.background != "global":
        parts.append(f"--background {s.background}")
        if s.background_px:
            parts.append(f"--background-px {s.background_px}")
    return " ".join(parts)


def _advice(img, uv, s: DetectSettings, gate_px: float):
    """(clause, kind, value): why no marker is detected within ``gate_px`` of
    ``uv`` and the setting that would take one; ``kind`` is the option to
    change (``"min_area"``, ``"max_area"``, ``"threshold"``,
    ``"min_roundness"``, ``"background"``) or ``"guess"``/``"other"``,
    ``value`` the value it needs (or None)."""
    b = blob_near(img, uv, s, radius=max(gate_px, 40.0))
    level = "above the local background" if s.background == "local" else "grey"
    if b is None:
        c = contrast_image(img, s)
        H, W = img.shape
        u, v = int(round(uv[0])), int(round(uv[1]))
        r = int(max(gate_px, 4))
        patch = c[max(v - r, 0):min(v + r + 1, H), max(u - r, 0):min(u + r + 1, W)]
        if not patch.size:
            return "the guess lies outside the image", "guess", None
        p = int(patch.max())
        if p <= 0:
            return f"nothing brighter than {level} 0 within {r} px", "other", None
        med = float(np.median(patch))
        t_new = int(max(1, round(0.5 * (p + med))))
        lower = replace(s, threshold=t_new)
        b2 = blob_near(img, uv, lower, radius=gate_px)
        marker_like = (b2 is not None and max(s.min_area, 1) <= b2["area"] <= s.max_area
                       and b2["roundness"] >= s.min_roundness and white_fraction(img, lower) <= BACKGROUND_FRACTION)
        if not marker_like:
            return (f"nothing that looks like a marker within {r} px (brightest {level} {p}, background about "
                    f"{med:.0f}, and no marker-sized blob even at threshold {t_new}) - check the guess", "guess", None)
        return (f"no blob at threshold {s.threshold}: the brightest pixel within {r} px is {level} {p} "
                f"(background about {med:.0f}) - lower --threshold to {t_new}", "threshold", t_new)
    where = f"the nearest blob is {b['distance']:.1f} px away"
    desc = f"area {b['area']:.0f} px, peak {level} {b['peak']:.0f}"
    if b["distance"] > gate_px:
        return f"{where} ({desc}, at {b['u']:.1f}, {b['v']:.1f}) - check the guess", "guess", None
    if b["area"] > s.max_area:
        huge = b["area"] > max(50.0 * max(s.max_area, 1.0), 0.05 * img.size) or (b["cut"] and b["area"] > 2000)
        if huge or b["area"] > 4 * max(s.max_area, 1.0):
            return background_blob(img, [uv], s, white_fraction(img, s), what="around it"), "background", None
        a = math.ceil(b["area"])
        return f"{where} ({desc}) - raise --max-area to {a}", "max_area", a
    if b["area"] < max(s.min_area, 1):
        a = max(1, math.floor(b["area"]))
        return f"{where} ({desc}) - lower --min-area to {a}", "min_area", a
    if b["roundness"] < s.min_roundness:
        r = math.floor(b["roundness"] * 20) / 20
        return f"{where} ({desc}, roundness {b['roundness']:.2f}) - lower --min-roundness to {r:g}", "min_roundness", r
    return (f"{where} ({desc}) - it was merged with a neighbour or taken by another guess; check the guesses",
            "other", None)


def advice_for(image, uv, settings: DetectSettings, gate_px: float) -> str:
    """Why no marker was detected within ``gate_px`` of ``uv`` and which setting would take one.

    One clause, e.g. ``"the nearest blob is 0.8 px away (area 6 px, peak grey
    214) - lower --min-area to 6"``.
    """
    return _advice(check_image(image), uv, settings, gate_px)[0]


_COMBINE = {"min_area": (min, "lower --min-area to {}"), "max_area": (max, "raise --max-area to {}"),
            "threshold": (min, "lower --threshold to {}"), "min_roundness": (min, "lower --min-roundness to {:g}")}


_WHAT = {"min_area": "a lower --min-area", "max_area": "a higher --max-area", "threshold": "another --threshold",
         "min_roundness": "a lower --min-roundness", "background": "a higher --threshold",
         "guess": "better guesses", "other": "a look at the guesses"}


def advice_for_points(image, names, uvs, settings: DetectSettings, gate_px: float) -> str:
    """:func:`advice_for` of the first point, and when several points need the
    same kind of change, the value that takes them all (one line)."""
    img = check_image(image)
    adv = [_advice(img, uv, settings, gate_px) for uv in np.asarray(uvs, float).reshape(-1, 2)]
    if not adv:
        return ""
    text = f"{names[0]}: {adv[0][0]}"
    kinds = {k for _, k, _ in adv}
    if len(adv) > 1 and len(kinds) == 1 and adv[0][1] in _COMBINE:
        fn, fmt = _COMBINE[adv[0][1]]
        text += f"; to take all {len(adv)}: " + fmt.format(fn(v for _, _, v in adv))
    elif len(adv) > 1:
        others = sorted({_WHAT.get(k, k) for k in kinds if k != adv[0][1]})
        if others:
            text += f"; the others need: {', '.join(others)}"
    return text


def _largest_blob(img, s: DetectSettings) -> int:
    """Area (px) of the largest white 8-connected blob of the frame at ``s``."""
    import cv2
    b = (contrast_image(img, s) >= s.threshold).astype(np.uint8)
    n, _, stats, _ = cv2.connectedComponentsWithStats(b, connectivity=8, ltype=cv2.CV_32S)
    return int(stats[1:, 4].max()) if n > 1 else 0


def background_blob(image, guesses_uv, s: DetectSettings, fraction: float, what: str = "") -> str:
    """One line: the threshold turns the background white (``fraction`` of the
    image), the blob at the guesses, and the threshold that would not."""
    img = check_image(image)
    g = np.asarray(guesses_uv, float).reshape(-1, 2)
    big = _largest_blob(img, s)
    lv = local_levels(contrast_image(img, s), g)
    peak, bg = lv[:, 0], lv[:, 1]
    t_new = int(np.clip(round(np.nanmedian(bg + 0.5 * (peak - bg))), s.threshold + 1, 255)) \
        if np.isfinite(peak).any() else min(s.threshold + 40, 255)
    level = "above the local background" if s.background == "local" else "grey"
    where = f" {what}" if what else ""
    return (f"threshold {s.threshold} ({level}) turns the background{where} into one blob: {fraction:.0%} of the "
            f"image is white, the largest blob {big} px; raise --threshold to about {t_new} "
            f"(marker peaks {_span(peak)}, "
            f"background {_span(bg)}){'' if s.background == 'local' else ' or use --background local'}")
