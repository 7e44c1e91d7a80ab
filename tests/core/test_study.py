"""Range/arc tables against direct numpy computations on generated takes."""
from __future__ import annotations

import numpy as np
import pytest

from app.core.kinematics.angles import THESIS_COLUMNS, apply_deviation, initial_deviation, joint_angles
from app.core.study import ranges as study
from app.core.synthetic.arm import markers_from_angles
from app.core.synthetic.motions import TASKS, make_subjects, standard_motion, task_motion


@pytest.fixture(scope="module")
def trials():
    out, raw = [], {}
    for subj in make_subjects(3, seed=5):
        std = joint_angles(markers_from_angles(subj, standard_motion(subj)), subj.m_ratio)
        off = initial_deviation(std)
        for task in TASKS:
            for k in range(2):
                m = task_motion(task, subj, rng=np.random.default_rng(100 * k + len(out)))
                P = markers_from_angles(subj, m)
                a = joint_angles(P, subj.m_ratio)
                c = apply_deviation(a, off)
                s, e = m.events["start"], m.events["end"]
                out.append(study.summarise_trial(subj.name, task, str(k + 1), a, m.fps, s, e, c, P,
                                                 subj.wrist_width_mm))
                raw[(subj.name, task, k)] = (a.values[s:e + 1], c.values[s:e + 1], (e - s) / m.fps)
    return out, raw


def test_trial_ranges_equal_numpy(trials):
    out, raw = trials
    t = out[0]
    vals, corr, perf = raw[(t.subject, t.task, 0)]
    for j, r in enumerate(t.ranges):
        assert r.minimum == pytest.approx(vals[:, j].min()) and r.maximum == pytest.approx(vals[:, j].max())
        assert r.arc == pytest.approx(np.ptp(vals[:, j]))
        assert t.ranges_corrected[j].minimum == pytest.approx(corr[:, j].min())
    el = t.ranges[THESIS_COLUMNS.index("elbow_psi")]
    assert el.pronation == pytest.approx(max(vals[:, 4].max() - 90, 0))
    assert el.supination == pytest.approx(max(90 - vals[:, 4].min(), 0))
    assert t.performance_s == pytest.approx(perf)
    assert abs(t.ruler["max_pct"]) < 1e-9        # noise-free markers: the ruler is exact


def test_task_table_mean_sd_over_subjects(trials):
    out, raw = trials
    tt = study.task_table(out)
    row = next(r for r in tt if r["task"] == "fork" and r["rotation"] == "elbow_phi")
    subj_max = [np.mean([raw[(s, "fork", k)][0][:, 3].max() for k in range(2)]) for s in ("S01", "S02", "S03")]
    assert row["max_deg_mean"] == pytest.approx(np.mean(subj_max))
    assert row["max_deg_sd"] == pytest.approx(np.std(subj_max, ddof=1))
    assert row["n_subjects"] == 3
    tc = study.task_table(out, corrected=True)
    rc = next(r for r in tc if r["task"] == "fork" and r["rotation"] == "elbow_phi")
    assert rc["max_deg_mean"] != pytest.approx(row["max_deg_mean"])   # deviation makes a difference
    perf = study.performance_table(out)
    assert {r["task"] for r in perf} == set(TASKS) and all(1.5 < r["performance_s_mean"] < 4 for r in perf)
    req = study.required_range(out)
    el = next(r for r in req if r["rotation"] == "elbow_phi")
    assert el["required_min_deg"] == pytest.approx(min(r["min_deg_mean"] for r in tt if r["rotation"] == "elbow_phi"))
    # demo tasks lie within the thesis's Table 4.9 envelope (elbow flexion 70-130 deg, roughly)
    assert 60 < el["required_min_deg"] < 85 and 115 < el["required_max_deg"] < 145


def test_normal_rom_flag():
    lim = study.normal_limits("elbow_phi")
    assert lim[1] == pytest.approx(142.9 + 2 * 5.6)
    from app.core.kinematics.angles import JointAngles
    F = 5
    vals = np.zeros((F, 8))
    vals[:, 3] = [90, 100, 160, 100, 90]       # elbow flexion beyond the normal range
    vals[:, 4] = 90
    ja = JointAngles(vals, list(THESIS_COLUMNS), "thesis", np.zeros((F, 3), bool), np.zeros((F, 4), bool),
                     np.zeros(F, bool), np.zeros(F, bool))
    rr = {r.column: r for r in study.trial_ranges(ja)}
    assert rr["elbow_phi"].outside_normal and not rr["shoulder_phi"].outside_normal


def test_ruler_error():
    P = np.zeros((3, 7, 3))
    P[:, 5, 0] = [110.0, 111.1, np.nan]
    e = study.ruler_error_percent(P, 110.0)
    np.testing.assert_allclose(e[:2], [0.0, 1.0])
    assert np.isnan(e[2])
    s = study.ruler_summary(e)
    assert s["max_pct"] == pytest.approx(1.0) and s["n"] == 2
