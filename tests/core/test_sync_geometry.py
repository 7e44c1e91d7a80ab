"""The camera offset from the tracks' geometry (app.core.sync.geometry), its fraction of a frame,
the 3-D pairing at that fraction, and the residual gate that follows the calibration."""
from __future__ import annotations

import json

import numpy as np
import pytest

from app.core.calib.calibration import Calibration, calibrate
from app.core.sync.geometry import geometric_offset, tracks_at
from app.core.synthetic import field as FF
from app.core.synthetic import generalisation as G


def _calibrations(cams, names, xyz, rng, noise_px=0.05):
    return [calibrate(names, xyz, c.project(xyz) + rng.normal(0, noise_px, (len(xyz), 2))) for c in cams]


def _cut(cams, P, k, rng, noise_px=0.2, drop=0.03):
    """Each camera's own 2-D tracks of the instants P (T, M, 3) when camera-2 frame n + k shows
    camera-1 frame n: a detector's noise and a few lost points (gaps stay NaN)."""
    a1, a2 = max(k, 0), max(-k, 0)
    out = []
    for c, a in ((0, a1), (1, a2)):
        uv = cams[c].project(P[a:]) + rng.normal(0, noise_px, P[a:].shape[:2] + (2,))
        uv[rng.random(uv.shape[:2]) < drop] = np.nan
        out.append((uv, np.arange(len(uv))))
    return out


def _takes():
    """(variant, seed, offset, first instant): every variant of the generalisation set with a camera
    up to 60 frames late, each also without its sync jerk (cut after it)."""
    rng = np.random.default_rng(21)
    for variant, seed in G.fixed_set():
        plan = G.plan_take(variant, seed)
        T, sync = plan["T"], plan["motion"].events["sync"]
        late = 60 if T - 60 >= 45 else 40
        yield variant, seed, -late, 0                           # camera 2 starts `late` frames late
        yield variant, seed, int(rng.integers(20, 46)), 0       # camera 1 starts late
        rest = T - (sync + 2)
        yield variant, seed, -min(60, rest - 40) * int(rng.choice([-1, 1])), sync + 2   # no sync jerk


def test_the_geometry_finds_the_offset_on_every_generalisation_take():
    found = []
    for variant, seed, k, start in _takes():
        plan = G.plan_take(variant, seed)
        rng = np.random.default_rng([seed, abs(k), start])
        names, xyz = G.control_frame(plan["p"])
        cals = _calibrations(plan["cams"], names, xyz, rng)
        (uv1, f1), (uv2, f2) = _cut(plan["cams"], plan["P_all"][start:], k, rng)
        g = geometric_offset(uv1, f1, uv2, f2, cals)
        found.append((variant, k, start, g.offset, g.verdict))
        assert g.offset == k and g.verdict == "confident", (variant, seed, k, start, g.explain())
        assert not g.periodic and g.ratio >= 2.0
        assert abs(g.subframe) < 0.1 and not g.subframe_confident         # whole frames: no fraction to use
    assert len(found) == 3 * len(G.fixed_set())
    assert any(s > 0 for *_, s, _, _ in found) and min(k for _, k, *_ in found) <= -60


def test_periodic_motion_is_flagged_and_the_motion_score_chooses():
    cams = FF.field_cameras()
    names, xyz = FF.control_points()
    rng = np.random.default_rng(0)
    cals = _calibrations(cams, names, xyz, rng)
    k = -4
    t1, t2 = (max(k, 0) + np.arange(64)) / FF.FPS, (max(-k, 0) + np.arange(53)) / FF.FPS
    uv1 = cams[0].project(FF.leg_motion(t1, "periodic")["markers"]) + rng.normal(0, 0.3, (64, 2, 2))
    uv2 = cams[1].project(FF.leg_motion(t2, "periodic")["markers"]) + rng.normal(0, 0.3, (53, 2, 2))
    g = geometric_offset(uv1, np.arange(64), uv2, np.arange(53), cals)
    assert g.periodic and g.verdict == "ambiguous" and g.period == pytest.approx(8.0, abs=0.5)
    assert k in [m for m, _ in g.minima] and "periodic motion" in g.explain()
    chosen = geometric_offset(uv1, np.arange(64), uv2, np.arange(53), cals, prior=(k, "confident"))
    assert chosen.offset == k and chosen.verdict == "confident" and "motion score" in chosen.chosen_by
    weak = geometric_offset(uv1, np.arange(64), uv2, np.arange(53), cals, prior=(k, "weak"))
    assert weak.verdict == "ambiguous"                               # a weak motion score chooses nothing
    kick = [cams[c].project(FF.leg_motion(t, "kick")["markers"]) + rng.normal(0, 0.3, (len(t), 2, 2))
            for c, t in ((0, t1), (1, t2))]
    g = geometric_offset(kick[0], np.arange(64), kick[1], np.arange(53), cals)
    assert g.offset == k and g.verdict == "confident" and not g.periodic


def test_tracks_at_is_exact_on_frames_and_cubic_between():
    f = np.arange(10)
    uv = np.stack([f ** 3 * 0.01, f * 2.0], axis=-1)[:, None, :]            # a cubic in time
    q = np.array([3.0, 4.4, 0.5, 8.6, 12.0])
    out = tracks_at(uv, f, q)
    assert np.allclose(out[0, 0], uv[3, 0])
    assert np.allclose(out[1, 0], [4.4 ** 3 * 0.01, 8.8])                   # four frames around: exact
    assert np.allclose(out[2, 0, 1], 1.0)                                    # at an end: linear
    assert np.isnan(out[4]).all()                                            # outside: a gap
    uv[5] = np.nan
    assert np.isnan(tracks_at(uv, f, [4.5])).all()                           # a gap stays a gap


@pytest.fixture(scope="module")
def late_by_a_fraction(tmp_path_factory):
    """The field stand-in rendered with camera 2 started 7.4 frames late, and a detector's centres
    of each marker in every frame of both videos."""
    from app.core.detect.blobs import detect
    from app.core.detect.settings import DetectSettings
    from app.core.video.source import open_video

    d = tmp_path_factory.mktemp("late74")
    take = FF.render_field_take(d, seed=5, offset=-7, subframe=0.4, n_frames=(56, 46))
    truth = np.load(d / "truth.npz")
    s = DetectSettings(threshold=120, min_area=3, max_area=60, min_roundness=0.2)
    tracks = []
    for c in (1, 2):
        want = truth[f"img_uv{c}_px"]
        uv = np.full(want.shape, np.nan)
        with open_video(d / take["videos"][c - 1]) as src:
            for i in range(len(src)):
                p = detect(src.frame(i), s).as_uv()
                if len(p):
                    dist = np.linalg.norm(p[:, None] - want[i][None], axis=-1)
                    j = dist.argmin(axis=0)
                    ok = dist[j, np.arange(want.shape[1])] < 3.0
                    uv[i, ok] = p[j[ok]]
        tracks.append(uv)
    names = [f"c{i}" for i in range(len(truth["control_xyz_mm"]))]
    cals = [calibrate(names, truth["control_xyz_mm"], truth[f"control_img_uv{c}_px"]) for c in (1, 2)]
    return take, truth, tracks, cals


def test_a_fraction_of_a_frame_is_estimated_and_pairs_the_3d_better(late_by_a_fraction):
    from app.core.pipeline.process import subframe_points
    from app.core.calib.triangulate import reconstruct

    take, truth, (uv1, uv2), cals = late_by_a_fraction
    f1, f2 = np.arange(len(uv1)), np.arange(len(uv2))
    g = geometric_offset(uv1, f1, uv2, f2, cals)
    assert g.offset in (-7, -8) and g.verdict == "confident", g.explain()
    assert g.offset_exact == pytest.approx(-7.4, abs=0.1) and g.subframe_confident, g.explain()
    # the 3-D at camera 1's frames: camera 2 at the whole lag, and interpolated at the fraction
    own = f1 + g.offset
    own = np.where((own >= 0) & (own < len(uv2)), own, -1)
    plain, _ = subframe_points(uv2, f2, own, 0.0)
    inter, flag = subframe_points(uv2, f2, own, g.subframe)
    assert flag.any() and not flag[own < 0].any()
    err = {}
    kick = int(truth["kick_frame1"])
    near = np.abs(f1 - kick) <= 6                                           # around the kick
    for name, b in (("whole", plain), ("fraction", inter)):
        xyz = reconstruct(cals, np.stack([uv1, b])).xyz
        e = np.linalg.norm(xyz - truth["P1_mm"], axis=-1)[near]
        err[name] = float(np.sqrt(np.nanmean(e ** 2)))
    assert err["fraction"] < 0.7 * err["whole"], err


def test_the_default_gate_follows_the_calibration(late_by_a_fraction):
    from app.core.ident.gates import GATE_FLOOR_MM, calibration_gate_mm, control_point_error_mm

    *_, cals = late_by_a_fraction                     # a calibration frame built 2 mm off its drawing
    err, how = control_point_error_mm(cals)
    gate, text = calibration_gate_mm(cals)
    assert err > 1.0 and "shared control points" in how
    assert gate == pytest.approx(max(GATE_FLOOR_MM, 3 * err), abs=1e-3) and "3 ×" in text
    plan = G.plan_take("baseline", 1000)              # the lab: a precise calibration, the floor
    names, xyz = G.control_frame(plan["p"])
    lab = _calibrations(plan["cams"], names, xyz, np.random.default_rng(1))
    assert control_point_error_mm(lab)[0] < 0.5 and calibration_gate_mm(lab)[0] == GATE_FLOOR_MM
    no_points = [Calibration(L=c.L) for c in lab]
    assert calibration_gate_mm(no_points)[0] == GATE_FLOOR_MM


@pytest.mark.slow
def test_process_finds_the_field_offset_from_the_geometry(tmp_path, capsys):
    """The field stand-in (fields in pairs, no help): the motion score is weak; each camera tracked
    alone and the geometry give the true offset, confidently; sync.json, the output and the
    report say so; the default gate comes from the calibration."""
    from app.cli import main
    from tests.core.field_take import field_take

    take, args = field_take(tmp_path / "take", seed=5)
    out = tmp_path / "out"
    assert main(args + ["--out", str(out), "--marker-diameter", "2-9", "--threshold", "120", "--markers", "2"]) == 0
    text = capsys.readouterr().out
    sync = json.loads((out / "sync.json").read_text())
    assert sync["offsets"] == [0, take["offset"]] and sync["decided_by"] == "track-geometry"
    assert sync["geometry"]["verdict"] == "confident" and sync["geometry"]["offset"] == take["offset"]
    assert sync["geometry"]["tracks"] == "each camera alone" and "warning" not in sync
    assert "subframe" in sync and "offset_exact" in sync
    assert "track geometry" in text and "residual gate" in text
    meta = json.loads((out / "trial.json").read_text())
    gates = meta["identification"]["gates"]
    assert gates["residual_mm"] > 3.0 and "calibration" in gates["residual_mm_source"]
