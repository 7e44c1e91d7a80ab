"""The study's tables as data, CSV and HTML (SPEC §7; thesis Tables 2.1,
4.1–4.3, 4.5–4.9 and Appendix C).

Every table is a :class:`ReportTable`: a display layout (rows of cells,
angles shown as their *clinical* value = angle − offset, so the elbow's ψ
appears as forearm rotation ψ − 90°, pronation +) for HTML and PDF, and a
long-form data layout for CSV that keeps the numbers exactly as
:mod:`app.core.study.ranges` computes them from the angle files (raw column values,
full precision, with the clinical offset given per row).  Values beyond the
normal range of motion (Table 2.1, mean + 2 SD) are flagged.

The numbers come from :mod:`app.core.study.ranges` and :mod:`app.core.study.erroranalysis`;
nothing here re-computes a range, a mean or an SD of its own.

The table object and the shared cell formatting are in :mod:`.report_table`,
the range-and-arc tables (Tables 2.1, 4.1–4.3, 4.9, Appendix C) in
:mod:`.tables_ranges`; this module holds the trial summaries, the error analysis tables (4.5–4.8) and the
calibration, sync and data quality tables.
"""
from __future__ import annotations

import numpy as np

from app.core.kinematics.angles import CONVENTION_TEXT
from app.core.report.report_table import JOINT_SYMBOL, ReportTable, fmt, task_label
from app.core.study import erroranalysis as ea
from app.core.study import ranges as study


# --------------------------------------------------------------------------
# trials -> summaries (app.core.study.ranges)
# --------------------------------------------------------------------------
def summarise(trial) -> study.TrialSummary:
    """A :class:`~app.core.formats.trial_folder.TrialData` -> :class:`study.TrialSummary`
    over the task window (trial.json start_frame..end_frame), raw and
    corrected, with the 5–6 ruler error.  Performance time is
    (end_frame − start_frame) / fps in camera frames."""
    s, e = trial.window()
    d = np.diff(trial.angle_frames)
    sample_rate = trial.fps / (float(np.median(d)) if len(d) else 1.0)
    ts = study.summarise_trial(trial.subject, trial.task, trial.trial, trial.angles, sample_rate, s, e,
                               corrected=trial.angles_corrected, P=trial.points_at_angle_frames(),
                               ruler_mm=trial.ruler_mm)
    ts.performance_s = trial.performance_s()
    return ts


def _convention(trials) -> str:
    convs = {t.angles.convention for t in trials}
    return "; ".join(CONVENTION_TEXT.get(c, c) for c in sorted(convs))


# --------------------------------------------------------------------------
# error analysis tables
# --------------------------------------------------------------------------
def static_error_table(calibrations, field_mm: float = ea.FIELD_MM) -> ReportTable:
    """Table 4.5 from the calibration's control points."""
    se = ea.static_error(calibrations, field_mm)
    rows = []
    for i, n in enumerate(se.names):
        rows.append([n, *[fmt(v, 1) for v in se.measured[i]], *[fmt(v, 1) for v in se.calculated[i]],
                     *[fmt(v, 2) for v in se.delta[i]], fmt(se.distance[i], 2),
                     fmt(float(np.nanmax(np.abs(se.percent[i]))) if np.isfinite(se.percent[i]).any() else np.nan, 3)])
    r = se.rows()
    header = list(r[0].keys()) if r else ["point"]
    return ReportTable(
        key="table_4_5_static_error", title="Table 4.5. Static error of the system (calibration markers)",
        columns=["point", "X", "Y", "Z", "X calc", "Y calc", "Z calc", "ΔX", "ΔY", "ΔZ", "|Δ|", "max |Δ| %"],
        rows=rows, units=se.units, data_header=header, data_rows=[list(d.values()) for d in r],
        notes=[f"Δ = measured − calculated (reconstructed from {len(list(calibrations))} cameras' pixels); "
               f"% of the {field_mm:g} {se.units} field of view",
               f"largest {fmt(se.max_percent, 3)} %, smallest {fmt(se.min_percent, 3)} %; "
               f"RMS distance {fmt(se.rms_distance, 2)} {se.units}",
               "the points are the calibration's own control points (an optimistic check; "
               "test points left out of the fit are a stricter one)"])


def _mean_sd_rows(values_by_col: list[list[float]], digits=2):
    out = []
    for label, fn in (("mean", np.mean), ("SD", lambda v: np.std(v, ddof=1) if len(v) > 1 else np.nan)):
        line = [label]
        for v in values_by_col:
            v = np.array([x for x in v if x is not None and np.isfinite(x)], float)
            line.append(fmt(fn(v), digits) if len(v) else "—")
        out.append(line)
    return out


def ruler_static_table(standard_trials) -> ReportTable:
    """Table 4.6: the 5–6 distance error on each subject's still standard take."""
    rows, data, cols_vals = [], [], [[], [], []]
    for t in standard_trials:
        s = ea.ruler_window(t.points, t.ruler_mm)
        rows.append([t.subject, s["n"], fmt(s["min_pct"], 2), fmt(s["max_pct"], 2), fmt(s["max_abs_pct"], 2)])
        data.append([t.subject, t.id, t.ruler_mm, s["n"], s["min_pct"], s["max_pct"], s["max_abs_pct"],
                     s["rms_pct"]])
        for k, q in enumerate(("min_pct", "max_pct", "max_abs_pct")):
            cols_vals[k].append(s[q])
    rows += [[r[0], ""] + r[1:] for r in _mean_sd_rows(cols_vals)]
    return ReportTable(
        key="table_4_6_ruler_static", title="Table 4.6. Static error of the system (body markers 5–6)",
        columns=["subject", "samples", "min %", "max %", "max |%|"], rows=rows, units="percent of the 5–6 length",
        data_header=["subject", "trial_id", "ruler_mm", "n_samples", "min_pct", "max_pct", "max_abs_pct", "rms_pct"],
        data_rows=data,
        notes=["error = (|P5 − P6| − known length) / known length × 100 over the frames of the still "
               "standard-position take (each frame a fresh capture of the still scene)"])


def spread_table(standard_trials) -> ReportTable:
    """Table 4.7: SD and range (max − min) of each rotation over the frames of
    each subject's still standard take."""
    rows, data, per_col = [], [], None
    cols = None
    for t in standard_trials:
        sp = ea.still_take_spread(t.angles)
        cols = cols or sp.columns
        per_col = per_col or [[] for _ in sp.columns]
        rows.append([t.subject] + [f"{fmt(sd, 2)} / {fmt(rg, 2)}" for sd, rg in zip(sp.sd, sp.range)])
        for k, c in enumerate(sp.columns):
            per_col[k].append(sp.sd[k])
            data.append([t.subject, t.id, c, int(sp.n[k]), sp.mean[k], sp.sd[k], sp.range[k]])
    cols = cols or []
    if per_col:
        rows += _mean_sd_rows(per_col)
    return ReportTable(
        key="table_4_7_angle_spread", title="Table 4.7. Spread of the angles on a still take (SD / max − min)",
        columns=["subject"] + [" ".join(JOINT_SYMBOL.get(c, ("", c))) for c in cols], rows=rows,
        data_header=["subject", "trial_id", "rotation", "n", "mean_deg", "sd_deg", "range_deg"], data_rows=data,
        notes=["cells: SD / (max − min), degrees, over the frames of the standard-position take; "
               "mean and SD rows are over subjects, of the SD"])


def ruler_dynamic_table(summaries) -> ReportTable:
    """Table 4.8: the 5–6 distance error during each task, min and max %,
    subject means over trials, with mean and SD over subjects."""
    tasks = list(dict.fromkeys(s.task for s in summaries))
    subjects = list(dict.fromkeys(s.subject for s in summaries))
    rows, data = [], []
    per = [[] for _ in range(2 * len(tasks) + 2)]
    for subj in subjects:
        line = [subj]
        all_min, all_max = [], []
        for t_i, task in enumerate(tasks):
            g = [s.ruler for s in summaries if s.subject == subj and s.task == task and s.ruler]
            mn = float(np.mean([r["min_pct"] for r in g])) if g else np.nan
            mx = float(np.mean([r["max_pct"] for r in g])) if g else np.nan
            line += [fmt(mn, 2), fmt(mx, 2)]
            per[2 * t_i].append(mn)
            per[2 * t_i + 1].append(mx)
            all_min.append(mn)
            all_max.append(mx)
        amn = float(np.nanmean(all_min)) if np.isfinite(all_min).any() else np.nan
        amx = float(np.nanmean(all_max)) if np.isfinite(all_max).any() else np.nan
        line += [fmt(amn, 2), fmt(amx, 2)]
        per[-2].append(amn)
        per[-1].append(amx)
        rows.append(line)
    for s in summaries:
        if s.ruler:
            data.append([f"{s.subject}/{s.task}/{s.trial}", s.subject, s.task, s.trial, s.ruler["n"],
                         s.ruler["min_pct"], s.ruler["max_pct"], s.ruler["rms_pct"]])
    rows += _mean_sd_rows(per)
    cols = ["subject"] + [f"{t}\n{q}" for t in tasks for q in ("min %", "max %")] + ["all tasks\nmin %",
                                                                                                 "all tasks\nmax %"]
    return ReportTable(
        key="table_4_8_ruler_dynamic", title="Table 4.8. Dynamic error of the system (body markers 5–6)",
        columns=cols, rows=rows, units="percent of the 5–6 length",
        data_header=["trial_id", "subject", "task", "trial", "n_samples", "min_pct", "max_pct", "rms_pct"],
        data_rows=data, notes=["over each trial's task window; subject values are means over trials; "
                               + ", ".join(f"{t} = {task_label(t)}" for t in tasks)])


# --------------------------------------------------------------------------
# settings, calibration, sync, data quality
# --------------------------------------------------------------------------
def calibration_table(calibrations, labels=None) -> ReportTable:
    """RMS, leave-one-out best removal and camera position per calibration."""
    rows, data = [], []
    for k, c in enumerate(calibrations):
        label = (labels[k] if labels else None) or c.camera_name or f"camera {k + 1}"
        best, rms_wo = "—", np.nan
        if c.loo is not None and not c.loo.reason and c.loo.best_removal:
            best = c.loo.best_removal
            rms_wo = float(c.loo.rms_without_px[c.loo.names.index(best)])
        try:
            pos = c.pose.position
        except Exception:  # a degenerate L has no pose; the table still shows the rest
            pos = np.full(3, np.nan)
        rows.append([label, c.model_label, len(c.point_names), fmt(c.rms_px, 3), f"{c.condition:.3g}",
                     f"{best} → {fmt(rms_wo, 3)} px" if best != "—" else "—",
                     ", ".join(fmt(v, 0) for v in pos)])
        data.append([label, c.model, len(c.point_names), c.rms_px, c.condition, best, rms_wo, *pos])
    return ReportTable(
        key="calibration_summary", title="Calibration summary", units="pixels; positions in mm",
        columns=["camera", "model", "points", "RMS px", "condition", "leave-one-out: best removal", "position"],
        rows=rows, data_header=["camera", "model", "n_points", "rms_px", "condition", "loo_best_removal",
                                "rms_without_best_px", "camera_X", "camera_Y", "camera_Z"], data_rows=data,
        notes=["best removal: the control point whose omission lowers the RMS most, and the RMS without it"])


def sync_summary_table(trials) -> ReportTable:
    """Trials grouped by identical offsets and method (the per-trial list is
    :func:`sync_table`)."""
    groups: dict = {}
    for t in trials:
        sync = t.sync or {}
        key = (tuple(t.offsets), sync.get("method", "—"))
        groups.setdefault(key, []).append(t.id)
    rows, data = [], []
    for (offs, method), ids in groups.items():
        shown = ", ".join(ids[:4]) + (f" … ({len(ids)})" if len(ids) > 4 else "")
        rows.append([", ".join(str(o) for o in offs), method, len(ids), shown])
        data.append([";".join(str(o) for o in offs), method, len(ids), ";".join(ids)])
    return ReportTable(key="sync_offsets_summary", title="Camera synchronisation offsets (trials grouped)",
                       units="frames", columns=["offsets (frames)", "method", "trials", "which"], rows=rows,
                       data_header=["offsets", "method", "n_trials", "trial_ids"], data_rows=data,
                       notes=["camera k's frame = camera 1's frame + offset k; every trial's offsets: "
                              "sync_offsets.csv"])


def sync_table(trials) -> ReportTable:
    rows, data = [], []
    for t in trials:
        sync = t.sync or {}
        offs = t.offsets
        method = sync.get("method", "—")
        unp = sync.get("unpaired") or {}
        n_unp = sum(len(v) for v in unp.values()) if isinstance(unp, dict) else 0
        rows.append([t.id, ", ".join(str(o) for o in offs), method, n_unp])
        data.append([t.id, ";".join(str(o) for o in offs), method, n_unp])
    return ReportTable(key="sync_offsets", title="Camera synchronisation offsets", units="frames",
                       columns=["trial", "offsets (frames)", "method", "unpaired frames"], rows=rows,
                       data_header=["trial_id", "offsets", "method", "n_unpaired"], data_rows=data,
                       notes=["camera k's frame = camera 1's frame + offset k"])


def quality_table(trial) -> ReportTable:
    """Per marker: samples, gaps (no 3-D point), gap-filled samples, median residual."""
    from app.core.kinematics.markers import MARKER_NAMES
    ms = trial.meta.get("marker_set") if isinstance(getattr(trial, "meta", None), dict) else None
    if isinstance(ms, dict) and ms.get("markers"):
        MARKER_NAMES = {k + 1: n for k, n in enumerate(ms["markers"])}       # the trial's own marker set
    rows, data = [], []
    F = len(trial.frames)
    for m in range(trial.points.shape[1]):
        gaps = int((~np.isfinite(trial.points[:, m, 0])).sum())
        fill = int(trial.filled[:, m].sum())
        res = trial.residual_px[:, m]
        med = float(np.nanmedian(res)) if np.isfinite(res).any() else np.nan
        mx = float(np.nanmax(res)) if np.isfinite(res).any() else np.nan
        rows.append([m + 1, MARKER_NAMES.get(m + 1, ""), F, gaps, fill, fmt(med, 3), fmt(mx, 3)])
        data.append([m + 1, MARKER_NAMES.get(m + 1, ""), F, gaps, fill, med, mx])
    a = trial.angles
    notes = [f"angle samples: {a.n_frames}; with a marker missing: {int(a.missing.sum())}; using a gap-filled "
             f"marker: {int(a.filled.sum())}; gimbal lock near: {int(a.gimbal.any(axis=1).sum())}; degenerate "
             f"segment frame: {int(a.degenerate.any(axis=1).sum())}"]
    return ReportTable(key="data_quality", title="Data quality per marker", units="samples; residuals in pixels",
                       columns=["marker", "name", "samples", "gaps", "filled", "median residual px",
                                "max residual px"], rows=rows,
                       data_header=["marker", "name", "n_samples", "n_gaps", "n_filled", "median_residual_px",
                                    "max_residual_px"], data_rows=data, notes=notes)


def identification_table(idn, limit: int = 40) -> ReportTable | None:
    """The identification events of a trial: exchanges corrected and ambiguous points, with the cue."""
    events = (idn or {}).get("events") or []
    if not events:
        return None
    kinds = {"exchange": "exchange corrected", "seed_exchange": "seed labels corrected", "ambiguous": "ambiguous"}
    rows, data = [], []
    for e in events[:limit]:
        why = e.get("cue") or e.get("reason") or ""
        cams = ", ".join(str(c) for c in e.get("cameras", []))
        mk = ", ".join(str(m) for m in e.get("markers", []))
        rows.append([e.get("frame"), kinds.get(e.get("kind"), e.get("kind")), cams, mk, why])
        data.append([e.get("frame"), e.get("kind"), cams, mk, why])
    notes = [f"{len(events) - limit} more in trial.json"] if len(events) > limit else []
    return ReportTable(key="identification", title="Identification events", units="frame = camera-1 frame",
                       columns=["frame", "what", "cameras", "markers", "cue or reason"], rows=rows,
                       data_header=["frame", "kind", "cameras", "markers", "why"], data_rows=data, notes=notes)


def ruler_trial_table(ts: study.TrialSummary, ruler_mm) -> ReportTable | None:
    if not ts.ruler:
        return None
    r = ts.ruler
    return ReportTable(key="ruler_error", title="5–6 distance error during the task", units="percent",
                       columns=["known length (mm)", "samples", "min %", "max %", "RMS %"],
                       rows=[[fmt(ruler_mm, 1), r["n"], fmt(r["min_pct"], 2), fmt(r["max_pct"], 2),
                              fmt(r["rms_pct"], 2)]],
                       data_header=["ruler_mm", "n_samples", "min_pct", "max_pct", "rms_pct"],
                       data_rows=[[ruler_mm, r["n"], r["min_pct"], r["max_pct"], r["rms_pct"]]])
