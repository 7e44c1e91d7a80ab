"""What marker detection works with: its settings (validated, saved with a
trial) and its result, :class:`Detections`, plus the small helpers the
detectors share.  The detectors themselves are in :mod:`app.core.detect.blobs`
and :mod:`app.core.detect.windows`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from app.core.errors import ArmcapError

METHODS = ("modern", "thesis")
#: what a pixel's grey level is compared with: the threshold itself ("global") or the
#: threshold above the local background (a white top-hat, "local")
BACKGROUNDS = ("global", "local")
#: numeric settings: (whole number?, lowest, highest)
_LIMITS = {"threshold": (True, 0, 255), "min_area": (False, 0, math.inf),
           "max_area": (False, 0, math.inf), "min_roundness": (False, 0, 1),
           "window": (True, 3, 4096), "scan_step": (True, 1, 4096), "merge_px": (False, 0, math.inf),
           "reference_radius": (False, 1e-9, math.inf),
           "background_px": (True, 0, 1001)}


# --------------------------------------------------------------------------- settings
@dataclass
class DetectSettings:
    """Operator-chosen detection settings (saved with the trial via :meth:`to_dict`).

    ``mask`` is an optional ``(H, W)`` bool array, True where markers may be
    found.  ``reference_uv`` is the original ``(u, v)`` of the reference marker
    in pixels; ``reference_radius`` (px) is how far from it the marker is
    searched for.  ``window`` (px) is the thesis window and, in the modern
    method, the size of the search window around each predicted position.

    ``background``: ``"global"`` (a pixel is white when its grey level is
    ``>= threshold``) or ``"local"`` (when it is ``>= threshold`` above the
    local background: the white top-hat of the frame, i.e. the grey level
    minus its morphological opening by a ``background_px`` square, so
    anything larger than that square - lit ground, court lines' width
    permitting, a bright sign - counts as background).  ``background_px``
    0 = tied to the marker size: see :func:`background_kernel`.  Centres,
    peaks and means are then measured on the top-hat image.
    """

    method: str = "modern"
    threshold: int = 128
    min_area: float = 20.0
    max_area: float = 2000.0
    min_roundness: float = 0.5
    window: int = 24
    scan_step: int = 5
    merge_px: float = 3.5
    mask: np.ndarray | None = None
    use_reference: bool = False
    reference_uv: tuple[float, float] | None = None
    reference_radius: float = 24.0
    background: str = "global"
    background_px: int = 0

    def __post_init__(self):
        self.validate()

    def validate(self) -> None:
        """Check and normalise every value; raise :class:`ArmcapError` naming the first bad one."""
        def bad(name, why):
            raise ArmcapError(f"detection setting '{name}': {why} (got {getattr(self, name)!r})")

        if self.method not in METHODS:
            bad("method", f"must be one of {', '.join(METHODS)}")
        if self.background not in BACKGROUNDS:
            bad("background", f"must be one of {', '.join(BACKGROUNDS)}")
        for name, (integer, lo, hi) in _LIMITS.items():
            x = getattr(self, name)
            if isinstance(x, (bool, np.bool_)) or not isinstance(x, (int, float, np.number)) \
                    or not math.isfinite(x):
                bad(name, "must be a finite number")
            if integer and float(x) != int(x):
                bad(name, "must be a whole number")
            setattr(self, name, int(x) if integer else float(x))
            if not lo <= getattr(self, name) <= hi:
                bad(name, f"must be between {lo} and {hi}")
        if self.max_area < self.min_area:
            bad("max_area", f"must be >= min_area ({self.min_area})")
        if self.mask is not None:
            self.mask = np.asarray(self.mask)
            if self.mask.ndim != 2 or self.mask.dtype != bool:
                bad("mask", "must be None or a 2-D bool array")
        if self.reference_uv is not None:
            ref = np.asarray(self.reference_uv, dtype=object).ravel()
            try:
                ref = tuple(float(x) for x in ref)
            except (TypeError, ValueError):
                ref = ()
            if len(ref) != 2 or not all(math.isfinite(x) for x in ref):
                bad("reference_uv", "must be None or two finite numbers (u, v) in pixels")
            self.reference_uv = ref
        if not isinstance(self.use_reference, (bool, np.bool_)):
            bad("use_reference", "must be true or false")
        self.use_reference = bool(self.use_reference)
        if self.use_reference and self.reference_uv is None:
            bad("reference_uv", "is needed when use_reference is set")

    def __eq__(self, other):
        return isinstance(other, DetectSettings) and self.to_dict() == other.to_dict()

    def to_dict(self) -> dict:
        """JSON-able dict; the mask is run-length encoded (see :func:`mask_to_rle`)."""
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["mask"] = None if self.mask is None else mask_to_rle(self.mask)
        d["reference_uv"] = None if self.reference_uv is None else list(self.reference_uv)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "DetectSettings":
        """Inverse of :meth:`to_dict`; unknown keys and bad values raise ArmcapError."""
        if not isinstance(d, dict):
            raise ArmcapError("detection settings must be a mapping")
        unknown = sorted(set(d) - {f.name for f in fields(cls)})
        if unknown:
            raise ArmcapError(f"unknown detection setting(s): {', '.join(unknown)}")
        d = dict(d)
        if d.get("mask") is not None:
            d["mask"] = rle_to_mask(d["mask"])
        return cls(**d)


def mask_to_rle(mask: np.ndarray) -> dict:
    """``{"shape": [H, W], "runs": [...]}``: lengths of alternating False/True runs (C order, False first)."""
    flat = np.concatenate([[False], np.asarray(mask, bool).ravel()])   # so the first run is False
    bounds = np.concatenate([np.flatnonzero(flat[1:] != flat[:-1]), [flat.size - 1]])
    return {"shape": list(mask.shape), "runs": np.diff(bounds, prepend=0).tolist()}


def rle_to_mask(rle: dict) -> np.ndarray:
    try:
        shape = tuple(int(s) for s in rle["shape"])
        runs = np.asarray(rle["runs"], dtype=np.int64)
    except (KeyError, TypeError, ValueError):
        raise ArmcapError("detection setting 'mask': expected {'shape': [H, W], 'runs': [...]}") from None
    if len(shape) != 2 or runs.sum() != shape[0] * shape[1] or (runs < 0).any():
        raise ArmcapError("detection setting 'mask': run lengths do not add up to the mask shape")
    vals = np.arange(runs.size) % 2 == 1
    return np.repeat(vals, runs).reshape(shape)


# --------------------------------------------------------------------------- result
@dataclass
class Detections:
    """Markers found in one frame; every array is ``(N,)``.

    ``u``, ``v``: centre in pixels (float64), already corrected by
    ``reference_shift`` when the reference correction was used.
    ``area``: white pixels; ``roundness``: minor/major axis ratio from second
    moments (1 = round); ``peak``/``mean``: grey levels over the blob;
    ``at_border``: the blob touches the image edge (its centre is biased).
    ``reference_shift``: ``(du, dv)`` subtracted (0, 0 when not used; NaN when
    the reference marker was not found - then nothing was subtracted).
    ``rejected``: counts of blobs dropped, by reason.
    """

    u: np.ndarray
    v: np.ndarray
    area: np.ndarray
    roundness: np.ndarray
    peak: np.ndarray
    mean: np.ndarray
    at_border: np.ndarray
    method: str = "modern"
    reference_shift: tuple[float, float] = (0.0, 0.0)
    rejected: dict = field(default_factory=dict)

    _ARRAYS = ("u", "v", "area", "roundness", "peak", "mean", "at_border")

    @classmethod
    def empty(cls, method="modern", rejected=None) -> "Detections":
        return cls.from_rows(np.zeros((0, 7)), method, rejected)

    @classmethod
    def from_rows(cls, rows, method, rejected=None) -> "Detections":
        """From ``(N, 7)`` rows of u, v, area, roundness, peak, mean, at_border."""
        a = np.asarray(rows, dtype=float).reshape(-1, 7)
        return cls(*(a[:, i].copy() for i in range(6)), a[:, 6].astype(bool),
                   method=method, rejected=dict(rejected or {}))

    def __len__(self) -> int:
        return int(self.u.size)

    def as_uv(self) -> np.ndarray:
        """``(N, 2)`` float64 array of ``(u, v)`` pixels."""
        return np.column_stack([self.u, self.v]).astype(float).reshape(-1, 2)

    def subset(self, keep) -> "Detections":
        return Detections(*(getattr(self, a)[keep] for a in self._ARRAYS), method=self.method,
                          reference_shift=self.reference_shift, rejected=dict(self.rejected))

    def sorted_by_row(self) -> "Detections":
        """Ordered by ``v`` then ``u`` (the thesis's order)."""
        return self.subset(np.lexsort((self.u, self.v)))


def reject_blobs(rej: dict, reason: str, n: int = 1):
    if n:
        rej[reason] = rej.get(reason, 0) + int(n)


def check_image(image) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim != 2:
        raise ArmcapError(f"marker detection needs a grey (H, W) image, got shape {img.shape}")
    if img.dtype != np.uint8:
        raise ArmcapError(f"marker detection needs a uint8 image, got {img.dtype}")
    if img.size == 0:
        raise ArmcapError(f"marker detection got an empty image (shape {img.shape})")
    return np.ascontiguousarray(img)


def check_mask(settings: DetectSettings, shape) -> np.ndarray | None:
    if settings.mask is not None and settings.mask.shape != tuple(shape):
        raise ArmcapError(f"detection setting 'mask': shape {settings.mask.shape} does not match "
                          f"the frame {tuple(shape)}")
    return settings.mask


def background_kernel(settings: DetectSettings) -> int:
    """Side (px, odd) of the square of the local-background top-hat: ``background_px``
    when set, else 1.5 times the diameter of the largest marker ``max_area``
    allows plus 2 px (a marker and its halo of blur never fit in the square,
    so they never count as background), between 5 and 151."""
    if settings.background_px:
        return int(settings.background_px) | 1
    d = 2 * math.sqrt(settings.max_area / math.pi)
    return min(max(int(math.ceil(1.5 * d)) + 2, 5), 151) | 1


def contrast_image(img: np.ndarray, settings: DetectSettings) -> np.ndarray:
    """The image the threshold applies to: ``img`` itself for the global
    threshold, its white top-hat (grey above the local background) for
    ``background="local"``.  ``img`` (H, W) uint8; returns (H, W) uint8."""
    if settings.background == "global":
        return img
    import cv2
    k = background_kernel(settings)
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))
    return cv2.morphologyEx(img, cv2.MORPH_TOPHAT, kernel, borderType=cv2.BORDER_REPLICATE)


def binary_mask(img, settings, mask) -> np.ndarray:
    b = (img >= settings.threshold).view(np.uint8)
    if mask is not None:
        b = b & mask.view(np.uint8)
    return b


def axis_ratio(cxx, cyy, cxy):
    """Minor/major axis ratio (0..1) from the pixel-coordinate covariance (arrays ok).

    1/12 px² is added for each pixel's own extent, so a one-pixel-wide line of
    length L has ratio 1/L and a single pixel has ratio 1.
    """
    with np.errstate(invalid="ignore", divide="ignore"):
        cxx, cyy = cxx + 1 / 12, cyy + 1 / 12
        tr, det = cxx + cyy, cxx * cyy - cxy * cxy
        disc = np.sqrt(np.maximum(tr * tr / 4 - det, 0))
        return np.sqrt(np.maximum(tr / 2 - disc, 0) / (tr / 2 + disc))


# --------------------------------------------------------------------------- merging
def clusters(uv: np.ndarray, radius: float) -> np.ndarray:
    """Label (N,) of single-linkage clusters of points closer than ``radius``."""
    n = len(uv)
    if n < 2 or radius <= 0:
        return np.arange(n)
    if n <= 64:                                  # small: usually nothing to merge
        d2 = ((uv[:, None, :] - uv[None, :, :]) ** 2).sum(-1)
        d2[np.diag_indices(n)] = np.inf
        if d2.min() >= radius * radius:
            return np.arange(n)
    pairs = cKDTree(uv).query_pairs(radius, output_type="ndarray")
    pairs = pairs[np.hypot(*(uv[pairs[:, 0]] - uv[pairs[:, 1]]).T) < radius]
    if len(pairs) == 0:
        return np.arange(n)
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(g, directed=False)[1]
