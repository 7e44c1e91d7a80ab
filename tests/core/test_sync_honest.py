"""An honest camera sync (issue 14): offsets with evidence and a verdict, field-parity
compensation for interlaced field footage, verification by track residuals, and
``probe`` noticing doubled lines and field parity.

The footage is rendered by :mod:`app.core.synthetic.interlace`: 720 × 220
frames, each one field with its lines doubled, the fields alternating (and so
alternately 3 and 1 field periods apart), 25 frames/s, 2-8 px markers on a
kicking leg, a dotted ball, a textured ground with white lines.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from app import cli
from app.core.calib.calibration import Calibration
from app.core.errors import ArmcapError
from app.core.sync.offset import SyncResult, SyncUncertain, choose_offset, estimate_offset
from app.core.sync.verify import verify_offset
from app.core.synthetic.interlace import FieldScene, field_cameras, render_field_take
from app.core.video.fields import field_structure, is_line_doubled
from app.core.video.motion import detect_parity, motion_energies, motion_energy
from app.core.video.probe import probe
from app.core.video.source import open_video

TRUE_OFFSET = -4          # as in the issue: camera-2 frame = camera-1 frame − 4


@pytest.fixture(scope="module")
def kick(tmp_path_factory):
    d = tmp_path_factory.mktemp("fieldkick")
    return render_field_take(d, offset=TRUE_OFFSET, n_frames=(64, 53), mode="alternate", motion="kick")


@pytest.fixture(scope="module")
def periodic(tmp_path_factory):
    d = tmp_path_factory.mktemp("fieldswing")
    return render_field_take(d, offset=-6, n_frames=(64, 53), mode="alternate", motion="periodic")


def test_rendered_field_footage_looks_like_the_real_thing(kick):
    with open_video(kick.paths[0]) as src:
        assert (src.width, src.height, src.fps, len(src)) == (720, 220, 25.0, 64)
        img = src.frame(30)
    pair = np.abs(img[0::2].astype(int) - img[1::2]).mean()                  # rows 2k, 2k+1 ...
    cross = np.abs(img[1:-1:2].astype(int) - img[2::2]).mean()               # ... vs rows 2k+1, 2k+2
    assert pair < 0.25 * cross                                               # nearly equal (JPEG noise)
    assert is_line_doubled(field_structure(img)) is True
    for uv in kick.uv:                                                       # every marker in view
        assert np.isfinite(uv).all() and ((uv >= 0) & (uv < [720, 220])).all()
    speed = np.linalg.norm(np.diff(kick.uv[0], axis=0), axis=-1).max(axis=0)
    assert speed[2] > 20 and speed[0] < 1                                    # the ankle kicks, the hip stays


def test_naive_score_is_fooled_compensated_sync_is_right_and_says_why(kick):
    v1, v2 = kick.paths
    naive = estimate_offset(motion_energy(v1), motion_energy(v2), max_lag=30, window=None)
    assert naive.offset != TRUE_OFFSET                 # the field parity fools the plain motion score ...
    assert naive.verdict == "weak"                     # ... but it is flagged, not used silently

    res = choose_offset(v1, v2, max_lag=30)            # require="confident": raises unless confident
    assert res.offset == TRUE_OFFSET and res.verdict == "confident", res.explain()
    assert res.parity["step"] == 2                     # scored on same-parity frames
    assert all(d["period"] == 2 for d in res.parity["detected"])
    assert res.margin >= 0.1 and res.score > 0.9
    assert res.runner_up_lag is not None and abs(res.runner_up_lag - res.offset) > 1
    assert res.details["uncompensated"]["offset"] != TRUE_OFFSET

    d = res.to_dict(64, 53)
    json.dumps(d, allow_nan=False)
    ev = d["evidence"]
    assert d["offsets"] == [0, TRUE_OFFSET]
    assert ev["verdict"] == "confident" and ev["reasons"] == []
    assert ev["runner_up"] == {"lag": res.runner_up_lag, "score": pytest.approx(res.second_best_score, abs=1e-6)}
    assert ev["margin"] == pytest.approx(res.margin, abs=1e-6)
    assert ev["parity"]["step"] == 2 and "fields alternate" in ev["parity"]["detected"][0]["why"]
    assert ev["lag_range"] == [-30, 30] and len(ev["scores"]) == 61
    assert all(s is None or s == round(s, 3) for s in ev["scores"])      # compact curve


def test_odd_offset_of_alternating_fields_is_within_a_frame_and_not_falsely_verified(tmp_path):
    """With an odd offset every pair of alternating-field frames is half a frame apart,
    whatever the lag: the motion score lands within a frame, and the tracks must not
    verify a wrong lag."""
    take = render_field_take(tmp_path, offset=-3, n_frames=(64, 53))
    res = choose_offset(*take.paths, require="any")
    assert abs(res.offset - (-3)) <= 1 and res.parity["step"] == 2
    rng = np.random.default_rng(0)
    uv1, uv2 = (u + rng.normal(0, 0.3, u.shape) for u in take.uv)
    v = verify_offset(uv1, np.arange(64), uv2, np.arange(53), [Calibration(L=c.L) for c in take.cameras],
                      res.offset)
    assert v["best_offset"] == -3
    assert v["verdict"] in ("ambiguous", "refined") if res.offset != -3 else v["verdict"] != "refined"


def test_parity_can_be_forced_and_the_forced_naive_one_is_weak(kick):
    res = choose_offset(*kick.paths, parity=1, require="any")
    assert res.parity["step"] == 1 and res.verdict != "confident" and res.reasons
    with pytest.raises(SyncUncertain) as err:
        choose_offset(*kick.paths, parity=1)
    assert err.value.result.offset == res.offset and "--offset" in str(err.value)
    assert isinstance(err.value, ArmcapError)


def test_periodic_motion_without_an_event_is_flagged_not_accepted(periodic):
    with pytest.raises(SyncUncertain) as err:
        choose_offset(*periodic.paths)
    res = err.value.result
    assert res.verdict == "weak" and res.reasons
    assert "cannot trust the automatic camera offset" in str(err.value)
    res = choose_offset(*periodic.paths, require="any")
    d = res.to_dict()
    assert d["evidence"]["verdict"] == "weak" and d["evidence"]["reasons"]


def test_still_take_is_flagged():
    take = render_field_take(None, offset=-3, n_frames=(40, 36), motion="still")
    with pytest.raises(ArmcapError):
        choose_offset(*take.paths)


def test_two_peaks_four_lags_apart_are_weak():
    """The issue's failure: two lags 4 apart scoring within 0.003."""
    rng = np.random.default_rng(3)
    n = 80
    base = 1.0 + 0.01 * rng.normal(size=n + 40)
    for c in (30, 34):                                  # two equal bursts 4 frames apart
        base[c:c + 3] += 1.0
    e1 = base[20:20 + n].copy()
    e2 = base[20 - 4:20 - 4 + n].copy()
    e2[10:13] += 1.0                                    # a burst camera 1 does not see
    res = estimate_offset(e1, e2, max_lag=20, window=None)
    assert res.runner_up_lag is not None and abs(res.runner_up_lag - res.offset) >= 2
    assert res.verdict == "weak" and any("nearly as well" in r for r in res.reasons)
    # a clean single event is confident
    e2c = base[20 - 4:20 - 4 + n]
    clean = estimate_offset(e1, e2c, max_lag=20, window=None)
    assert clean.offset == 4 and clean.verdict == "confident"


def test_best_lag_at_the_end_of_the_range_is_weak():
    rng = np.random.default_rng(4)
    base = 1.0 + 0.01 * rng.normal(size=200)
    base[70:130] += np.hanning(60)                        # a slow swell, no sharp event
    e1, e2 = base[60:160], base[60 - 25:160 - 25]        # true offset 25, searched only ±10
    res = estimate_offset(e1, e2, max_lag=10, window=None)
    assert res.verdict == "weak" and any("end of the searched lags" in r for r in res.reasons)


def test_old_constructor_still_judges():
    res = SyncResult(offset=2, score=0.95, second_best_score=0.3, lags=np.arange(-5, 6),
                     scores=np.linspace(0, 1, 11))
    assert res.verdict == "confident" and res.confident
    res = SyncResult(offset=2, score=0.95, second_best_score=0.9, lags=np.arange(-5, 6),
                     scores=np.linspace(0, 1, 11))
    assert res.verdict == "weak"


def test_detect_parity_on_curves():
    rng = np.random.default_rng(5)
    n = 120
    e1 = 2.0 + 0.02 * rng.normal(size=n)
    e2 = 2.0 + 0.02 * rng.normal(size=n)
    e4 = 2.0 + 0.02 * rng.normal(size=n)
    assert detect_parity({1: e1, 2: e2, 4: e4})["period"] == 1
    assert detect_parity({1: e1 * 1.6, 2: e2, 4: e4})["period"] == 2          # successive frames differ more
    cyc = e1 + 0.3 * (np.arange(n) % 2)                                        # alternating change
    out = detect_parity({1: cyc, 2: e2 + 0.15, 4: e4 + 0.15})
    assert out["period"] == 2 and out["cycle_strength"]["2"] > 0.5
    four = e1 + 0.3 * (np.arange(n) % 4 == 0)                                  # a 4-frame cycle
    assert detect_parity({1: four, 2: e2 + 0.07, 4: e4 + 0.07})["period"] == 4
    # fields in pairs (0,0,1,1): every second successive pair is the same field, frames 2 apart never are
    pairs = e1 * np.where(np.arange(n) % 2 == 0, 1.6, 1.0)
    out = detect_parity({1: pairs, 2: e2 * 1.6, 4: e4})
    assert (out["period"], out["step"], out["clean"]["1"], out["clean"]["2"]) == (4, 1, [1, 3], [])
    assert out["clean"]["4"] == [0, 1, 2, 3] and "pairs" in out["why"]


def test_motion_energies_steps_agree_with_motion_energy(kick):
    with open_video(kick.paths[0]) as src:
        frames = [src.frame(i) for i in range(20)]
    E = motion_energies(frames, steps=(1, 2, 4))
    assert np.allclose(E[1], motion_energy(frames), equal_nan=True)
    assert np.isnan(E[2][:2]).all() and np.isfinite(E[2][2:]).all() and np.isnan(E[4][:4]).all()
    assert np.allclose(E[2], motion_energy(frames, step=2), equal_nan=True)
    # alternating fields: frames one apart differ much more than frames two apart
    assert np.nanmedian(E[1]) > 1.5 * np.nanmedian(E[2])


# ----------------------------------------------------------------------------- verification by tracks
def _tracks(true_offset=TRUE_OFFSET, motion="kick", n=(64, 53), noise=0.3, seed=0):
    cams = field_cameras()
    scene = FieldScene(motion=motion, kick_s=1.2)
    rng = np.random.default_rng(seed)
    t1 = np.arange(n[0]) / 25.0
    t2 = (np.arange(n[1]) - true_offset) / 25.0          # camera-2 frame n + offset = camera-1 frame n
    uv1 = cams[0].project(scene.points(t1)) + rng.normal(0, noise, (n[0], 4, 2))
    uv2 = cams[1].project(scene.points(t2)) + rng.normal(0, noise, (n[1], 4, 2))
    return uv1, uv2, [Calibration(L=c.L) for c in cams]


def test_verify_offset_residual_minimum_at_the_true_lag():
    uv1, uv2, cals = _tracks()
    uv1[20:24, 1] = np.nan                               # gaps are fine
    f1, f2 = np.arange(len(uv1)), np.arange(len(uv2))
    v = verify_offset(uv1, f1, uv2, f2, cals, TRUE_OFFSET)
    assert v["verdict"] == "verified" and v["best_offset"] == TRUE_OFFSET, v["reason"]
    assert v["lags"] == list(range(TRUE_OFFSET - 3, TRUE_OFFSET + 4))
    r = np.array(v["residual_px"], float)
    assert np.argmin(r) == 3 and r[3] < 0.4 and np.all(np.delete(r, 3) > 1.3 * r[3])
    assert v["runner_up"]["offset"] != TRUE_OFFSET and min(v["points"]) >= 8
    json.dumps(v, allow_nan=False)

    # a wrong offset from the motion score is refined to the right one
    for wrong in (TRUE_OFFSET - 1, TRUE_OFFSET + 2):
        v = verify_offset(uv1, f1, uv2, f2, cals, wrong)
        assert v["verdict"] == "refined" and v["best_offset"] == TRUE_OFFSET, (wrong, v["reason"])
    # the wrong offset (-23) lies far outside: the tracks do not pretend to know
    v = verify_offset(uv1, f1, uv2, f2, cals, -23)
    assert v["verdict"] == "ambiguous"
    v = verify_offset(uv1, f1, uv2, f2, cals, -23, lags=range(-22, 23))
    assert v["verdict"] == "refined" and v["best_offset"] == TRUE_OFFSET


def test_verify_offset_on_tracks_with_their_own_frame_numbers():
    uv1, uv2, cals = _tracks()
    keep2 = np.arange(5, 50)                              # camera 2 tracked on part of its frames only
    v = verify_offset(uv1[10:60], np.arange(10, 60), uv2[keep2], keep2, cals, TRUE_OFFSET + 1)
    assert v["verdict"] == "refined" and v["best_offset"] == TRUE_OFFSET


def test_verify_offset_is_ambiguous_when_nothing_moves():
    uv1, uv2, cals = _tracks(motion="still")
    v = verify_offset(uv1, np.arange(64), uv2, np.arange(53), cals, TRUE_OFFSET)
    assert v["verdict"] == "ambiguous" and v["best_offset"] is None and "hardly move" in v["reason"]
    with pytest.raises(ArmcapError, match="different numbers of markers"):
        verify_offset(uv1, np.arange(64), uv2[:, :2], np.arange(53), cals, 0)


def test_sync_result_with_verification(kick):
    rng = np.random.default_rng(2)
    uv1, uv2 = (u + rng.normal(0, 0.3, u.shape) for u in kick.uv)        # the take's own marker tracks
    cals = [Calibration(L=c.L) for c in kick.cameras]
    res = choose_offset(*kick.paths, parity=1, require="any")          # a weak (wrong) motion offset
    assert res.verdict != "confident"
    v = verify_offset(uv1, np.arange(64), uv2, np.arange(53), cals, res.offset,
                      lags=range(-40, 41))
    assert v["verdict"] == "refined" and v["best_offset"] == TRUE_OFFSET
    fixed = res.with_verification(v)
    assert fixed.offset == TRUE_OFFSET and fixed.verdict == "confident"
    assert fixed.details["motion_offset"] == res.offset and "refined by the tracks" in fixed.reasons[0]
    assert res.offset != TRUE_OFFSET                                    # the original is untouched
    d = fixed.to_dict()
    json.dumps(d, allow_nan=False)
    assert d["offsets"] == [0, TRUE_OFFSET] and d["evidence"]["verification"]["verdict"] == "refined"
    good = choose_offset(*kick.paths)
    v = verify_offset(uv1, np.arange(64), uv2, np.arange(53), cals, good.offset)
    assert good.with_verification(v).verdict == "confident" and v["verdict"] == "verified"
    s1, s2, _ = _tracks(motion="still")
    still = verify_offset(s1, np.arange(64), s2, np.arange(53), cals, res.offset)
    kept = res.with_verification(still)
    assert kept.verdict == res.verdict and kept.offset == res.offset


# ----------------------------------------------------------------------------- probe
def test_probe_reports_line_doubling_and_field_parity(kick, capsys):
    info = probe(kick.paths[0])
    f = info["fields"]
    assert f["line_doubled"] is True and f["line_doubled_frames"] == f["frames_examined"] == 64
    assert f["interlaced"] is False and f["parity_period"] == 2
    assert f["kind"] == "alternating fields, lines doubled"
    assert "sync" in f["note"] and "changes over 2 frames" in f["note"]
    assert cli.main(["probe", str(kick.paths[1]), "--compact", "--field-frames", "30"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["fields"]["frames_examined"] == 30 and out["fields"]["line_doubled"] is True


def test_probe_tells_woven_single_field_and_progressive_apart(tmp_path):
    kinds = {}
    for mode in ("woven", "top", "progressive"):
        (tmp_path / mode).mkdir()
        take = render_field_take(tmp_path / mode, offset=0, n_frames=(48, 4), mode=mode)
        f = probe(take.paths[0])["fields"]
        kinds[mode] = (f["line_doubled"], f["interlaced"], f["parity_period"])
    assert kinds["woven"] == (False, True, 1)           # comb teeth on the kick
    assert kinds["top"] == (True, False, 1)             # one field, always the same: nothing for sync to do
    assert kinds["progressive"] == (False, False, 1)


# ----------------------------------------------------------------------------- the field stand-in of issue 14
def test_field_stand_in_with_fields_in_pairs(tmp_path):
    """:mod:`app.core.synthetic.field` (the issue's stand-in): fields in pairs 0,0,1,1 - the
    4-frame cycle of the real footage - and a run-up that keeps everything moving."""
    from app.core.synthetic import field

    field.render_field_take(tmp_path, offset=TRUE_OFFSET, parity="pairs")
    v1, v2 = tmp_path / "camera1.avi", tmp_path / "camera2.avi"
    naive = estimate_offset(motion_energy(v1), motion_energy(v2), max_lag=30, window=None)
    assert naive.offset != TRUE_OFFSET and naive.verdict == "weak"
    res = choose_offset(v1, v2)
    assert res.offset == TRUE_OFFSET and res.verdict == "confident", res.explain()
    assert res.parity["step"] == 1 and all(len(p) == 2 for p in res.parity["phases"])   # same-field pairs only
    assert probe(v1)["fields"]["parity_period"] in (2, 4) and probe(v1)["fields"]["line_doubled"]

    truth = np.load(tmp_path / "truth.npz")
    cals = [Calibration(L=truth["L1"]), Calibration(L=truth["L2"])]
    rng = np.random.default_rng(0)
    uv1 = truth["img_uv1_px"] + rng.normal(0, 0.3, truth["img_uv1_px"].shape)     # a detector's centroids
    uv2 = truth["img_uv2_px"] + rng.normal(0, 0.3, truth["img_uv2_px"].shape)
    f1, f2 = np.arange(len(uv1)), np.arange(len(uv2))
    v = verify_offset(uv1, f1, uv2, f2, cals, res.offset)
    assert v["verdict"] == "verified", v["reason"]
    r = dict(zip(v["lags"], v["residual_px"]))
    assert r[TRUE_OFFSET] < 0.5 and min(r[TRUE_OFFSET - 1], r[TRUE_OFFSET + 1]) > 0.9    # as on the real footage
    assert verify_offset(uv1, f1, uv2, f2, cals, -23, lags=range(-22, 23))["best_offset"] == TRUE_OFFSET
