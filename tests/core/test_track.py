"""Identification across frames (SPEC §5): thesis rule vs gated one-to-one assignment."""
import numpy as np
import pytest

from app.core.errors import ArmcapError
from app.core.track import (PointStatus, TrackResult, TrackSettings, predict_thesis, retrack,
                            segment_length_outliers, status_labels, swap_candidates, track)

F = 60


def trajectories(cross_gap=3.0, curved=True, seed=0):
    """(F, 7, 2) smooth paths; markers idx 2 and 3 pass ``cross_gap`` px apart at sample 30.

    Marker idx 2 turns sharply there (curved=True), so a 3-point straight-line
    predictor lags towards marker idx 3.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(F, dtype=float)
    base = np.array([[100, 100], [180, 90], [260, 120], [340, 300], [420, 200], [470, 230],
                     [540, 330]], float)
    P = np.zeros((F, 7, 2))
    for m in range(7):
        amp, w, ph = rng.uniform(10, 40, 2), rng.uniform(0.05, 0.15), rng.uniform(0, 6.28, 2)
        P[:, m, 0] = base[m, 0] + amp[0] * np.sin(w * t + ph[0])
        P[:, m, 1] = base[m, 1] + amp[1] * np.cos(w * t + ph[1])
    s = t - 30
    P[:, 2, 0] = 300 + 5.0 * s
    P[:, 2, 1] = 200 + (6.0 * (np.sqrt(25 + s ** 2) - 5) if curved else 0.0)
    P[:, 3, 0] = 300 - 5.0 * s
    P[:, 3, 1] = 200 - cross_gap
    return P


def observe(P, noise=0.2, seed=1, drop=(), extra=()):
    """Shuffled noisy detections per sample; ``drop``: (marker, f0, f1); ``extra``: f -> (u, v) or None."""
    rng = np.random.default_rng(seed)
    dets = []
    for f in range(len(P)):
        keep = np.ones(P.shape[1], bool)
        for m, f0, f1 in drop:
            keep[m] &= not (f0 <= f < f1)
        pts = (P[f] + rng.normal(0, noise, P[f].shape))[keep]
        more = [e(f) for e in extra if e(f) is not None]
        if more:
            pts = np.vstack([pts, more])
        dets.append(pts[rng.permutation(len(pts))])
    return dets


def identity_errors(res, P, visible, tol=2.0):
    """(visible points not on their own marker, points reported where the marker was hidden)."""
    err = np.linalg.norm(res.uv - P, axis=2)
    wrong = visible & ~(err < tol)
    ghost = ~visible & np.isfinite(res.uv).all(axis=2)
    return int(wrong.sum()), int(ghost.sum())


# --------------------------------------------------------------------------- predictor
def test_predict_thesis_matches_polyfit_one_step_ahead():
    rng = np.random.default_rng(0)
    for _ in range(20):
        h = rng.normal(0, 50, (5, 7, 2))
        pred = predict_thesis(h)
        for m in range(7):
            for k in range(2):
                line = np.polyfit([1, 2, 3], h[-3:, m, k], 1)          # last three samples
                assert pred[m, k] == pytest.approx(np.polyval(line, 4), abs=1e-9)
    p1, p2 = rng.normal(0, 50, (2, 7, 2))
    assert np.allclose(predict_thesis([p1, p2]), p1 + 2 * (p2 - p1))   # frame 3, as SPEC writes it
    line = np.polyfit([1, 2], [p1[0, 0], p2[0, 0]], 1)
    assert predict_thesis([p1, p2])[0, 0] == pytest.approx(np.polyval(line, 3), abs=1e-9)
    assert np.allclose(predict_thesis([p1]), p1)
    with pytest.raises(ArmcapError):
        predict_thesis(np.zeros((0, 2)))


def test_tracker_predictions_are_the_thesis_formula_on_gapless_data():
    P = trajectories(cross_gap=40, curved=False)
    res = track(observe(P), P[:2], TrackSettings(method="thesis"))
    assert np.isnan(res.predicted[:2]).all()
    assert np.allclose(res.predicted[2], predict_thesis(res.uv[:2]))
    for i in range(3, F):
        assert np.allclose(res.predicted[i], predict_thesis(res.uv[i - 3:i]), atol=1e-9)


# --------------------------------------------------------------------------- identities
def test_easy_data_both_methods_recover_identities():
    P = trajectories(cross_gap=15.0, curved=False)
    dets = observe(P, noise=0.3)
    visible = np.ones((F, 7), bool)
    for method in ("thesis", "assign"):
        res = track(dets, P[:2], TrackSettings(method=method))
        assert identity_errors(res, P, visible) == (0, 0)
        assert (res.status[:2] == PointStatus.SEEDED).all()
        assert (res.status[2:] == PointStatus.TRACKED).all()
        assert res.uv.shape == (F, 7, 2) and res.confidence.shape == (F, 7)
        assert (res.confidence >= 0).all() and (res.confidence <= 1).all()
        # each tracked point is one of that sample's detections
        for i in range(2, F):
            assert np.allclose(res.uv[i], dets[i][res.det_index[i]])


def hard_case():
    P = trajectories(cross_gap=3.0, curved=True)
    visible = np.ones((F, 7), bool)
    visible[40:45, 1] = False                                 # marker 2 vanishes for 5 samples
    extra = [lambda f: (P[f, 1] + [-50, 45]) if 40 <= f < 45 else None,   # spurious blobs
             lambda f: (200.0, 400.0)]
    return P, visible, observe(P, drop=[(1, 40, 45)], extra=extra)


def test_hard_data_assign_keeps_identities_where_thesis_fails():
    P, visible, dets = hard_case()
    wrong_t, ghost_t = identity_errors(track(dets, P[:2], TrackSettings(method="thesis")), P, visible)
    assert wrong_t > 0                                        # swap at the crossing
    assert ghost_t == 5                                       # took a wrong blob for the hidden one
    for predictor in ("velocity", "thesis"):
        res = track(dets, P[:2], TrackSettings(predictor=predictor))
        assert identity_errors(res, P, visible) == (0, 0)
        assert np.isnan(res.uv[40:45, 1]).all()
        assert (res.status[40:45, 1] == PointStatus.MISSING).all()
        assert (res.confidence[40:45, 1] == 0).all()
        assert (res.status[45:, 1] == PointStatus.TRACKED).all()   # picked up again
        assert np.isfinite(res.predicted[40:45, 1]).all()          # prediction kept running
        assert list(status_labels(res.status[44:46, 1])) == ["missing", "tracked"]
    # the crossing is flagged as less certain than an open stretch
    res = track(dets, P[:2])
    assert res.confidence[30, 2] < res.confidence[10, 2]


def test_gap_is_bridged_from_the_last_observed_positions_with_uneven_frames():
    frames = np.arange(0, 5 * F, 5)                           # every 5th frame, as in the study
    P = trajectories(cross_gap=60, curved=False)
    dets = observe(P, noise=0.05, drop=[(2, 20, 26)])
    res = track(dets, P[:2], TrackSettings(predictor="velocity"), frames=frames)
    assert np.allclose(res.predicted[26, 2], P[26, 2], atol=0.5)     # straight line across the gap
    assert res.status[26, 2] == PointStatus.TRACKED and res.confidence[26, 2] > 0.8
    # a marker gone longer than max_gap is not picked up again automatically
    res = track(dets, P[:2], TrackSettings(max_gap=3))
    assert (res.status[26:, 2] == PointStatus.MISSING).all()
    assert (res.status[26:, 3] == PointStatus.TRACKED).all()


def test_fewer_more_and_zero_blobs_never_crash():
    P = trajectories(cross_gap=20, curved=False)
    rng = np.random.default_rng(7)
    dets = observe(P)
    dets = [d[: rng.integers(0, 8)] if i % 3 else np.vstack([d, rng.uniform(0, 600, (5, 2))])
            for i, d in enumerate(dets)]
    dets[10] = np.zeros((0, 2))
    dets[11] = []
    for method in ("thesis", "assign"):
        res = track(dets, P[:2], TrackSettings(method=method))
        assert res.uv.shape == (F, 7, 2)
        assert (res.status[10:12] == PointStatus.MISSING).all() and np.isnan(res.uv[10:12]).all()
        n_found = np.isfinite(res.uv[2:, :, 0]).sum(axis=1)
        assert (n_found <= [min(len(d), 7) for d in dets[2:]]).all()
    # NaN seed: that marker is never tracked; single-sample and empty inputs
    seeds = P[:2].copy()
    seeds[:, 4] = np.nan
    res = track(observe(P), seeds)
    assert (res.status[:, 4] == PointStatus.MISSING).all()
    assert (res.status[2:, :4] == PointStatus.TRACKED).all()
    assert track([P[0]], P[:1]).status.tolist() == [[PointStatus.SEEDED] * 7]
    assert track([], P[:2]).uv.shape == (0, 7, 2)
    res = track(observe(P[:, :3]), P[:2, :3])                # any number of markers
    assert res.n_markers == 3 and (res.status[2:] == PointStatus.TRACKED).all()


def test_bad_inputs_raise():
    P = trajectories()
    with pytest.raises(ArmcapError, match="seeds"):
        track(observe(P), P[:2, :, :1])
    with pytest.raises(ArmcapError, match="frame numbers"):
        track(observe(P), P[:2], frames=np.arange(3))
    with pytest.raises(ArmcapError, match=r"\(N, 2\)"):
        track([np.zeros((3, 3))], P[:2])
    with pytest.raises(ArmcapError, match="gate_px"):
        TrackSettings(gate_px=-1)
    with pytest.raises(ArmcapError, match="method"):
        TrackSettings(method="greedy")
    with pytest.raises(ArmcapError, match="max_gap"):
        TrackSettings(max_gap=2.5)
    assert TrackSettings.from_dict(TrackSettings(gate_px=9).to_dict()) == TrackSettings(gate_px=9)
    with pytest.raises(ArmcapError, match="gate"):
        TrackSettings.from_dict({"gate": 3})


# --------------------------------------------------------------------------- operator edits
def test_retrack_after_fixing_a_swap_forward_and_backward():
    P = trajectories(cross_gap=40, curved=False)
    dets = observe(P)
    good = track(dets, P[:2])
    visible = np.ones((F, 7), bool)
    assert identity_errors(good, P, visible) == (0, 0)

    k = 25
    bad = good.copy()
    bad.uv[k:, [4, 5]] = good.uv[k:, [5, 4]]                  # labels 5 and 6 swapped from k on
    fixed = bad.with_swap(k, 4, 5)
    assert (fixed.status[k, [4, 5]] == PointStatus.EDITED).all()
    assert np.array_equal(bad.uv[k, 4], good.uv[k, 5])        # with_swap did not touch `bad`
    snapshot = fixed.copy()
    new = retrack(fixed, dets, k)
    assert np.array_equal(fixed.uv, snapshot.uv, equal_nan=True)      # input not mutated
    assert np.array_equal(new.uv[:k + 1], fixed.uv[:k + 1], equal_nan=True)
    assert np.array_equal(new.status[:k + 1], fixed.status[:k + 1])
    assert identity_errors(new, P, visible) == (0, 0)

    bad = good.copy()
    bad.uv[:k + 1, [0, 1]] = good.uv[:k + 1, [1, 0]]          # swapped up to k
    fixed = bad.with_swap(k, 0, 1)
    back = retrack(fixed, dets, k, direction=-1)
    assert np.array_equal(back.uv[k:], fixed.uv[k:], equal_nan=True)
    assert identity_errors(back, P, visible) == (0, 0)
    assert (back.status[:k, :2] == PointStatus.TRACKED).all()


def test_retrack_keeps_later_edits_and_point_edits():
    P = trajectories(cross_gap=40, curved=False)
    dets = observe(P)
    res = track(dets, P[:2])
    edited = res.with_point(40, 6, (123.0, 45.0))             # operator places marker 7 by hand
    assert edited.status[40, 6] == PointStatus.EDITED and res.status[40, 6] == PointStatus.TRACKED
    again = retrack(edited, dets, 20)
    assert again.uv[40, 6].tolist() == [123.0, 45.0] and again.status[40, 6] == PointStatus.EDITED
    dropped = retrack(edited, dets, 20, keep_edits=False)
    assert dropped.status[40, 6] == PointStatus.TRACKED
    deleted = res.with_point(30, 2, None)
    assert deleted.status[30, 2] == PointStatus.MISSING and np.isnan(deleted.uv[30, 2]).all()
    with pytest.raises(ArmcapError):
        retrack(res, dets, F)
    with pytest.raises(ArmcapError):
        retrack(res, dets, 3, direction=0)


def test_status_names():
    assert [s.label for s in PointStatus] == ["missing", "seeded", "tracked", "edited", "filled"]
    assert PointStatus.from_label(" Tracked ") is PointStatus.TRACKED
    with pytest.raises(ArmcapError, match="seeded"):
        PointStatus.from_label("lost")
    assert isinstance(track([np.zeros((0, 2))], np.zeros((1, 2, 2))), TrackResult)


# --------------------------------------------------------------------------- 3-D checks
def test_segment_length_outliers():
    rng = np.random.default_rng(2)
    P = rng.normal(0, 100, (50, 7, 3))
    P[:, 5] = P[:, 4] + [110.0, 0, 0] + rng.normal(0, 0.5, (50, 3))   # wrist markers 11 cm apart
    P[20, 5] += [40.0, 0, 0]                                           # one bad frame
    P[30, 4] = np.nan
    out = segment_length_outliers(P, [(4, 5), (0, 1)], tol_frac=0.1)
    assert out.shape == (50, 2)
    assert np.flatnonzero(out[:, 0]).tolist() == [20]
    assert not out[30].any()
    with pytest.raises(ArmcapError):
        segment_length_outliers(P, [(4, 9)])


def test_swap_candidates_find_the_onset():
    R = np.full((40, 7), 0.5)
    R[12:20, [2, 3]] = 6.0                                    # swap at 12, fixed at 20
    R[25, 6] = 9.0                                            # one bad point alone: not a swap
    R[30:, [0, 5, 6]] = [5.0, 8.0, 7.0]
    R[33, 1] = np.nan
    assert swap_candidates(R, 3.0) == [(12, (2, 3)), (30, (5, 6))]
    assert swap_candidates(np.zeros((0, 7)), 1.0) == []


# --------------------------------------------------------------------------- with windowed detection
def test_incremental_tracker_drives_windowed_detection():
    from app.core.detect import DetectSettings, detect
    from app.core.track import Tracker
    from tests.core.test_detect import render_blobs

    P = trajectories(cross_gap=30, curved=False)[:14]
    frames = [render_blobs(P[i], [5] * 7, seed=i) for i in range(len(P))]
    ds = DetectSettings(window=40)
    full = [detect(img, ds).as_uv() for img in frames]
    batch = track(full, P[:2] + 0.3)
    trk = Tracker(batch.uv[:2], batch.status[:2], [0, 1])
    for i in range(2, len(P)):
        pred = trk.predict(i)
        assert np.allclose(pred, batch.predicted[i])
        uv, status, conf, didx, _ = trk.step(detect(frames[i], ds, predictions=pred), i)
        assert np.allclose(uv, batch.uv[i]) and (status == PointStatus.TRACKED).all()
        assert np.abs(uv - P[i]).max() < 0.1
