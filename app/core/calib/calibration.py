"""A camera's calibration: the model, its parameters, the evidence, the file.

``calibrate()`` solves a control set with the chosen model and gathers what
an operator checks: every point's residual, the RMS, the leave-one-out
analysis, the condition of the system and the recovered camera pose.  A
:class:`Calibration` saves to / loads from JSON and says which model it is;
reconstruction honours that model through :meth:`Calibration.correct`.
"""
from __future__ import annotations

import datetime as _dt
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app import __version__
from app.core.calib import dlt
from app.core.calib.distortion import ALL_TERMS, Distortion, fit_distortion
from app.core.errors import ArmcapError, CalibrationError, InputFileError
from app.core.files.atomic import atomic_write_text

SCHEMA_VERSION = 1
MODELS = ("dlt11", "distortion")


@dataclass
class Calibration:
    """One camera's calibration.

    ``L`` (11,) maps object units (``units``, mm by default) to pixels.
    ``distortion`` is None for the plain DLT-11.
    """
    L: np.ndarray
    model: str = "dlt11"
    distortion: Distortion | None = None
    units: str = "mm"
    image_size: tuple[int, int] | None = None     # (width, height) pixels
    point_names: list[str] = field(default_factory=list)
    xyz: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    uv: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    residuals_uv: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    rms_px: float = float("nan")
    condition: float = float("nan")
    loo: dlt.LeaveOneOut | None = None
    created: str = ""
    software: str = f"armcap {__version__}"
    camera_name: str = ""
    warnings: list[str] = field(default_factory=list)
    imported: dict = field(default_factory=dict)   # where an imported calibration came from (calib.imports)
    #: a marker fixed in the room seen by this camera: ``{"uv_px": [u, v], "image", "set"}`` (its place in
    #: the view at calibration, for the capture station's "camera was bumped" check), or None
    reference_marker: dict | None = None

    # -- projection ----------------------------------------------------
    def correct(self, uv_observed: np.ndarray) -> np.ndarray:
        """Observed pixels (…, 2) -> pixels that obey the linear DLT."""
        if self.distortion is None:
            return np.asarray(uv_observed, dtype=float)
        return self.distortion.correct(uv_observed)

    def project(self, xyz: np.ndarray) -> np.ndarray:
        """Object points (…, 3) -> observed pixels (…, 2), distortion included."""
        ideal = dlt.project_ideal(self.L, xyz)
        if self.distortion is None:
            return ideal
        return self.distortion.distort(ideal)

    @property
    def pose(self) -> dlt.CameraPose:
        return dlt.camera_pose(self.L)

    @property
    def residual_px(self) -> np.ndarray:
        return np.sqrt(np.sum(np.asarray(self.residuals_uv) ** 2, axis=1))

    @property
    def n_parameters(self) -> int:
        return 11 + (len(self.distortion.terms) if self.distortion else 0)

    # -- reports ---------------------------------------------------------
    def report(self) -> str:
        """Plain-text table an operator reads: residuals, RMS, LOO, pose."""
        lines = [f"model: {self.model_label}   units: {self.units}   points: {len(self.point_names)}"]
        lines.append(f"{'point':>10} {'du_px':>9} {'dv_px':>9} {'resid_px':>9} {'loo_px':>9} {'rms_wo_px':>10}")
        for i, n in enumerate(self.point_names):
            du, dv = self.residuals_uv[i]
            lo = self.loo.residual_px[i] if self.loo is not None else float("nan")
            rw = self.loo.rms_without_px[i] if self.loo is not None else float("nan")
            lines.append(f"{n:>10} {du:9.3f} {dv:9.3f} {math.hypot(du, dv):9.3f} {lo:9.3f} {rw:10.3f}")
        lines.append(f"RMS reprojection error: {self.rms_px:.4f} px")
        lines.append(f"condition of the normalised system: {self.condition:.3g}")
        if self.loo is not None:
            if self.loo.reason:
                lines.append(f"leave-one-out: {self.loo.reason}")
            else:
                best = self.loo.best_removal
                if best is not None:
                    i = self.point_names.index(best)
                    lines.append(f"leave-one-out: removing '{best}' lowers the RMS most "
                                 f"({self.rms_px:.4f} -> {self.loo.rms_without_px[i]:.4f} px); "
                                 f"mean left-out residual {np.nanmean(self.loo.residual_px):.4f} px")
        p = self.pose
        lines.append("camera position ({}): {:.2f} {:.2f} {:.2f}".format(self.units, *p.position))
        lines.append("optical axis (unit): {:.4f} {:.4f} {:.4f}".format(*p.rotation[2]))
        lines.append("principal distance: {:.2f} px (u), {:.2f} px (v); principal point: {:.2f}, {:.2f} px".format(
            *p.principal_distance_px, *p.principal_point_px))
        if self.distortion is not None:
            lines.append("distortion: " + ", ".join(f"{t}={self.distortion.coefficients.get(t, 0):.6g}"
                                                    for t in self.distortion.terms))
        for w in self.warnings:
            lines.append(f"warning: {w}")
        return "\n".join(lines)

    @property
    def model_label(self) -> str:
        if self.distortion is None:
            return "DLT-11 (no lens distortion)"
        return f"DLT-11 + distortion ({', '.join(self.distortion.terms)})"

    # -- files -------------------------------------------------------------
    def to_dict(self) -> dict:
        pose = self.pose
        return {
            "schema_version": SCHEMA_VERSION,
            "kind": "armcap.calibration",
            "model": self.model,
            "model_label": self.model_label,
            "camera_name": self.camera_name,
            "L": [float(x) for x in self.L],
            "L_convention": "u=(L1X+L2Y+L3Z+L4)/(L9X+L10Y+L11Z+1), v=(L5X+L6Y+L7Z+L8)/(...); "
                            "u = column right, v = row down, pixels",
            "distortion": self.distortion.to_dict() if self.distortion else None,
            "units": self.units,
            "image_size": list(self.image_size) if self.image_size else None,
            "points": [
                {"name": n, "xyz": [float(c) for c in self.xyz[i]], "uv_px": [float(c) for c in self.uv[i]],
                 "residual_uv_px": [float(c) for c in self.residuals_uv[i]]}
                for i, n in enumerate(self.point_names)
            ],
            "rms_px": float(self.rms_px),
            "condition": float(self.condition),
            "leave_one_out": self.loo.to_dict() if self.loo else None,
            "camera": pose.to_dict(),
            "warnings": list(self.warnings),
            "imported": self.imported or None,
            "reference_marker": self.reference_marker,
            "created": self.created,
            "software": self.software,
        }

    @classmethod
    def from_dict(cls, d: dict, source="calibration") -> "Calibration":
        try:
            version = int(d.get("schema_version", 0))
            if version > SCHEMA_VERSION:
                raise InputFileError(
                    f"written by a newer armcap (schema {version}; this one reads up to {SCHEMA_VERSION})", source)
            if d.get("kind") != "armcap.calibration":
                raise InputFileError("not an armcap calibration file (no kind 'armcap.calibration')", source)
            L = np.asarray(d["L"], dtype=float)
            if L.shape != (11,) or not np.all(np.isfinite(L)):
                raise InputFileError("'L' must hold 11 finite numbers", source)
            pts = d.get("points", [])
            loo = d.get("leave_one_out")
            cal = cls(
                L=L,
                model=d.get("model", "dlt11"),
                distortion=Distortion.from_dict(d["distortion"]) if d.get("distortion") else None,
                units=d.get("units", "mm"),
                image_size=tuple(d["image_size"]) if d.get("image_size") else None,
                point_names=[p["name"] for p in pts],
                xyz=np.array([p["xyz"] for p in pts], dtype=float).reshape(-1, 3),
                uv=np.array([p["uv_px"] for p in pts], dtype=float).reshape(-1, 2),
                residuals_uv=np.array([p.get("residual_uv_px", [np.nan, np.nan]) for p in pts],
                                      dtype=float).reshape(-1, 2),
                rms_px=float(d.get("rms_px", float("nan"))),
                condition=float(d.get("condition", float("nan"))),
                created=d.get("created", ""),
                software=d.get("software", ""),
                camera_name=d.get("camera_name", ""),
                warnings=list(d.get("warnings", [])),
                imported=dict(d.get("imported") or {}),
                reference_marker=_reference_marker(d.get("reference_marker"), source),
            )
            if loo:
                cal.loo = dlt.LeaveOneOut(
                    names=list(loo["names"]),
                    residual_px=np.array([np.nan if x is None else x for x in loo["residual_px"]], float),
                    rms_without_px=np.array([np.nan if x is None else x for x in loo["rms_without_px"]], float),
                    reason=loo.get("reason", ""))
            if cal.model not in MODELS:
                raise InputFileError(f"unknown calibration model '{cal.model}' (known: {', '.join(MODELS)})", source)
            return cal
        except ArmcapError:
            raise
        except (KeyError, TypeError, ValueError) as err:
            raise InputFileError(f"malformed calibration file ({type(err).__name__}: {err})", source) from None

    def save(self, path) -> None:
        atomic_write_text(path, json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def load(cls, path) -> "Calibration":
        from app.core.files.jsonio import read_json
        path = Path(path)
        return cls.from_dict(read_json(path, "calibration"), source=path)


def _reference_marker(d, source) -> dict | None:
    """The file's ``reference_marker`` checked: None, or ``uv_px`` two finite pixels."""
    if d is None:
        return None
    uv = d.get("uv_px") if isinstance(d, dict) else None
    if not (isinstance(uv, list) and len(uv) == 2 and all(isinstance(x, (int, float)) and math.isfinite(x) for x in uv)):
        raise InputFileError("'reference_marker' must be null or {\"uv_px\": [u, v]} (two finite pixels)", source)
    return dict(d)


# --------------------------------------------------------------------------
def _fit(xyz, uv, model, terms, image_size):
    """One fit -> (L, distortion|None, condition)."""
    lin = dlt.solve_dlt11(xyz, uv)
    if model == "dlt11":
        return lin.L, None, lin.condition
    # Distortion centre: the image centre when the size is known (an 8-point
    # DLT's principal point can lie far off), else the control points' centroid.
    if image_size:
        centre = (0.5 * (image_size[0] - 1), 0.5 * (image_size[1] - 1))
        scale = 0.5 * math.hypot(*image_size)
    else:
        centre = tuple(uv.mean(axis=0))
        scale = float(np.max(np.hypot(uv[:, 0] - centre[0], uv[:, 1] - centre[1])))
    L, dist = fit_distortion(xyz, uv, lin.L, terms, centre, scale)
    return L, dist, lin.condition


def _residuals(L, dist, xyz, uv):
    """Observed-space residuals (projected − observed), pixels (n, 2)."""
    ideal = dlt.project_ideal(L, xyz)
    proj = ideal if dist is None else dist.distort(ideal)
    return proj - uv


def calibrate(names, xyz, uv, model: str = "dlt11", terms=ALL_TERMS, image_size=None,
              units: str = "mm", camera_name: str = "", leave_one_out: bool = True) -> Calibration:
    """Solve one camera from its control points.

    ``xyz`` (n, 3) in ``units``; ``uv`` (n, 2) pixels; ``model`` 'dlt11' or
    'distortion' (with ``terms`` from k1, k2, k3, p1, p2).  Refuses with a
    :class:`CalibrationError` naming the reason; adds warnings (no
    redundancy, large residuals) that do not stop the solve.
    """
    if model not in MODELS:
        raise CalibrationError(f"unknown model '{model}'; choose dlt11 or distortion")
    names = [str(n) for n in names]
    xyz = np.asarray(xyz, dtype=float)
    uv = np.asarray(uv, dtype=float)
    terms = tuple(terms)
    n_params = 11 + (len(terms) if model == "distortion" else 0)
    min_points = max(dlt.MIN_POINTS, math.ceil(n_params / 2))
    dlt.validate_control_set(names, xyz, uv, min_points=min_points)
    warnings: list[str] = []
    if 2 * len(names) == n_params:
        warnings.append(f"{len(names)} points give exactly {n_params} equations for {n_params} unknowns: "
                        "the fit has no redundancy (residuals are zero by construction); trust the "
                        "leave-one-out figures")
    L, dist, cond = _fit(xyz, uv, model, terms, image_size)
    res = _residuals(L, dist, xyz, uv)
    r_rms = dlt.rms(res)
    per = np.hypot(res[:, 0], res[:, 1])
    if len(per) and r_rms > 0 and per.max() > 3 * r_rms and per.max() > 1.0:
        worst = names[int(per.argmax())]
        warnings.append(f"point '{worst}' has a residual of {per.max():.2f} px, over 3× the RMS: "
                        "a mis-typed coordinate or a wrong marker assignment is the likely cause")
    if cond > 1e6:
        warnings.append(f"the system is badly conditioned (condition {cond:.3g}); spread the points more")
    pose = dlt.camera_pose(L)
    w = L[8] * xyz[:, 0] + L[9] * xyz[:, 1] + L[10] * xyz[:, 2] + 1.0
    depth_sign = np.sign(w) * np.sign(np.linalg.det(dlt.L_to_P(L)[:, :3]))
    if np.any(depth_sign < 0):
        warnings.append("some control points lie behind the recovered camera; check the point assignment")
    cal = Calibration(
        L=L, model=model, distortion=dist, units=units,
        image_size=tuple(int(x) for x in image_size) if image_size else None,
        point_names=names, xyz=xyz.copy(), uv=uv.copy(), residuals_uv=res, rms_px=r_rms,
        condition=cond, created=_dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        camera_name=camera_name, warnings=warnings)
    del pose
    if leave_one_out:
        cal.loo = _leave_one_out(names, xyz, uv, model, terms, image_size, min_points)
    return cal


def _leave_one_out(names, xyz, uv, model, terms, image_size, min_points) -> dlt.LeaveOneOut:
    n = len(names)
    resid = np.full(n, np.nan)
    rms_wo = np.full(n, np.nan)
    if n - 1 < min_points:
        return dlt.LeaveOneOut(list(names), resid, rms_wo,
                               reason=f"needs at least {min_points + 1} points (has {n})")
    reasons = []
    for i in range(n):
        keep = np.arange(n) != i
        try:
            L, dist, _ = _fit(xyz[keep], uv[keep], model, terms, image_size)
        except CalibrationError as err:
            reasons.append(f"without '{names[i]}': {err}")
            continue
        r_all = _residuals(L, dist, xyz, uv)
        resid[i] = float(np.hypot(*r_all[i]))
        rms_wo[i] = dlt.rms(r_all[keep])
    return dlt.LeaveOneOut(list(names), resid, rms_wo, reason="; ".join(reasons))
