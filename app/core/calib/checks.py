"""Checks of calibration inputs and uses, no Qt.

:func:`check_control_set`: a control set as the operator types it (cell
texts, units, assigned markers) -> per-cell errors and warnings and the
first reason it cannot be solved yet (the calibration wizard shows them).

:func:`calibration_warnings_for_trial`: does a calibration fit the trial it
is used for?  A calibration is valid for the camera set-up of the day it was made and for
images of the size it was made from.  :func:`calibration_warnings_for_trial`
says when a trial breaks either (it warns; it does not refuse - the operator
may know the cameras were not touched).
"""
from __future__ import annotations

import datetime as _dt
import math
from dataclasses import dataclass, field

import numpy as np

from app.core.calib.calibration import Calibration


def _as_date(x, tz=None) -> _dt.date | None:
    """A date, datetime or ISO string -> calendar date (aware datetimes in ``tz``, else local time)."""
    if x is None or x == "":
        return None
    if isinstance(x, str):
        try:
            x = _dt.datetime.fromisoformat(x.strip().replace("Z", "+00:00"))
        except ValueError:
            try:
                x = _dt.date.fromisoformat(x.strip()[:10])
            except ValueError:
                return None
    if isinstance(x, _dt.datetime):
        if x.tzinfo is not None:
            x = x.astimezone(tz) if tz is not None else x.astimezone()
        return x.date()
    if isinstance(x, _dt.date):
        return x
    return None


def check_pixels_inside(names, uv, image_size, path) -> None:
    """Refuse control pixels outside a ``(width, height)`` image (pixel centres from 0; a point may lie
    up to half a pixel beyond the outer centres), naming every such row: a calibration solved from them
    is of another image (or the columns are not pixels)."""
    from app.core.errors import InputFileError

    w, h = (int(v) for v in image_size)
    uv = np.asarray(uv, float).reshape(-1, 2)
    out = ~((uv[:, 0] >= -0.5) & (uv[:, 0] <= w - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= h - 0.5))
    if not out.any():
        return
    bad = [f"{names[i]} (u {uv[i, 0]:g}, v {uv[i, 1]:g})" for i in np.flatnonzero(out)]
    shown = ", ".join(bad[:6]) + (f" and {len(bad) - 6} more" if len(bad) > 6 else "")
    raise InputFileError(f"{len(bad)} of the {len(uv)} control pixels lie outside the {w}x{h} image: rows {shown}; "
                         "give the pixels of this image (u = column 0..width-1, v = row 0..height-1) or its real "
                         "--image-size", path)


def calibration_warnings_for_trial(cal: Calibration, video_size=None, trial_date=None) -> list[str]:
    """Warnings (possibly none) for using ``cal`` on a trial.

    ``video_size``: the trial video's ``(width, height)`` pixels (None = not
    checked).  ``trial_date``: when the trial was recorded (date, datetime
    or ISO string; None = not checked).  The calibration's ``created`` time
    is compared as a calendar date in the trial's time zone when the trial
    time is aware, else in local time.
    """
    out: list[str] = []
    name = f"calibration '{cal.camera_name}'" if cal.camera_name else "the calibration"
    if video_size is not None:
        vw, vh = (int(v) for v in video_size)
        if cal.image_size is None:
            out.append(f"{name} does not record the size of its calibration image; cannot check it "
                       f"against the {vw}x{vh} video")
        else:
            cw, ch = (int(v) for v in cal.image_size)
            if (cw, ch) != (vw, vh):
                out.append(f"{name} was made from a {cw}x{ch} image but the trial video is {vw}x{vh}: "
                           "pixel coordinates do not match; calibrate from an image of this camera at "
                           "the video's size")
    if trial_date is not None:
        tz = trial_date.tzinfo if isinstance(trial_date, _dt.datetime) else None
        t = _as_date(trial_date, tz)
        c = _as_date(cal.created, tz)
        if t is None:
            out.append(f"the trial date '{trial_date}' is not a date; cannot check {name}'s date")
        elif c is None:
            out.append(f"{name} has no creation date; cannot check it was made on the day of the trial ({t})")
        elif c != t:
            days = (t - c).days
            when = f"{abs(days)} day{'s' if abs(days) != 1 else ''} {'before' if days > 0 else 'after'}"
            out.append(f"{name} was made on {c}, {when} the trial ({t}); cameras moved between days "
                       "invalidate a calibration - recalibrate unless the set-up was untouched")
    return out


# --------------------------------------------------------------------------- a control set being typed in
#: A coordinate farther than this many frame sizes from the origin is questioned.
FAR_FACTOR = 2.0
#: An assigned centroid this close (px) to a current detection is that detection.
ASSIGN_SNAP_PX = 3.0
COORDS = ("X", "Y", "Z")


@dataclass
class ControlRow:
    """One control point as the operator typed it: cell texts, and the assigned
    marker's centroid ``uv`` (pixels) or None."""
    name: str = ""
    X: str = ""
    Y: str = ""
    Z: str = ""
    uv: tuple[float, float] | None = None


@dataclass
class CellIssue:
    row: int
    field: str            # name, X, Y, Z or uv
    level: str            # "error" (blocks the solve) or "warning"
    message: str


@dataclass
class ControlSetCheck:
    """What :func:`check_control_set` found.  ``reason`` is empty when the set can be solved."""
    issues: list[CellIssue] = field(default_factory=list)
    names: list[str] = field(default_factory=list)
    xyz_mm: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    uv: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    unassigned: list[int] = field(default_factory=list)
    duplicates: list[list[int]] = field(default_factory=list)
    reason: str = ""

    @property
    def ok(self) -> bool:
        return not self.reason

    def cell(self, row: int, fld: str) -> CellIssue | None:
        """The worst issue of one cell (errors before warnings), or None."""
        hits = [i for i in self.issues if i.row == row and i.field == fld]
        hits.sort(key=lambda i: i.level != "error")
        return hits[0] if hits else None

    def status_line(self) -> str:
        n = len(self.names)
        parts = [f"{n - len(self.unassigned)} of {n} points assigned"]
        if self.unassigned:
            parts.append("unassigned: " + ", ".join(self.names[i] or f"row {i + 1}" for i in self.unassigned))
        for grp in self.duplicates:
            parts.append("same marker: " + " and ".join(self.names[i] or f"row {i + 1}" for i in grp))
        return "; ".join(parts)


def parse_coordinate(text: str) -> tuple[float | None, str | None]:
    """A typed coordinate -> ``(value, None)`` or ``(None, reason)``.

    The file policy of :func:`app.core.files.tables.parse_float` applies: an
    empty cell is missing (not 0), a comma decimal is refused with the reason,
    text is not a number.
    """
    from app.core.errors import InputFileError
    from app.core.files.tables import parse_float
    if text is None or str(text).strip() == "":
        return None, "empty cell: type the coordinate (an empty cell is not 0)"
    try:
        v = parse_float(str(text), None, None, None)
    except InputFileError as err:
        return None, err.reason
    if not math.isfinite(v):
        return None, f"'{text}' is not a finite number"
    return v, None


def check_control_set(rows, units: str | None, frame_size: float | None = None, detections=None,
                      model: str = "dlt11", terms=()) -> ControlSetCheck:
    """Validate a typed control set; say the first reason it cannot be solved.

    ``rows``: :class:`ControlRow` list; ``units``: mm, cm or m (None = not
    chosen: refused); ``frame_size``: the calibration frame's largest size in
    ``units`` (coordinates beyond :data:`FAR_FACTOR` times it are questioned);
    ``detections (N, 2)``: the markers currently detected (an assigned point
    must still be one of them, within :data:`ASSIGN_SNAP_PX`, and takes its
    current centroid).  ``model``/``terms`` set the minimum number of points.
    """
    from app.core.calib import dlt
    from app.core.errors import CalibrationError
    from app.core.files.tables import UNIT_TO_MM
    rows = list(rows)
    out = ControlSetCheck(names=[r.name.strip() for r in rows])
    n = len(rows)
    xyz = np.full((n, 3), np.nan)
    uv = np.full((n, 2), np.nan)
    det = None if detections is None else np.asarray(detections, float).reshape(-1, 2)
    reasons: list[str] = []
    if units not in UNIT_TO_MM:
        reasons.append("choose the units of X, Y, Z (mm, cm or m)")
    seen: dict[str, int] = {}
    for i, r in enumerate(rows):
        label = f"row {i + 1}" + (f" ('{out.names[i]}')" if out.names[i] else "")
        if not out.names[i]:
            out.issues.append(CellIssue(i, "name", "error", "empty point name"))
            reasons.append(f"{label}: empty point name")
        elif out.names[i] in seen:
            msg = f"name '{out.names[i]}' also used in row {seen[out.names[i]] + 1}"
            out.issues.append(CellIssue(i, "name", "error", msg))
            reasons.append(f"{label}: {msg}")
        else:
            seen[out.names[i]] = i
        for k, c in enumerate(COORDS):
            v, why = parse_coordinate(getattr(r, c))
            if why:
                out.issues.append(CellIssue(i, c, "error", why))
                reasons.append(f"{label}, {c}: {why}")
                continue
            xyz[i, k] = v
            if frame_size and frame_size > 0 and abs(v) > FAR_FACTOR * frame_size:
                out.issues.append(CellIssue(
                    i, c, "warning", f"{c} = {v:g} {units or ''} lies far outside the stated "
                    f"{frame_size:g} {units or ''} frame: a typing or unit error?"))
        if r.uv is None:
            out.unassigned.append(i)
            continue
        p = np.asarray(r.uv, float)
        if det is not None:
            d = np.hypot(det[:, 0] - p[0], det[:, 1] - p[1]) if len(det) else np.zeros(0)
            if not d.size or d.min() > ASSIGN_SNAP_PX:
                msg = "the assigned marker is no longer detected (threshold or size limits changed)"
                out.issues.append(CellIssue(i, "uv", "error", msg))
                reasons.append(f"{label}: {msg}")
                continue
            p = det[int(np.argmin(d))]
        uv[i] = p
    for i in range(n):
        if i in out.unassigned or not np.isfinite(uv[i]).all():
            continue
        grp = [j for j in range(n) if j not in out.unassigned and np.isfinite(uv[j]).all()
               and np.hypot(*(uv[j] - uv[i])) < 0.5]
        if len(grp) > 1 and grp[0] == i:
            out.duplicates.append(grp)
            for j in grp:
                out.issues.append(CellIssue(j, "uv", "error", "marker assigned to more than one point"))
    if out.unassigned:
        reasons.append("no marker assigned to " + ", ".join(out.names[i] or f"row {i + 1}" for i in out.unassigned)
                       + " (select the row, click its marker)")
    for grp in out.duplicates:
        reasons.append(" and ".join(out.names[j] or f"row {j + 1}" for j in grp) + " are assigned the same marker")
    scale = UNIT_TO_MM.get(units or "", 1.0)
    out.xyz_mm, out.uv = xyz * scale, uv
    if not reasons:
        n_params = 11 + (len(tuple(terms)) if model == "distortion" else 0)
        try:
            dlt.validate_control_set(out.names, out.xyz_mm, out.uv, min_points=max(dlt.MIN_POINTS,
                                                                                  math.ceil(n_params / 2)))
        except CalibrationError as err:
            reasons.append(str(err))
    out.reason = reasons[0] if reasons else ""
    if len(reasons) > 1:
        out.reason += f" (and {len(reasons) - 1} more problem{'s' if len(reasons) > 2 else ''})"
    return out
