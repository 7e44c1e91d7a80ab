"""Does a calibration fit the trial it is used for?  Plain warnings, no Qt.

A calibration is valid for the camera set-up of the day it was made and for
images of the size it was made from.  :func:`calibration_warnings_for_trial`
says when a trial breaks either (it warns; it does not refuse - the operator
may know the cameras were not touched).
"""
from __future__ import annotations

import datetime as _dt

from app.core.calibration import Calibration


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
