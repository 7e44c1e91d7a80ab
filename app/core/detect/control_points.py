"""Find the control markers in a calibration image (SPEC §2; ``armcap calibrate --image``).

The operator gives approximate pixel positions of the control points
(``name,u_px,v_px``, rough clicks); each is matched one-to-one to the nearest
detected marker (Hungarian assignment on distance, with a gate), so the
solve uses sub-pixel centroids rather than clicks.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from app.core.detect.blobs import detect
from app.core.detect.settings import DetectSettings
from app.core.errors import ArmcapError, InputFileError
from app.core.files.tables import read_pixels

GUESS_GATE_PX = 25.0


def load_grey(path) -> np.ndarray:
    import cv2
    path = Path(path)
    if not path.exists():
        raise InputFileError("calibration image not found", path)
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise InputFileError("not a readable image (PNG, TIFF, JPEG expected)", path)
    return img


def auto_threshold(img: np.ndarray) -> int:
    """Otsu's threshold of the image, clamped to a sensible band."""
    import cv2
    t, _ = cv2.threshold(img, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    return int(np.clip(t, 40, 230))


def match_guesses(names, guesses_uv, detected_uv, gate_px: float = GUESS_GATE_PX, source="guess", advise=None):
    """One detection per guess (nearest, one-to-one); names any guess with no
    detection within ``gate_px``.  Returns (n, 2) matched centroids.

    ``advise(indices) -> str``: optional, says why those guesses found
    nothing and what would take them (see
    :func:`app.core.detect.suggest.advice_for_points`); it ends the one-line
    error."""
    g = np.asarray(guesses_uv, float)
    d = np.asarray(detected_uv, float).reshape(-1, 2)
    if not len(d):
        why = f"; {advise(list(range(len(g))))}" if advise is not None and len(g) else "; lower the threshold"
        raise ArmcapError(f"no markers detected in the calibration image{why}")
    D = np.hypot(g[:, None, 0] - d[None, :, 0], g[:, None, 1] - d[None, :, 1])
    cost = np.where(D <= gate_px, D, 1e6)
    r, c = linear_sum_assignment(cost)
    out = np.full_like(g, np.nan)
    for i, j in zip(r, c):
        if D[i, j] <= gate_px:
            out[i] = d[j]
    lost = [i for i in range(len(names)) if not np.isfinite(out[i]).all()]
    if lost:
        head = (f"control point(s) {', '.join(names[i] for i in lost)}: no detected marker within {gate_px:.0f} px "
                f"of the guessed position in {source}")
        if advise is None:
            raise ArmcapError(f"{head}; check the guess or the threshold")
        raise ArmcapError(f"{head}; {advise(lost)}")
    return out


def default_settings(img: np.ndarray, **given) -> DetectSettings:
    """What ``calibrate --image`` detects with when not told: Otsu's threshold,
    blobs up to 20000 px (control markers are big), the other defaults; ``given``
    settings replace these."""
    base = {"threshold": auto_threshold(img), "max_area": 20000.0}
    return DetectSettings(**{**base, **{k: v for k, v in given.items() if v is not None}})


def _try(img, names, guess, s: DetectSettings, source: str):
    """Matched centroids at settings ``s``, or raise ArmcapError with advice that matches the cause.

    A threshold that makes a large part of the image white is refused first
    (what is left of the markers then are fragments, and matching them gives
    a wrong calibration); else each lost guess's nearest blob is named."""
    from app.core.detect.suggest import BACKGROUND_FRACTION, advice_for_points, background_blob, white_fraction
    frac = white_fraction(img, s)
    if frac > BACKGROUND_FRACTION:
        raise ArmcapError(background_blob(img, guess, s, frac))
    return match_guesses(names, guess, detect(img, s).as_uv(), source=source,
                         advise=lambda idx: advice_for_points(img, [names[i] for i in idx], guess[idx], s,
                                                              GUESS_GATE_PX))


def find_control_markers(image_path, guess_path, threshold: int | None = None, settings: DetectSettings | None = None,
                         notes: list | None = None, suggest: bool | None = None):
    """-> (names, uv (n, 2) sub-pixel centroids, image_size (w, h)).

    ``settings``: the detection settings, or a function of the grey image
    returning them (default :func:`default_settings`, with ``threshold`` when
    given).  When they leave a guess without a
    marker: with ``suggest`` (default: when no settings were given) the
    settings :func:`~app.core.detect.suggest.suggest_detection` derives from
    the guesses are tried next and what was done is appended to ``notes``
    (lines for the operator); otherwise, or when that fails too, the error
    names the cause, the setting that would take the marker, and the
    suggested options.
    """
    from app.core.detect.suggest import settings_as_options, suggest_detection
    img = load_grey(image_path)
    names, guess = read_pixels(guess_path)
    if suggest is None:
        suggest = settings is None and threshold is None
    s = settings(img) if callable(settings) else (settings or default_settings(img, threshold=threshold))
    src = str(guess_path)
    try:
        uv = _try(img, names, guess, s, src)
    except ArmcapError as err:
        sug, why = suggest_detection(img, guess, base=s)
        if not suggest:
            raise ArmcapError(f"{err}; suggested from the guesses: {settings_as_options(sug)}") from None
        if notes is not None:
            notes.append(f"detection at {settings_as_options(s)} failed: {err}")
            notes.append(f"detection suggested from the {len(guess)} guesses in {src}:")
            notes.extend("  " + line for line in why.splitlines())
        try:
            uv = _try(img, names, guess, sug, src)
        except ArmcapError as err2:
            raise ArmcapError(f"{err2} (with the settings suggested from the guesses: "
                              f"{settings_as_options(sug)})") from None
        s = sug
    check_markers_stand_out(img, names, uv, s, src, image_path)
    if notes is not None:
        notes.append(f"detection: {settings_as_options(s)}")
    return names, uv, (img.shape[1], img.shape[0])


#: A control marker's peak stands this many grey levels above its local background at least ...
CONTROL_MIN_CONTRAST = 15.0
#: ... and this many times the background's noise: a threshold below that is inside the noise.
CONTROL_MIN_SNR = 8.0


def _blob_levels(img, uv, settings: DetectSettings):
    """Per centroid ``uv (n, 2)``: the peak grey within half the blob's radius, and the median and
    MAD-sigma of the grey in a ring just outside the blob (its radius from its detected area)."""
    found = detect(img, settings)
    H, W = img.shape
    out = np.full((len(uv), 3), np.nan)
    for k, (u, v) in enumerate(np.asarray(uv, float)):
        R = 2.0
        if len(found):
            i = int(np.argmin(np.hypot(found.u - u, found.v - v)))
            R = max(R, float(np.sqrt(found.area[i] / np.pi)))
        r0, r1 = R + 4.0, R + 14.0
        x0, y0, x1, y1 = max(int(u - r1), 0), max(int(v - r1), 0), min(int(u + r1) + 2, W), min(int(v + r1) + 2, H)
        if x0 >= x1 or y0 >= y1:
            continue
        patch = img[y0:y1, x0:x1].astype(float)
        yy, xx = np.mgrid[y0:y1, x0:x1]
        r = np.hypot(xx - u, yy - v)
        inner, ring = patch[r <= max(1.5, R / 2)], patch[(r >= r0) & (r <= r1)]
        if inner.size and ring.size:
            b = float(np.median(ring))
            out[k] = inner.max(), b, 1.4826 * float(np.median(np.abs(ring - b)))
    return out[:, 0], out[:, 1], out[:, 2]


def check_markers_stand_out(img, names, uv, settings: DetectSettings, guess_source, image_path) -> None:
    """Refuse control markers that are noise: each matched blob's peak must stand
    :data:`CONTROL_MIN_CONTRAST` grey levels and :data:`CONTROL_MIN_SNR` times the noise above its
    local background.  Blobs that do not were found only by a threshold inside the noise - the
    guesses do not match the image (the other camera's guesses, or its image)."""
    peak, bg, noise = _blob_levels(img, uv, settings)
    need = np.maximum(CONTROL_MIN_CONTRAST, CONTROL_MIN_SNR * np.nan_to_num(noise, nan=0.0))
    weak = ~(np.nan_to_num(peak - bg, nan=-1.0) >= need)
    if not weak.any():
        return
    bad = [names[i] for i in np.flatnonzero(weak)]
    raise InputFileError(
        f"the guesses in {Path(guess_source).name} do not match this image: at {len(bad)} of the {len(names)} "
        f"control points ({', '.join(bad)}) the blobs taken stand only {np.nanmin(peak[weak] - bg[weak]):.0f}–"
        f"{np.nanmax(peak[weak] - bg[weak]):.0f} grey levels above their background (noise ±"
        f"{np.nanmedian(noise[weak]):.0f}; threshold {settings.threshold} is inside the noise), no control marker; "
        "check that --image and --guess are of the same camera", image_path)
