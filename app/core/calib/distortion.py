"""Lens distortion for the extended DLT (optional model, SPEC §2).

Brown–Conrady terms act as corrections of the *observed* pixel coordinates,
so that corrected pixels obey the plain 11-parameter DLT::

    ξ = (u − cu)/s,  η = (v − cv)/s,  r² = ξ² + η²
    Δξ = ξ (k1 r² + k2 r⁴ + k3 r⁶) + p1 (r² + 2ξ²) + 2 p2 ξ η
    Δη = η (k1 r² + k2 r⁴ + k3 r⁶) + p2 (r² + 2η²) + 2 p1 ξ η
    u_corrected = u + s Δξ,   v_corrected = v + s Δη

(cu, cv) is the principal point of the DLT-11 start and s a fixed scale
(half the image diagonal when the image size is known), both stored with the
calibration so that the correction is reproducible.  Because the correction
is explicit in the observed coordinates, reconstruction stays linear:
correct each camera's pixels, then solve SPEC §3.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ALL_TERMS = ("k1", "k2", "k3", "p1", "p2")


@dataclass
class Distortion:
    terms: tuple[str, ...]
    coefficients: dict[str, float]
    centre_px: tuple[float, float]
    scale_px: float

    def _coef(self, name: str) -> float:
        return float(self.coefficients.get(name, 0.0))

    def delta(self, uv: np.ndarray) -> np.ndarray:
        """Correction (…, 2) pixels to add to observed ``uv`` (…, 2)."""
        uv = np.asarray(uv, dtype=float)
        s = self.scale_px
        xi = (uv[..., 0] - self.centre_px[0]) / s
        eta = (uv[..., 1] - self.centre_px[1]) / s
        r2 = xi * xi + eta * eta
        k1, k2, k3 = self._coef("k1"), self._coef("k2"), self._coef("k3")
        p1, p2 = self._coef("p1"), self._coef("p2")
        radial = k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
        dxi = xi * radial + p1 * (r2 + 2 * xi * xi) + 2 * p2 * xi * eta
        deta = eta * radial + p2 * (r2 + 2 * eta * eta) + 2 * p1 * xi * eta
        return np.stack([dxi * s, deta * s], axis=-1)

    def correct(self, uv_observed: np.ndarray) -> np.ndarray:
        """Observed pixels -> ideal (DLT) pixels."""
        uv = np.asarray(uv_observed, dtype=float)
        return uv + self.delta(uv)

    def distort(self, uv_ideal: np.ndarray, iterations: int = 20) -> np.ndarray:
        """Ideal pixels -> observed pixels (inverse of :meth:`correct`, by
        fixed-point iteration; converges for any realistic lens)."""
        ideal = np.asarray(uv_ideal, dtype=float)
        uv = ideal.copy()
        with np.errstate(all="ignore"):  # a wild trial lens during fitting may diverge
            for _ in range(iterations):
                uv = ideal - self.delta(uv)
        return uv

    def to_dict(self) -> dict:
        return {
            "terms": list(self.terms),
            "coefficients": {t: float(self.coefficients.get(t, 0.0)) for t in self.terms},
            "centre_px": [float(c) for c in self.centre_px],
            "scale_px": float(self.scale_px),
            "form": "observed + correction (Brown-Conrady), normalised by scale_px",
        }

    @classmethod
    def from_dict(cls, d: dict) -> "Distortion":
        return cls(terms=tuple(d["terms"]), coefficients={k: float(v) for k, v in d["coefficients"].items()},
                   centre_px=tuple(d["centre_px"]), scale_px=float(d["scale_px"]))


def parse_terms(text: str | None) -> tuple[str, ...]:
    """'k1,k2,p1' -> ('k1', 'k2', 'p1'); None -> all five."""
    from app.core.errors import ArmcapError
    if text is None or text == "":
        return ALL_TERMS
    terms = tuple(t.strip().lower() for t in str(text).split(",") if t.strip())
    bad = [t for t in terms if t not in ALL_TERMS]
    if bad:
        raise ArmcapError(f"unknown distortion term(s) {', '.join(bad)}; choose from {', '.join(ALL_TERMS)}")
    return tuple(t for t in ALL_TERMS if t in terms)


def fit_distortion(xyz: np.ndarray, uv: np.ndarray, L0: np.ndarray, terms, centre_px, scale_px):
    """Refine L1..L11 together with the distortion ``terms`` by nonlinear
    least squares (scipy) of the observed-image residuals, starting from the
    DLT-11 solution ``L0``.

    Returns (L (11,), Distortion).  Residuals are in pixels.
    """
    from scipy.optimize import least_squares

    xyz = np.asarray(xyz, dtype=float)
    uv = np.asarray(uv, dtype=float)
    terms = tuple(terms)
    from app.core.calib.dlt import project_ideal

    # Scale L entries so that the optimiser sees comparable magnitudes.
    scale = np.where(np.abs(L0) > 0, np.abs(L0), 1.0)

    def unpack(p):
        L = p[:11] * scale
        dist = Distortion(terms, dict(zip(terms, p[11:])), tuple(centre_px), float(scale_px))
        return L, dist

    def fun(p):
        # Residuals in the observed image, where the operator sees them.
        L, dist = unpack(p)
        r = (dist.distort(project_ideal(L, xyz)) - uv).ravel()
        return np.nan_to_num(r, nan=1e6, posinf=1e6, neginf=-1e6)

    p0 = np.r_[L0 / scale, np.zeros(len(terms))]
    m, n = 2 * len(xyz), len(p0)
    method = "lm" if m >= n else "trf"
    sol = least_squares(fun, p0, method=method, x_scale="jac", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=2000)
    return unpack(sol.x)
