"""Study tables: range and arc of each rotation per trial, per subject × task,
mean and SD over subjects, performance time, the study-wide required range
and arc, the normal range of motion beside them, and the 5–6 ruler error
(SPEC §7; thesis Tables 2.1, 4.1–4.3, 4.6, 4.8, 4.9, Appendix C).

Angles are degrees; "arc" = max − min over the trial's task period.  For
forearm rotation (elbow ψ − 90°) the thesis reports magnitudes: pronation =
max(ψ − 90°, 0), supination = max(90° − ψ, 0) over the trial.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from app.core.kinematics.angles import CLINICAL, THESIS_COLUMNS, JointAngles

#: Normal range of motion of the arm joints (thesis Table 2.1, Boone & Azen
#: 1979; adduction from AAOS, no SD): column -> (positive limit, its SD,
#: negative limit, its SD), degrees of the clinical value (angle − offset).
NORMAL_ROM = {
    "shoulder_phi": (166.7, 4.7, 62.3, 9.5),       # flexion / extension
    "shoulder_theta": (50.0, 0.0, 182.0, 7.0),     # adduction / abduction
    "shoulder_psi": (68.8, 4.6, 103.7, 8.5),       # inward / outward rotation
    "elbow_phi": (142.9, 5.6, 0.6, 3.1),           # flexion / extension
    "elbow_psi": (75.8, 5.1, 82.1, 3.8),           # pronation / supination (ψ − 90°)
    "wrist_phi": (76.4, 6.3, 74.9, 6.4),           # flexion / extension
    "wrist_theta": (36.0, 3.8, 21.5, 4.0),         # ulnar / radial deviation
}
#: Values beyond mean + this many SD of the normal range are flagged.
ROM_SD = 2.0


def normal_limits(column: str) -> tuple[float, float] | None:
    """(lowest, highest) plausible clinical value of a thesis column, or None."""
    if column not in NORMAL_ROM:
        return None
    pos, psd, neg, nsd = NORMAL_ROM[column]
    return (-(neg + ROM_SD * nsd), pos + ROM_SD * psd)


@dataclass
class RotationRange:
    column: str
    minimum: float
    maximum: float
    arc: float
    outside_normal: bool
    n_samples: int
    pronation: float | None = None       # elbow ψ only: max(ψ − 90, 0)
    supination: float | None = None      # elbow ψ only: max(90 − ψ, 0)

    def as_row(self) -> dict:
        pos, neg, _ = CLINICAL[self.column]
        return {"rotation": self.column, "positive_means": pos, "negative_means": neg,
                "min_deg": self.minimum, "max_deg": self.maximum, "arc_deg": self.arc,
                "pronation_deg": self.pronation, "supination_deg": self.supination,
                "outside_normal_rom": int(self.outside_normal), "n_samples": self.n_samples}


def trial_ranges(angles: JointAngles, start: int | None = None, end: int | None = None) -> list[RotationRange]:
    """Min, max and arc of each rotation over frames ``start..end`` (inclusive
    sample indices; None = whole take).  Gaps are skipped, never filled."""
    sl = slice(start, None if end is None else end + 1)
    out = []
    for j, col in enumerate(angles.columns):
        x = angles.values[sl, j]
        x = x[np.isfinite(x)]
        if not len(x):
            out.append(RotationRange(col, np.nan, np.nan, np.nan, False, 0))
            continue
        lo, hi = float(x.min()), float(x.max())
        off = CLINICAL[col][2]
        lim = normal_limits(col) if angles.convention == "thesis" else None
        outside = bool(lim is not None and (lo - off < lim[0] or hi - off > lim[1]))
        rr = RotationRange(col, lo, hi, hi - lo, outside, int(len(x)))
        if col in ("elbow_psi", "elbow_pronation"):
            rr.pronation = max(hi - 90.0, 0.0)
            rr.supination = max(90.0 - lo, 0.0)
        out.append(rr)
    return out


def ruler_error_percent(P: np.ndarray, known_mm: float) -> np.ndarray:
    """Per-frame error of the 5–6 distance, percent of its known length (F,).
    NaN where either marker is missing."""
    d = np.linalg.norm(P[:, 4, :] - P[:, 5, :], axis=-1)
    return (d - known_mm) / known_mm * 100.0


def ruler_summary(err_pct: np.ndarray) -> dict:
    e = err_pct[np.isfinite(err_pct)]
    if not len(e):
        return {"min_pct": np.nan, "max_pct": np.nan, "rms_pct": np.nan, "n": 0}
    return {"min_pct": float(e.min()), "max_pct": float(e.max()),
            "rms_pct": float(np.sqrt(np.mean(e ** 2))), "n": int(len(e))}


@dataclass
class TrialSummary:
    """What the study tables need from one processed trial."""
    subject: str
    task: str
    trial: str
    ranges: list[RotationRange]
    performance_s: float
    ranges_corrected: list[RotationRange] | None = None   # with the initial deviation subtracted
    ruler: dict = field(default_factory=dict)


def summarise_trial(subject: str, task: str, trial: str, angles: JointAngles, fps: float,
                    start: int | None = None, end: int | None = None,
                    corrected: JointAngles | None = None, P=None, ruler_mm: float | None = None,
                    frames=None) -> TrialSummary:
    """Ranges (raw and, if given, corrected), performance time and the ruler
    error over samples ``start..end`` (sample indices; whole take if unmarked).

    Performance time = (frame of ``end`` − frame of ``start``) / fps, with
    ``frames`` (S,) the samples' video frame numbers (default: consecutive,
    i.e. every frame processed)."""
    s = 0 if start is None else start
    e = angles.n_frames - 1 if end is None else end
    fr = np.arange(angles.n_frames) if frames is None else np.asarray(frames)
    ts = TrialSummary(subject, task, trial, trial_ranges(angles, start, end), float(fr[e] - fr[s]) / fps,
                      trial_ranges(corrected, start, end) if corrected is not None else None)
    if P is not None and ruler_mm:
        ts.ruler = ruler_summary(ruler_error_percent(np.asarray(P)[s:e + 1], ruler_mm))
    return ts


def _stat(values) -> tuple[float, float, int]:
    v = np.array([x for x in values if x is not None and np.isfinite(x)], float)
    if not len(v):
        return (np.nan, np.nan, 0)
    sd = float(v.std(ddof=1)) if len(v) > 1 else float("nan")
    return (float(v.mean()), sd, int(len(v)))


def subject_task_table(trials: list[TrialSummary], corrected: bool = False) -> list[dict]:
    """Per subject × task (Appendix C): each rotation's min, max and arc
    averaged over that subject's trials of the task."""
    rows = []
    keys = sorted({(t.subject, t.task) for t in trials})
    for subj, task in keys:
        group = [t for t in trials if t.subject == subj and t.task == task]
        for j, col in enumerate(_columns(group)):
            rr = [(_ranges(t, corrected))[j] for t in group]
            rows.append({"subject": subj, "task": task, "rotation": col, "n_trials": len(group),
                         "min_deg": _stat([r.minimum for r in rr])[0],
                         "max_deg": _stat([r.maximum for r in rr])[0],
                         "arc_deg": _stat([r.arc for r in rr])[0],
                         "outside_normal_rom": int(any(r.outside_normal for r in rr))})
    return rows


def task_table(trials: list[TrialSummary], corrected: bool = False) -> list[dict]:
    """Per task over subjects (Tables 4.1 / 4.2): mean and SD of each
    rotation's min, max and arc, subjects weighted equally."""
    per_subject = subject_task_table(trials, corrected)
    rows = []
    for task in sorted({r["task"] for r in per_subject}):
        sub = [r for r in per_subject if r["task"] == task]
        for col in dict.fromkeys(r["rotation"] for r in sub):
            g = [r for r in sub if r["rotation"] == col]
            row = {"task": task, "rotation": col, "n_subjects": len(g)}
            for q in ("min_deg", "max_deg", "arc_deg"):
                m, sd, _ = _stat([r[q] for r in g])
                row[f"{q}_mean"], row[f"{q}_sd"] = m, sd
            row["outside_normal_rom"] = int(any(r["outside_normal_rom"] for r in g))
            rows.append(row)
    return rows


def performance_table(trials: list[TrialSummary]) -> list[dict]:
    """Table 4.3: mean and SD of performance time per task (subject means first)."""
    rows = []
    for task in sorted({t.task for t in trials}):
        subj_means = []
        for subj in sorted({t.subject for t in trials if t.task == task}):
            subj_means.append(_stat([t.performance_s for t in trials if t.task == task and t.subject == subj])[0])
        m, sd, n = _stat(subj_means)
        rows.append({"task": task, "performance_s_mean": m, "performance_s_sd": sd, "n_subjects": n})
    return rows


def required_range(trials: list[TrialSummary], corrected: bool = False) -> list[dict]:
    """Table 4.9: over all tasks, the range each rotation needs (lowest mean
    minimum to highest mean maximum) and the largest mean arc."""
    tt = task_table(trials, corrected)
    rows = []
    for col in dict.fromkeys(r["rotation"] for r in tt):
        g = [r for r in tt if r["rotation"] == col]
        lo = _extreme([r["min_deg_mean"] for r in g], min)
        hi = _extreme([r["max_deg_mean"] for r in g], max)
        arc = _extreme([r["arc_deg_mean"] for r in g], max)
        pos, neg, off = CLINICAL[col]
        rows.append({"rotation": col, "positive_means": pos, "negative_means": neg,
                     "required_min_deg": float(lo), "required_max_deg": float(hi),
                     "required_arc_deg": float(arc), "clinical_offset_deg": off})
    return rows


def _extreme(values, pick) -> float:
    """``pick`` (min or max) of the finite values; NaN when no task measured it (e.g. wrist ψ,
    which the arm's marker set cannot measure) - never a warning."""
    v = [float(x) for x in values if x is not None and np.isfinite(x)]
    return float(pick(v)) if v else float("nan")


def _ranges(t: TrialSummary, corrected: bool) -> list[RotationRange]:
    if corrected:
        if t.ranges_corrected is None:
            from app.core.errors import ArmcapError
            raise ArmcapError(f"trial {t.subject}/{t.task}/{t.trial} has no standard-position take, "
                              "so no initial deviation to subtract")
        return t.ranges_corrected
    return t.ranges


def _columns(group: list[TrialSummary]) -> list[str]:
    return [r.column for r in group[0].ranges] if group else list(THESIS_COLUMNS)
