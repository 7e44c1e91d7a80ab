"""Label-editing operations and gap filling (no Qt)."""
import datetime as dt

import numpy as np
import pytest

from app.core.calib.calibration import Calibration
from app.core.calib.checks import calibration_warnings_for_trial
from app.core.ident import gapfill, labels
from app.core.ident.gapfill import GapFillError
from app.core.ident.labels import LabelState
from app.core.ident.track import track
from app.core.ident.track_types import PointStatus, TrackSettings

S = PointStatus


def state_from(P, status=S.TRACKED, frames=None):
    """A LabelState holding positions P (F, M, 2) exactly (NaN = gap)."""
    F, M = P.shape[:2]
    st = labels.empty_labels(np.arange(F) if frames is None else frames, M)
    tr = st.track.copy()
    tr.uv[:] = P
    ok = np.isfinite(P).all(axis=2)
    tr.status[ok] = status
    tr.confidence[ok] = 1.0
    return LabelState.of(tr)


def assert_same(a: LabelState, b: LabelState):
    for k in ("uv", "status", "confidence", "predicted", "det_index", "frames"):
        assert np.array_equal(getattr(a.track, k), getattr(b.track, k), equal_nan=True), k
    assert np.array_equal(a.hidden, b.hidden)


def random_state(F=12, M=7, seed=0):
    rng = np.random.default_rng(seed)
    P = rng.uniform(0, 600, (F, M, 2))
    P[rng.random((F, M)) < 0.2] = np.nan
    return state_from(P)


# --------------------------------------------------------------------------- single-point edits
def test_place_marker_sets_status_by_seed_samples_and_keeps_input():
    st = random_state()
    before = st.copy()
    a = labels.place_marker(st, 0, 2, (10.5, 20.25))
    b = labels.place_marker(st, 5, 2, (10.5, 20.25))
    assert_same(st, before)                          # input untouched
    assert a.track.status[0, 2] == S.SEEDED and b.track.status[5, 2] == S.EDITED
    assert np.array_equal(b.track.uv[5, 2], [10.5, 20.25]) and b.track.confidence[5, 2] == 1.0
    diff = labels.make_patch(st, b)
    assert diff.rows.tolist() == [5]


def test_place_marker_takes_the_blob_from_another_marker():
    st = labels.place_marker(random_state(), 3, 1, (123.0, 45.0))
    p = st.track.uv[3, 1].copy()
    out = labels.place_marker(st, 3, 4, p)
    assert np.array_equal(out.track.uv[3, 4], p)
    assert np.isnan(out.track.uv[3, 1]).all() and out.track.status[3, 1] == S.MISSING


def test_place_marker_refuses_nan_and_bad_indices():
    st = random_state()
    with pytest.raises(Exception, match="finite"):
        labels.place_marker(st, 1, 1, (np.nan, 3))
    with pytest.raises(Exception, match="marker 8"):
        labels.place_marker(st, 1, 7, (1, 3))
    with pytest.raises(Exception, match="sample 99"):
        labels.delete_marker(st, 99, 0)


def test_delete_and_hide():
    st = random_state()
    st = labels.place_marker(st, 4, 0, (5, 5))
    d = labels.delete_marker(st, 4, 0)
    assert np.isnan(d.track.uv[4, 0]).all() and d.track.status[4, 0] == S.MISSING and not d.hidden[4, 0]
    h = labels.hide_marker(st, 4, 0)
    assert np.isnan(h.track.uv[4, 0]).all() and h.track.status[4, 0] == S.MISSING and h.hidden[4, 0]
    assert not labels.hide_marker(h, 4, 0, hidden=False).hidden[4, 0]
    again = labels.place_marker(h, 4, 0, (6, 6))
    assert not again.hidden[4, 0]


def test_swap_exchanges_positions_and_missing_sides():
    st = labels.place_marker(random_state(), 6, 2, (77.0, 88.0))
    st = labels.delete_marker(st, 6, 3)
    pa = st.track.uv[6, 2].copy()
    out = labels.swap_labels(st, 6, 2, 3)
    assert np.isnan(out.track.uv[6, 2]).all() and out.track.status[6, 2] == S.MISSING
    assert np.array_equal(out.track.uv[6, 3], pa) and out.track.status[6, 3] == S.EDITED
    back = labels.swap_labels(out, 6, 2, 3)
    assert np.array_equal(back.track.uv[6], st.track.uv[6], equal_nan=True)
    assert_same(labels.swap_labels(st, 6, 1, 1), st)


def test_patch_roundtrip_restores_exactly():
    st = random_state(seed=3)
    new = labels.hide_marker(labels.swap_labels(labels.place_marker(st, 2, 1, (1, 2)), 7, 0, 5), 9, 6)
    p = labels.make_patch(st, new)
    assert p.rows.tolist() == [2, 7, 9]
    assert_same(labels.apply_patch(st, p), new)
    assert_same(labels.apply_patch(new, p, forward=False), st)
    assert labels.make_patch(st, st.copy()).empty


def test_composed_patches_act_as_one():
    st = random_state(seed=4)
    a = labels.place_marker(st, 3, 1, (1, 2))
    b = labels.place_marker(a, 3, 1, (5, 6))
    c = labels.delete_marker(b, 8, 2)
    p = labels.compose_patches(labels.compose_patches(labels.make_patch(st, a), labels.make_patch(a, b)),
                               labels.make_patch(b, c))
    assert p.rows.tolist() == [3, 8]
    assert_same(labels.apply_patch(st, p), c)
    assert_same(labels.apply_patch(c, p, forward=False), st)


def test_guided_labelling_order_and_seeds():
    st = labels.empty_labels(np.arange(5), 3)
    assert labels.next_to_label(st) == (0, 0)
    st = labels.place_marker(st, 0, 0, (1, 1))
    st = labels.hide_marker(st, 0, 1)
    assert labels.next_to_label(st) == (0, 2)
    for m in range(3):
        st = labels.place_marker(labels.place_marker(st, 0, m, (10 * m + 1, 2)), 1, m, (10 * m + 2, 2))
    assert labels.next_to_label(st) is None
    assert labels.seeds(st).shape == (2, 3, 2)


def test_snap_and_marker_at():
    d = np.array([[10, 10], [50, 50.5]])
    assert labels.snap((48, 51), d, 5)[0] == 1
    assert labels.snap((30, 30), d, 5) == (None, None)
    assert labels.snap((30, 30), np.zeros((0, 2)), 5) == (None, None)
    st = labels.place_marker(labels.empty_labels([0, 1], 2), 1, 1, (20, 20))
    assert labels.marker_at(st, 1, (21, 21), 3) == 1 and labels.marker_at(st, 0, (21, 21), 3) is None


# --------------------------------------------------------------------------- gap filling
def _poly_traj(F, deg):
    t = np.arange(F, dtype=float)
    if deg == 1:
        return np.column_stack([3 + 2.5 * t, 100 - 0.75 * t])
    return np.column_stack([1 + 0.5 * t - 0.2 * t ** 2 + 0.01 * t ** 3, 40 - t + 0.03 * t ** 2 - 0.002 * t ** 3])


@pytest.mark.parametrize("method,deg", [("linear", 1), ("cubic", 3), ("cubic", 1)])
def test_fill_is_exact_on_polynomial_trajectories(method, deg):
    F = 30
    truth = _poly_traj(F, deg)
    v = truth.copy()
    v[11:18] = np.nan
    out, filled = gapfill.fill(np.arange(F), v, np.ones(F, bool), 0, F, method)
    assert filled.tolist() == [11 <= i < 18 for i in range(F)]
    np.testing.assert_allclose(out, truth, rtol=0, atol=1e-9)


def test_fill_uses_frame_numbers_for_uneven_samples():
    frames = np.array([0, 5, 10, 12, 30, 35, 40, 45])
    truth = np.column_stack([2.0 * frames, 0.01 * frames ** 3])
    v = truth.copy()
    v[3:5] = np.nan
    out, _ = gapfill.fill(frames, v, np.ones(8, bool), 0, 8, "cubic")
    np.testing.assert_allclose(out, truth, atol=1e-9)


def test_fill_refuses_long_gap_naming_its_length():
    v = _poly_traj(40, 1)
    v[5:17] = np.nan
    with pytest.raises(GapFillError, match=r"12 samples.*maximum of 10"):
        gapfill.fill(np.arange(40), v, np.ones(40, bool), 0, 40, "linear")
    out, filled = gapfill.fill(np.arange(40), v, np.ones(40, bool), 0, 40, "linear", max_gap=12)
    assert filled.sum() == 12


@pytest.mark.parametrize("gap,side", [((0, 3), "start"), ((37, 40), "end")])
def test_fill_refuses_gaps_at_the_ends(gap, side):
    v = _poly_traj(40, 1)
    v[gap[0]:gap[1]] = np.nan
    with pytest.raises(GapFillError, match=f"{side} of the data.*extrapolation"):
        gapfill.fill(np.arange(40), v, np.ones(40, bool), 0, 40, "linear")


def test_fill_cubic_needs_four_known_samples_and_partial_ranges():
    v = _poly_traj(6, 1)
    v[2:4] = np.nan
    known = np.ones(6, bool)
    known[0] = False
    with pytest.raises(GapFillError, match="only 3 known"):
        gapfill.fill(np.arange(6), v, known, 0, 6, "cubic")
    with pytest.raises(GapFillError, match="no gap"):
        gapfill.fill(np.arange(6), v, known, 4, 6, "linear")
    out, filled = gapfill.fill(np.arange(6), v, known, 3, 4, "linear")      # only sample 3 of the gap
    assert filled.tolist() == [False, False, False, True, False, False]
    assert np.isnan(out[2]).all()
    with pytest.raises(GapFillError, match="unknown gap-fill method"):
        gapfill.fill(np.arange(6), v, known, 0, 6, "spline")


def test_fill_gap_label_op_sets_filled_status_and_skips_filled_support():
    P = np.full((20, 2, 2), np.nan)
    P[:, 0] = _poly_traj(20, 3)
    P[:, 1] = _poly_traj(20, 1)
    truth = P.copy()
    P[8:11, 0] = np.nan
    st = state_from(P)
    st = labels.hide_marker(st, 9, 0)
    out = labels.fill_gap(st, 0, 0, 20, "cubic")
    np.testing.assert_allclose(out.track.uv[:, 0], truth[:, 0], atol=1e-9)
    assert (out.track.status[8:11, 0] == S.FILLED).all() and not out.hidden[9, 0]
    assert (out.track.status[:8, 0] == S.TRACKED).all()
    assert_same(labels.apply_patch(out, labels.make_patch(st, out), forward=False), st)
    with pytest.raises(GapFillError, match=r"marker 2 \(trunk 2\).*no gap"):
        labels.fill_gap(st, 1, 0, 20)


# --------------------------------------------------------------------------- re-tracking
def _swap_scene(F=40, M=7, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(F, dtype=float)
    base = rng.uniform(80, 520, (M, 2))
    vel = rng.uniform(-2, 2, (M, 2))
    P = base[None] + vel[None] * t[:, None, None]
    P += 6 * np.sin(0.15 * t)[:, None, None] * rng.uniform(-1, 1, (M, 2))[None]
    dets = [P[f][rng.permutation(M)] for f in range(F)]
    return P, dets


def test_retrack_after_fixing_a_swap_restores_identities():
    P, dets = _swap_scene()
    res = track(dets, P[:2], TrackSettings())
    assert np.allclose(res.uv, P)
    bad = res.copy()
    k = 15
    bad.uv[k:, [2, 5]] = bad.uv[k:, [5, 2]]        # a swap from sample k on
    st = LabelState.of(bad)
    fixed = labels.retrack_labels(labels.swap_labels(st, k, 2, 5), dets, k, +1)
    assert np.allclose(fixed.track.uv, P)
    assert fixed.track.status[k, 2] == S.EDITED and (fixed.track.status[k + 1:] == S.TRACKED).all()
    assert_same(labels.LabelState.of(bad), st)      # input untouched


def test_retrack_keeps_seeds_edits_and_hidden_points():
    P, dets = _swap_scene()
    st = labels.empty_labels(np.arange(len(P)))
    for i in range(2):
        for m in range(7):
            st = labels.place_marker(st, i, m, P[i, m])
    st = labels.hide_marker(st, 20, 4)
    out = labels.retrack_labels(st, dets, 1, +1)
    assert (out.track.status[:2] == S.SEEDED).all()
    assert np.isnan(out.track.uv[20, 4]).all() and out.hidden[20, 4]
    ok = np.ones(P.shape[:2], bool)
    ok[20, 4] = False
    assert np.allclose(out.track.uv[ok], P[ok])
    back = labels.retrack_labels(out, dets, 30, -1)
    assert (back.track.status[:2] == S.SEEDED).all()
    assert np.allclose(back.track.uv[ok], P[ok])


# --------------------------------------------------------------------------- calibration vs trial
def _cal(size=(640, 480), created="2024-05-01T09:00:00+00:00"):
    return Calibration(L=np.arange(11.0), image_size=size, created=created, camera_name="cam1")


def test_calibration_warnings_for_trial():
    cal = _cal()
    same_day = dt.datetime(2024, 5, 1, 15, 0, tzinfo=dt.timezone.utc)
    assert calibration_warnings_for_trial(cal, (640, 480), same_day) == []
    w = calibration_warnings_for_trial(cal, (512, 512), dt.date(2024, 5, 3))
    assert len(w) == 2
    assert "640x480" in w[0] and "512x512" in w[0]
    assert "2024-05-01" in w[1] and "2 days before" in w[1]
    assert "no creation date" in calibration_warnings_for_trial(_cal(created=""), None, "2024-05-01")[0]
    assert "does not record" in calibration_warnings_for_trial(_cal(size=None), (640, 480))[0]
    assert calibration_warnings_for_trial(cal) == []


# --------------------------------------------------------------------------- a typed control set
def _rows(n=8, coplanar=False):
    from app.core.calib.checks import ControlRow
    from app.core.synthetic.cameras import thesis_cameras
    cam = thesis_cameras()[0]
    if coplanar:
        box = np.array([[x, y, 0.0] for x in (100, 300, 500, 700) for y in (100, 580)], float)
    else:
        box = np.array([[x, y, z] for x in (100, 700) for y in (100, 580) for z in (0, 340)], float)
    uv = cam.project(box)
    return [ControlRow(f"P{i + 1}", *(f"{c:.1f}" for c in box[i]), uv=tuple(uv[i])) for i in range(n)], uv


def test_check_control_set_accepts_a_good_set_and_converts_units():
    from app.core.calib.checks import check_control_set
    rows, uv = _rows()
    c = check_control_set(rows, "mm", frame_size=800, detections=uv + 0.5)
    assert c.ok and c.issues == [] and c.status_line() == "8 of 8 points assigned"
    np.testing.assert_array_equal(c.uv, uv + 0.5)              # the current centroids
    assert check_control_set(rows, "cm").xyz_mm[1, 2] == 3400.0


@pytest.mark.parametrize("edit,reason", [
    (lambda r: r[:5], "5 control points"),
    (lambda r: setattr(r[2], "X", "abc") or r, "row 3 ('P3'), X: 'abc' is not a number"),
    (lambda r: setattr(r[2], "Y", "12,5") or r, "comma as decimal mark"),
    (lambda r: setattr(r[0], "Z", "") or r, "empty cell"),
    (lambda r: setattr(r[1], "uv", None) or r, "no marker assigned to P2"),
    (lambda r: setattr(r[1], "uv", r[0].uv) or r, "P1 and P2 are assigned the same marker"),
    (lambda r: setattr(r[1], "name", "P1") or r, "also used in row 1"),
])
def test_check_control_set_refusals(edit, reason):
    from app.core.calib.checks import check_control_set
    rows, _ = _rows()
    c = check_control_set(edit(rows), "mm")
    assert not c.ok and reason in c.reason


def test_check_control_set_coplanar_units_far_and_lost_markers():
    from app.core.calib.checks import check_control_set
    rows, uv = _rows(coplanar=True)
    assert "coplanar" in check_control_set(rows, "mm").reason
    rows, uv = _rows()
    assert "choose the units" in check_control_set(rows, None).reason
    rows[4].X = "9000"
    c = check_control_set(rows, "mm", frame_size=800)
    assert c.ok and c.cell(4, "X").level == "warning" and "far outside" in c.cell(4, "X").message
    c = check_control_set(rows, "mm", detections=uv[1:])
    assert "no longer detected" in c.reason and c.cell(0, "uv").level == "error"
    assert "distortion" not in check_control_set(rows[:7], "mm", model="distortion",
                                                 terms=("k1", "k2", "k3", "p1", "p2")).reason
    assert "8 non-coplanar" in check_control_set(rows[:7], "mm", model="distortion",
                                                 terms=("k1", "k2", "k3", "p1", "p2")).reason
