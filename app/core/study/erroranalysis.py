"""Error analysis of the measurement system (SPEC §7; thesis Tables 4.5–4.8).

* static error against points of known position (Table 4.5): the control
  points reconstructed from every camera's measured pixels, compared with
  their measured coordinates — per point ΔX, ΔY, ΔZ (measured − calculated,
  as the thesis tabulates), the distance, and percent of the field of view;
* the 5–6 ruler on a still take (Table 4.6) and during each task
  (Table 4.8): error of the marker 5–6 distance against its known length,
  percent (uses :func:`app.core.study.ranges.ruler_error_percent`);
* the spread of the angles when one still take is processed repeatedly
  (Table 4.7): SD and range (max − min) of each rotation.

All lengths in the calibrations' units (mm), angles in degrees.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from app.core.calib.triangulate import reconstruct
from app.core.errors import ArmcapError
from app.core.study.ranges import ruler_error_percent, ruler_summary

#: The thesis's field of view, mm (80 × 80 cm).
FIELD_MM = 800.0


@dataclass
class StaticError:
    """Table 4.5 for one control set.

    names (n,), measured (n, 3), calculated (n, 3) (NaN where fewer than two
    cameras saw the point), delta (n, 3) = measured − calculated,
    distance (n,) = |delta|, percent (n, 3) = delta / field × 100,
    distance_percent (n,), n_cameras (n,).
    """
    names: list[str]
    measured: np.ndarray
    calculated: np.ndarray
    delta: np.ndarray
    distance: np.ndarray
    percent: np.ndarray
    distance_percent: np.ndarray
    n_cameras: np.ndarray
    field_mm: float
    units: str = "mm"

    @property
    def max_percent(self) -> float:
        return float(np.nanmax(self.percent)) if np.isfinite(self.percent).any() else float("nan")

    @property
    def min_percent(self) -> float:
        return float(np.nanmin(self.percent)) if np.isfinite(self.percent).any() else float("nan")

    @property
    def rms_distance(self) -> float:
        d = self.distance[np.isfinite(self.distance)]
        return float(np.sqrt(np.mean(d ** 2))) if len(d) else float("nan")

    def rows(self) -> list[dict]:
        out = []
        for i, n in enumerate(self.names):
            out.append({"point": n,
                        "X_measured": self.measured[i, 0], "Y_measured": self.measured[i, 1],
                        "Z_measured": self.measured[i, 2],
                        "X_calculated": self.calculated[i, 0], "Y_calculated": self.calculated[i, 1],
                        "Z_calculated": self.calculated[i, 2],
                        "dX": self.delta[i, 0], "dY": self.delta[i, 1], "dZ": self.delta[i, 2],
                        "distance": self.distance[i],
                        "dX_pct": self.percent[i, 0], "dY_pct": self.percent[i, 1], "dZ_pct": self.percent[i, 2],
                        "distance_pct": self.distance_percent[i], "n_cameras": int(self.n_cameras[i])})
        return out


def static_error(calibrations, field_mm: float = FIELD_MM, names=None) -> StaticError:
    """Reconstruct each calibration's control points from all cameras' pixels.

    ``calibrations``: C ≥ 2 :class:`~app.core.calib.calibration.Calibration` whose
    control points (``point_names``, ``xyz``, ``uv``) are matched by name; a
    point needs measured pixels in at least two of them.  ``names`` limits
    the table to those points (e.g. test points left out of the calibration).
    """
    cals = list(calibrations)
    if len(cals) < 2:
        raise ArmcapError("the static error needs at least two calibrated cameras")
    units = {getattr(c, "units", "mm") for c in cals}
    if len(units) > 1:
        raise ArmcapError(f"calibrations use different units ({', '.join(sorted(units))})")
    order = list(names) if names is not None else list(dict.fromkeys(n for c in cals for n in c.point_names))
    xyz_known = {}
    for c in cals:
        for i, n in enumerate(c.point_names):
            xyz_known.setdefault(n, np.asarray(c.xyz[i], float))
    order = [n for n in order if n in xyz_known]
    if not order:
        raise ArmcapError("the calibrations hold no control points to check")
    uv = np.full((len(cals), 1, len(order), 2), np.nan)
    for k, c in enumerate(cals):
        for j, n in enumerate(order):
            if n in c.point_names:
                uv[k, 0, j] = c.uv[c.point_names.index(n)]
    rec = reconstruct(cals, uv)
    calc = rec.xyz[0]
    meas = np.array([xyz_known[n] for n in order])
    delta = meas - calc
    dist = np.linalg.norm(delta, axis=1)
    return StaticError(order, meas, calc, delta, dist, delta / field_mm * 100.0, dist / field_mm * 100.0,
                       rec.n_cameras[0].astype(int), field_mm, units.pop())


def ruler_window(P: np.ndarray, known_mm: float, start: int | None = None, end: int | None = None) -> dict:
    """Min / max / RMS percent error of the 5–6 distance over samples
    ``start..end`` (inclusive; None = all) plus the largest magnitude."""
    if not known_mm:
        raise ArmcapError("the 5–6 ruler length is not known (ruler_mm missing from trial.json)")
    err = ruler_error_percent(np.asarray(P, float), known_mm)
    err = err[slice(start, None if end is None else end + 1)]
    s = ruler_summary(err)
    e = err[np.isfinite(err)]
    s["max_abs_pct"] = float(np.abs(e).max()) if len(e) else float("nan")
    s["min_abs_pct"] = float(np.abs(e).min()) if len(e) else float("nan")
    return s


@dataclass
class AngleSpread:
    """Table 4.7: the spread of each rotation over repeated processing of one still take."""
    columns: list[str]
    sd: np.ndarray          # (K,) sample SD (ddof = 1)
    range: np.ndarray       # (K,) max − min, as the thesis tabulates
    mean: np.ndarray        # (K,)
    n: np.ndarray           # (K,) repetitions with a finite value


def repeat_spread(angle_sets, columns: list[str] | None = None) -> AngleSpread:
    """Spread of the angles of one still take processed several times.

    ``angle_sets``: a sequence of R results of the same still take — each a
    (K,) array, an (F, K) array (its frames are averaged first, a still take
    being still) or a :class:`~app.core.kinematics.angles.JointAngles` — or a single
    (R, K) array whose rows are the repetitions.
    """
    if isinstance(angle_sets, np.ndarray) and angle_sets.ndim == 2:
        reps = angle_sets.astype(float)
    else:
        rows = []
        for a in angle_sets:
            if hasattr(a, "values") and hasattr(a, "columns"):
                columns = columns or list(a.columns)
                a = a.values
            a = np.asarray(a, float)
            if a.ndim == 2:
                with np.errstate(invalid="ignore"):
                    a = np.nanmean(a, axis=0) if np.isfinite(a).any() else np.full(a.shape[1], np.nan)
            rows.append(a)
        if not rows:
            raise ArmcapError("no repetitions of the still take given")
        reps = np.vstack(rows)
    K = reps.shape[1]
    columns = list(columns) if columns is not None else [f"angle_{k + 1}" for k in range(K)]
    sd, rng, mean, n = (np.full(K, np.nan) for _ in range(4))
    for k in range(K):
        x = reps[:, k][np.isfinite(reps[:, k])]
        n[k] = len(x)
        if len(x):
            mean[k] = x.mean()
            rng[k] = x.max() - x.min()
        if len(x) > 1:
            sd[k] = x.std(ddof=1)
    return AngleSpread(columns, sd, rng, mean, n.astype(int))


def still_take_spread(angles) -> AngleSpread:
    """Table 4.7 from one still take's frames, each frame taken as one
    repetition (the thesis grabbed the same still image five times; every
    frame of a still take is such a fresh capture)."""
    vals = np.asarray(angles.values, float)
    return repeat_spread(vals[np.all(np.isfinite(vals), axis=1)], list(angles.columns))
