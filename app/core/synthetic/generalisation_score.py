"""Scoring a processed take of the generalisation set against its truth: the bars every take must meet.

The takes themselves are made by :mod:`app.core.synthetic.generalisation`.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np


def _apart(uv, vis, radius) -> np.ndarray:
    """(F, M) bool: the marker is visible and its blob touches no other visible marker's."""
    d = np.linalg.norm(uv[:, :, None, :] - uv[:, None, :, :], axis=-1)          # (F, M, M)
    touch = d < (radius[:, :, None] + radius[:, None, :])
    touch &= vis[:, None, :] & vis[:, :, None]
    idx = np.arange(uv.shape[1])
    touch[:, idx, idx] = False
    return vis & ~touch.any(axis=2)


def load_take(take_dir) -> tuple[dict, dict]:
    """(take.json, truth arrays) of a take folder."""
    d = Path(take_dir)
    take = json.loads((d / "take.json").read_text())
    with np.load(d / "truth.npz", allow_pickle=False) as z:
        truth = {kk: z[kk] for kk in z.files}
    return take, truth


def evaluate(take_dir, result, max_detail: int = 40) -> dict:
    """Score a processed take (``TrialResult``) against the truth of ``take_dir``.

    ``exchanges``: camera × sample × marker where the labelled 2-D point is
    nearer another (visible) marker's true projection than its own — a label
    exchange left; ``rms_3d_mm`` over the 3-D points; ``angle_rms_deg`` per
    angle over the samples where the angle exists in truth and result;
    ``missing_pct``: of the marker-samples on the sampling grid where both
    cameras have a frame and see the marker — visible, and its blob apart from
    every other visible marker's (centres at least the two radii apart: two
    touching blobs are one blob, whose centre is neither marker's) — the
    percentage without a 3-D point (a grid sample absent from the result
    counts as missing; ``merged`` counts the marker-samples left out as
    touching); ``points_without_frame``: 3-D points where a camera has no frame
    or the marker is hidden in a camera (must be 0); ``status``: per camera the
    count of each point status.
    """
    from app.core.ident.track_types import PointStatus


    take, t = load_take(take_dir)
    k = int(take["offset"])
    n = [int(x) for x in take["frames"]]
    frame1_all = t["frame1_all"]
    first1 = int(frame1_all[0])
    P_all, A_all = t["P_all_mm"], t["angles_all_deg"]
    uv_t = [t["uv1_px"], t["uv2_px"]]
    vis_t = [t["visible1"], t["visible2"]]
    fr = np.asarray(result.frames, np.int64)
    S = len(fr)
    M = 7
    own = [fr.copy(), fr + k]                         # each camera's own frame of each sample (truth's view)
    has = [(o >= 0) & (o < n[c]) for c, o in enumerate(own)]
    vis = np.zeros((2, S, M), bool)
    for c in range(2):
        vis[c][has[c]] = vis_t[c][own[c][has[c]]]
    row = fr - first1
    in_truth = (row >= 0) & (row < len(P_all))
    xyz = np.asarray(result.rec.xyz, float)
    finite = np.all(np.isfinite(xyz), axis=-1)

    # label exchanges, per camera in its own frames
    exchanges, detail = 0, []
    by_marker: dict[str, int] = {}
    for c, tr in enumerate(result.tracks[:2]):
        uv = np.asarray(tr.uv, float)
        for j in np.flatnonzero(has[c]):
            f = int(own[c][j])
            true = uv_t[c][f]
            for m in range(M):
                q = uv[j, m]
                if not np.all(np.isfinite(q)):
                    continue
                d = np.hypot(*(true - q).T)
                others = [x for x in range(M) if x != m and vis_t[c][f, x]]
                if not others:
                    continue
                o = others[int(np.argmin(d[others]))]
                if d[o] < d[m]:
                    exchanges += 1
                    key = f"camera{c + 1}:{m + 1}->{o + 1}"
                    by_marker[key] = by_marker.get(key, 0) + 1
                    if len(detail) < max_detail:
                        detail.append({"camera": c + 1, "frame": f, "frame1": int(fr[j]), "marker": m + 1,
                                       "nearest": o + 1, "d_own_px": round(float(d[m]), 2),
                                       "d_nearest_px": round(float(d[o]), 2)})
    # 3-D error
    ok = finite & in_truth[:, None]
    Pt = np.full_like(xyz, np.nan)
    Pt[in_truth] = P_all[row[in_truth]]
    err = np.linalg.norm(xyz - Pt, axis=-1)
    rms3 = float(np.sqrt(np.mean(err[ok] ** 2))) if ok.any() else None
    max3 = float(err[ok].max()) if ok.any() else None
    floor = _calibration_floor(take_dir, take, uv_t, own, has, ok, Pt)
    # angles
    cols = list(result.angles.columns)
    tcols = [str(x) for x in t["angle_columns"]]
    ang = np.asarray(result.angles.values, float)
    At = np.full((S, len(tcols)), np.nan)
    At[in_truth] = A_all[row[in_truth]]
    angle_rms = {}
    for i, name in enumerate(cols):
        if name not in tcols:
            continue
        dd = (ang[:, i] - At[:, tcols.index(name)] + 180.0) % 360.0 - 180.0
        dd = dd[np.isfinite(dd)]
        angle_rms[name] = float(np.sqrt(np.mean(dd ** 2))) if len(dd) else None
    vals = [v for v in angle_rms.values() if v is not None]
    # missing, on the sampling grid
    every = int(take["every"])
    anchor = int(fr[0]) if S else int(take["seed_frames"][0][0])
    f1 = np.arange(-max(k, 0) - every, n[0] + every)
    f1 = f1[(f1 - anchor) % every == 0]
    both = (f1 >= 0) & (f1 < n[0]) & (f1 + k >= 0) & (f1 + k < n[1])
    f1 = f1[both]
    sep_t = [_apart(uv_t[c], vis_t[c], t[f"radius{c + 1}_px"]) for c in range(2)]
    seen = vis_t[0][f1] & vis_t[1][f1 + k]                       # (G, M)
    want = seen & sep_t[0][f1] & sep_t[1][f1 + k]
    pos = {int(f): j for j, f in enumerate(fr)}
    got = np.zeros_like(want)
    for g, f in enumerate(f1):
        j = pos.get(int(f))
        if j is not None:
            got[g] = finite[j]
    n_want = int(want.sum())
    n_missing = int((want & ~got).sum())
    # 3-D points that must not exist
    res_own = np.asarray(result.own_frames)
    no_frame = np.zeros((S, M), bool)
    for c in range(2):
        no_frame |= ~has[c][:, None] | ~vis[c]
        if res_own.shape[0] > c:
            no_frame |= (res_own[c] < 0)[:, None]
    no_frame |= ~in_truth[:, None]
    phantom = int((finite & no_frame).sum())
    status = []
    for tr in result.tracks:
        st = np.asarray(tr.status)
        status.append({s.label: int((st == int(s)).sum()) for s in PointStatus if (st == int(s)).any()})
    return {
        "variant": take["variant"], "seed": take["seed"], "samples": S,
        "exchanges": int(exchanges), "exchanges_by_marker": by_marker, "exchange_detail": detail,
        "rms_3d_mm": rms3, "max_3d_mm": max3, "rms_3d_floor_mm": floor,
        "angle_rms_deg": angle_rms, "worst_angle_rms_deg": max(vals) if vals else None,
        "missing_pct": 100.0 * n_missing / n_want if n_want else 0.0,
        "missing": n_missing, "expected_points": n_want, "merged": int((seen & ~want).sum()),
        "points_without_frame": phantom,
        "status": status,
    }


def _calibration_floor(take_dir, take, uv_t, own, has, ok, Pt) -> float | None:
    """3-D RMS (mm) of the true projections reconstructed with the take's calibrations, over the
    points the result has: the part of the error that no tracker can remove."""
    from app.core.calib.calibration import Calibration
    from app.core.calib.triangulate import reconstruct

    both = has[0] & has[1]
    sel = ok & both[:, None]
    if not sel.any():
        return None
    cals = [Calibration.load(Path(take_dir) / x) for x in take["calibrations"]]
    js = np.flatnonzero(both)
    uv = np.stack([uv_t[c][own[c][js]] for c in range(2)])                 # (2, J, 7, 2)
    xyz = reconstruct(cals, uv).xyz
    e = np.linalg.norm(xyz - Pt[js], axis=-1)[sel[js]]
    return float(np.sqrt(np.mean(e ** 2))) if len(e) else None


#: The bars a take must meet: no exchange left, 3-D and angle RMS, missing points, points without a frame.
BARS = {"exchanges": 0, "rms_3d_mm": 0.4, "angle_rms_deg": 0.4, "missing_pct": 2.0, "points_without_frame": 0}


def failures(score: dict) -> list[str]:
    """The bars ``score`` misses, in words (empty: it passes)."""
    out = []
    if score["exchanges"] > BARS["exchanges"]:
        out.append(f"{score['exchanges']} label exchanges ({score['exchanges_by_marker']})")
    if score["rms_3d_mm"] is None or score["rms_3d_mm"] > BARS["rms_3d_mm"]:
        fl = score.get("rms_3d_floor_mm")
        why = "" if fl is None else f" (the calibrations alone give {fl:.3f} mm)"
        out.append(f"3-D RMS {score['rms_3d_mm'] if score['rms_3d_mm'] is None else round(score['rms_3d_mm'], 3)}"
                   f" mm > {BARS['rms_3d_mm']}{why}")
    for name, v in score["angle_rms_deg"].items():
        if v is None or v > BARS["angle_rms_deg"]:
            out.append(f"{name} RMS {v if v is None else round(v, 3)}° > {BARS['angle_rms_deg']}")
    if score["missing_pct"] > BARS["missing_pct"]:
        out.append(f"missing {score['missing_pct']:.2f} % > {BARS['missing_pct']}")
    if score["points_without_frame"] != BARS["points_without_frame"]:
        out.append(f"{score['points_without_frame']} 3-D points without a frame")
    return out
