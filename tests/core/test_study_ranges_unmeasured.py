"""The study-wide required range (Table 4.9) of a rotation no trial measures is NaN ("—" in the
tables), with no RuntimeWarning: two synthetic tasks whose hand marker (7) is never seen, so no
trial has a wrist angle; the rotations that are measured keep their true extremes over the tasks."""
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
        P = markers_from_angles(subject, motion)
        P[:, 6] = np.nan                                        # the hand marker never seen
        ang = joint_angles(P)
        out.append(summarise_trial("S01", task, "1", ang, 30.0))
    return out


def test_a_rotation_no_trial_measures_is_nan_without_a_warning():
    summaries = _summaries()
    wrist = [r for t in summaries for r in t.ranges if r.column.startswith("wrist_")]
    assert wrist and all(r.n_samples == 0 for r in wrist)      # no trial measures a wrist rotation
    with warnings.catch_warnings():
        warnings.simplefilter("error")                          # an All-NaN warning fails the test
        req = {r["rotation"]: r for r in required_range(summaries)}
        table = required_range_table(summaries)
    for col in ("wrist_phi", "wrist_theta", "wrist_psi"):
        assert all(np.isnan(req[col][k]) for k in ("required_min_deg", "required_max_deg", "required_arc_deg"))
    rows = [r for r in table.rows if str(r[0]).lower().startswith("wrist")]
    assert len(rows) == 3 and all([fmt(x) for x in r[3:6]] == ["—", "—", "—"] for r in rows)
    per_task = [r for r in task_table(summaries) if r["rotation"] == "elbow_phi"]
    assert req["elbow_phi"]["required_min_deg"] == min(r["min_deg_mean"] for r in per_task)
    assert req["elbow_phi"]["required_max_deg"] == max(r["max_deg_mean"] for r in per_task)
    assert req["elbow_phi"]["required_arc_deg"] == max(r["arc_deg_mean"] for r in per_task)
    assert np.isfinite(req["elbow_phi"]["required_arc_deg"]) and req["elbow_phi"]["required_arc_deg"] > 10
