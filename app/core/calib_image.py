"""Find the control markers in a calibration image (SPEC §2, issue: calibrate --image).

The operator gives approximate pixel positions of the control points
(``name,u_px,v_px``, rough clicks); each is matched one-to-one to the nearest
detected marker (Hungarian assignment on distance, with a gate), so the
solve uses sub-pixel centroids rather than clicks.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from app.core.detect import DetectSettings, detect
from app.core.errors import ArmcapError, InputFileError
from app.core.io.tables import read_pixels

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


def match_guesses(names, guesses_uv, detected_uv, gate_px: float = GUESS_GATE_PX, source="guess"):
    """One detection per guess (nearest, one-to-one); names any guess with no
    detection within ``gate_px``.  Returns (n, 2) matched centroids."""
    g = np.asarray(guesses_uv, float)
    d = np.asarray(detected_uv, float).reshape(-1, 2)
    if not len(d):
        raise ArmcapError("no markers detected in the calibration image; lower the threshold")
    D = np.hypot(g[:, None, 0] - d[None, :, 0], g[:, None, 1] - d[None, :, 1])
    cost = np.where(D <= gate_px, D, 1e6)
    r, c = linear_sum_assignment(cost)
    out = np.full_like(g, np.nan)
    for i, j in zip(r, c):
        if D[i, j] <= gate_px:
            out[i] = d[j]
    lost = [names[i] for i in range(len(names)) if not np.isfinite(out[i]).all()]
    if lost:
        raise ArmcapError(f"control point(s) {', '.join(lost)}: no detected marker within {gate_px:.0f} px of the "
                          f"guessed position in {source}; check the guess or the threshold")
    return out


def find_control_markers(image_path, guess_path, threshold: int | None = None, settings: DetectSettings | None = None):
    """-> (names, uv (n, 2) sub-pixel centroids, image_size (w, h))."""
    img = load_grey(image_path)
    names, guess = read_pixels(guess_path)
    s = settings or DetectSettings(threshold=threshold if threshold is not None else auto_threshold(img),
                                   max_area=20000.0)
    uv = match_guesses(names, guess, detect(img, s).as_uv(), source=str(guess_path))
    return names, uv, (img.shape[1], img.shape[0])
