"""The study-wide required range (Table 4.9) of a rotation no trial measures - wrist ψ, which the
arm's seven markers cannot measure - is NaN ("—" in the tables), with no RuntimeWarning; the
rotations that are measured keep their true extremes over the tasks (two synthetic tasks)."""
from __future__ import annotations

import warnings

import numpy as np

from app.core.kinematics.angles import joint_angles
from app.core.report.report_table import fmt
from app.core.report.tables_ranges import required_range_table
from app.core.study.ranges import required_range, summarise_trial, task_table
from app.core.synthetic.arm import Subject, markers_from_angles
from app.core.synthetic.motions import task_motion


def _summaries():
    subject = Subject()
    out = []
    for k, task in enumerate(("drinking", "fork")):
        motion = task_motion(task, subject, rng=np.random.default_rng(k))
        ang = joint_angles(markers_from_angles(subject, motion))
        out.append(summarise_trial("S01", task, "1", ang, 30.0))
    return out


def test_a_rotation_no_trial_measures_is_nan_without_a_warning():
    summaries = _summaries()
    psi = [r for r in summaries[0].ranges if r.column == "wrist_psi"]
    assert psi and psi[0].n_samples == 0                       # the generated arm's wrist ψ: not measurable
    with warnings.catch_warnings():
        warnings.simplefilter("error")                          # an All-NaN warning fails the test
        req = {r["rotation"]: r for r in required_range(summaries)}
        table = required_range_table(summaries)
    assert np.isnan(req["wrist_psi"]["required_min_deg"]) and np.isnan(req["wrist_psi"]["required_max_deg"])
    assert np.isnan(req["wrist_psi"]["required_arc_deg"])
    row = next(r for r in table.rows if r[1] == "ψ" and r[0].lower().startswith("wrist"))
    assert [fmt(x) for x in row[3:6]] == ["—", "—", "—"]
    per_task = [r for r in task_table(summaries) if r["rotation"] == "elbow_phi"]
    assert req["elbow_phi"]["required_min_deg"] == min(r["min_deg_mean"] for r in per_task)
    assert req["elbow_phi"]["required_max_deg"] == max(r["max_deg_mean"] for r in per_task)
    assert req["elbow_phi"]["required_arc_deg"] == max(r["arc_deg_mean"] for r in per_task)
    assert np.isfinite(req["elbow_phi"]["required_arc_deg"]) and req["elbow_phi"]["required_arc_deg"] > 10
