"""From file names to a processed take: the glue the CLI, the demo and the
workbench share (load calibrations and seeds, find the camera offset, build
the :class:`~app.core.pipeline.process.TrialSpec`, run it)."""
from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from app.core.calib.calibration import Calibration
from app.core.detect.settings import DetectSettings
from app.core.errors import ArmcapError
from app.core.ident.track_types import TrackSettings
from app.core.kinematics.angles import initial_deviation
from app.core.pipeline.process import CameraInput, TrialSpec, process_trial, read_seeds


def find_offset(videos, max_lag: int = 30):
    """Camera-2 offset from the motion in both videos (field parity compensated), with its
    evidence and verdict (``confident`` / ``weak`` / ``contradicted``): see :func:`app.core.sync.offset.choose_offset`.
    A weak offset is used provisionally and settled by the tracks after processing (:func:`run_take`)."""
    return motion_offset(videos, max_lag)[:3]


def motion_offset(videos, max_lag: int = 30, fields: bool = False):
    """:func:`find_offset`'s ``(offset, sync.json content, SyncResult)`` and, with ``fields``, whether
    camera 1 weaves two fields per frame (:func:`app.core.video.fields.is_woven` on
    ``FIELD_CHECK_FRAMES`` frames): ``(offset, dict, result, woven)``, woven None without ``fields``.
    The frames the motion score and the woven-field check decode are kept for the take's
    processing (:class:`app.core.pipeline.camera_tracks.SharedFrames`): each is decoded once."""
    from app.core.pipeline.camera_tracks import SharedFrames
    from app.core.sync import offset as sync
    from app.core.video.fields import is_woven
    from app.core.video.source import open_video

    with open_video(videos[0]) as s1, open_video(videos[1]) as s2:
        k1, k2 = SharedFrames(s1, videos[0]), SharedFrames(s2, videos[1])
        res = sync.choose_offset(k1, k2, max_lag=max_lag, require="any")
        woven = is_woven(k1, FIELD_CHECK_FRAMES) if fields else None
    d = res.to_dict()
    d["method"] = "auto"
    return int(res.offset), d, res, woven


def verify_sync(result, max_shift: int = 3):
    """After tracking: check the automatic offset by the triangulation residual at neighbouring lags.

    Returns (verification dict, the offset to use).  ``refined``: another lag makes the cameras'
    rays meet clearly better - use it; ``verified``: the offset stands; ``ambiguous``: the tracks
    cannot tell (the motion verdict decides)."""
    from app.core.sync.verify import verify_offset

    spec = result.spec
    tr = [np.asarray(result.tracks[c].uv) for c in range(2)]
    own = [np.asarray(result.own_frames[c]) for c in range(2)]
    keep = [own[c] >= 0 for c in range(2)]
    v = verify_offset(tr[0][keep[0]], own[0][keep[0]], tr[1][keep[1]], own[1][keep[1]],
                           [cam.calibration for cam in spec.cameras[:2]], int(spec.offsets[1]),
                           lags=range(-max_shift, max_shift + 1))
    best = v.get("best_offset")
    return v, int(spec.offsets[1] if best is None else best)      # None: the tracks cannot tell (a still take)


def _ratios(ratio, C: int) -> list[float] | None:
    """``--ratio``: frames of cameras 2.. per camera-1 frame ("2", "2,0.5", a number or a list)."""
    if ratio is None:
        return None
    try:
        vals = [float(x) for x in (str(ratio).split(",") if not isinstance(ratio, (list, tuple)) else ratio)]
    except ValueError:
        raise ArmcapError(f"--ratio '{ratio}' is not a number of frames per camera-1 frame "
                          "(e.g. 2 for a camera at twice camera 1's rate)") from None
    vals = [1.0] + vals if len(vals) == C - 1 else vals
    if len(vals) != C or vals[0] != 1.0 or not all(v > 0 for v in vals):
        raise ArmcapError(f"--ratio '{ratio}': give one positive ratio for each camera after the first")
    return vals


def build_spec(calibrations, videos, seeds, offset="auto", every=None, threshold=None, detector="modern",
               tracker="assign", m_ratio=1.0 / 3.0, ruler_mm=None, standard_offset=None,
               detect_settings=None, ratio=None, marker_set=None, markers=None, gate_px=None, gate_mm=None,
               detect_from_seeds=None, template=None, **meta) -> TrialSpec:
    """A :class:`TrialSpec` from files.  ``ratio``: how cameras at other frame
    rates pair with camera 1 (their frames per camera-1 frame); without it,
    cameras at different rates are refused.  ``marker_set`` (a file or a
    bundled name) or ``markers`` (N unnamed markers): the arm's seven by default.
    Each camera's seeds are on its own frames (one or two, anywhere)."""
    from app.core.ident.markerset import resolve

    mset = resolve(marker_set, markers)
    cals = [c if isinstance(c, Calibration) else Calibration.load(c) for c in calibrations]
    C = len(cals)
    if len(videos) != C:
        raise ArmcapError(f"{len(videos)} videos for {C} calibrations")
    from app.core.pipeline.auto_seeds import identify_seeds, is_auto
    auto = is_auto(seeds)                        # --seeds auto: identified below, once the offsets are known
    seed_data = None if auto else read_seeds(seeds, C, mset.n) if not isinstance(seeds, list) else seeds
    ratios = _ratios(ratio, C)
    if offset == "auto" or offset is None:
        if C != 2:
            raise ArmcapError("automatic offsets are for two cameras; give --offset for more")
        if ratios is not None and ratios[1] != 1.0:
            raise ArmcapError("the automatic offset compares the cameras frame by frame, so it needs the same "
                              "frame rate; with --ratio give the offset by hand (--offset N, in camera-2 frames)")
        off, evidence, motion, woven = motion_offset(videos, fields=True)
        offsets = [0, off]
    else:
        try:
            offs = [int(x) for x in str(offset).split(",")]
        except ValueError:
            raise ArmcapError(f"--offset '{offset}' is not 'auto' or whole numbers") from None
        offsets = [0] + offs if len(offs) == C - 1 else offs
        evidence = {"method": "manual"}
        motion = woven = None
    if len(offsets) != C:
        raise ArmcapError(f"{len(offsets)} offsets for {C} cameras")
    labels = {"source": "operator"}
    if auto:
        seed_data, labels = identify_seeds(cals, videos, mset, offsets, ratios, every,
                                           detect_settings if detect_settings else None, template, m_ratio,
                                           meta.get("start_frame"))
    first = seed_data[0][0]
    if every is not None:
        if int(every) < 1:
            raise ArmcapError(f"--every {every}: the sampling step must be a whole number >= 1")
        step = int(every)
    else:
        step = int(first[1] - first[0]) if len(first) == 2 else 1
    cams, source = [], []
    if detect_from_seeds is None:                # by default: when no detection setting is given
        detect_from_seeds = detect_settings is None and threshold is None
    for c in range(C):
        ds = detect_settings[c] if detect_settings else DetectSettings(method=detector)
        if threshold is not None:
            ds = DetectSettings(**{**ds.__dict__, "threshold": threshold})
        frames, uv = seed_data[c]
        how = "given"
        if detect_from_seeds and ds.method == "modern":
            ds, how = seeded_detection(videos[c], int(frames[0]), uv[0], ds)
        source.append(how)
        cams.append(CameraInput(Path(videos[c]), cals[c], uv, frames, ds))
    gates = {k: float(v) for k, v in (("gate_px", gate_px), ("gate_mm", gate_mm)) if v is not None}
    for k, v in gates.items():
        if not v > 0:
            raise ArmcapError(f"--{k.replace('_', '-')} {v:g}: a residual gate must be positive")
    if gate_mm is None:                          # the default mm gate follows the calibration's own error
        from app.core.ident.gates import calibration_gate_mm
        gates["gate_mm"], gates["gate_source"] = calibration_gate_mm(cals)
    else:
        gates["gate_source"] = f"{float(gate_mm):g} mm (given: --gate-mm)"
    if ruler_mm is not None and not ruler_mm > 0:
        raise ArmcapError(f"--ruler-mm {ruler_mm:g}: the 5-6 distance must be positive")
    # sampling every k-th frame: the modern tracker still follows every frame (far smaller motion
    # between its steps), the output is every k-th; the thesis's baseline steps k frames as it did
    dense = tracker != "thesis" and step > 1
    return TrialSpec(cameras=cams, offsets=offsets, every=step, track=track_settings(tracker, 1 if dense else step),
                     dense=dense,
                     m_ratio=m_ratio, ruler_mm=ruler_mm, standard_offset_deg=standard_offset, sync=evidence,
                     ratios=ratios, markers=mset, sync_result=motion, woven=woven, detect_source=source, seed_labels=labels,
                     **gates, **meta)


#: A seed's blob more than this times the seeds' median area has joined something else (skin, clothing).
JOINED_AREA = 1.6


def _own_blobs(img, uv, settings) -> int:
    """How many of the seeds ``uv`` (N, 2) have a blob of their own at ``settings``: one detected
    within the seed snap distance, not more than JOINED_AREA times the seeds' median blob area."""
    from app.core.detect.blobs import detect
    from app.core.ident.take import SEED_SNAP_PX

    found = detect(img, settings)
    p = found.as_uv()
    if not len(p):
        return 0
    d = np.hypot(p[:, None, 0] - uv[None, :, 0], p[:, None, 1] - uv[None, :, 1])
    k = np.argmin(d, axis=0)
    near = d[k, np.arange(len(uv))] <= SEED_SNAP_PX
    if not near.any():
        return 0
    area = np.asarray(found.area, float)[k]
    return int((near & (area <= JOINED_AREA * np.median(area[near]))).sum())


def seeded_detection(video, frame: int, uv, base: DetectSettings) -> tuple[DetectSettings, str]:
    """A camera's detection settings checked on its first seed frame and the operator's labels
    there, and how they were chosen (for ``trial.json``).  Where ``base`` gives every labelled
    marker a blob of its own it is kept.  Where it does not - skin or clothing beside a marker
    brighter than ``base``'s threshold joins the marker's blob (twice its area, its centre off) -
    the settings of :func:`app.core.detect.suggest.suggest_detection` are taken, with the threshold
    near the bottom of the band that takes the markers (a tenth of the way up: the blobs keep most
    of their pixels, the centres stay steady), if they give more seeds a blob of their own."""
    from app.core.detect.suggest import suggest_detection
    from app.core.video.source import open_video

    try:
        with open_video(video) as src:
            img = src.frame(int(frame))
    except ArmcapError:
        return base, "given (the seed frame could not be read to check it)"
    uv = np.asarray(uv, float).reshape(-1, 2)
    uv = uv[np.isfinite(uv).all(axis=1)]
    n = len(uv)
    have = _own_blobs(img, uv, base)
    if have >= n:
        return base, "given"
    s, text = suggest_detection(img, uv, base=base, position=0.1)
    if _own_blobs(img, uv, s) <= have:
        return base, (f"given (threshold {base.threshold} gives {have} of the {n} seeds of frame {int(frame)} a "
                      "blob of their own; the settings suggested from them give no more)")
    first = text.splitlines()[0] if text else ""
    return s, (f"from the seeds of frame {int(frame)}: threshold {s.threshold}, blobs {s.min_area:g}-{s.max_area:g} px"
               + (f", background {s.background}" if s.background != base.background else "")
               + f" (threshold {base.threshold} gave {have} of the {n} seeds a blob of their own; {first})")


def run_take(calibrations, videos, seeds, progress=None, should_stop=None, on_sample=None, **kw):
    """Build the spec and process the take.  An automatic offset is verified by the tracks
    afterwards: a clearly better lag ('refined') is taken and the take processed again with
    it; a weak motion offset the tracks cannot confirm is kept but flagged in sync.json."""
    spec = build_spec(calibrations, videos, seeds, **kw)
    return process_spec(spec, progress=progress, should_stop=should_stop, on_sample=on_sample)


def process_spec(spec, progress=None, should_stop=None, on_sample=None):
    """One engine for the command line, the workbench and the studies: an automatic offset the
    motion score is not confident about is first found from the geometry of each camera's own
    tracks (:func:`offset_from_geometry`); the take is processed, then its offset settled by its
    tracks (:func:`settle_sync`)."""
    spec, fields = offset_from_fields(spec, should_stop=should_stop)
    spec = offset_from_geometry(spec, should_stop=should_stop)
    res = process_trial(spec, progress=progress, should_stop=should_stop, on_sample=on_sample)
    if fields is not None:                       # interlaced: the offset in fields, the 3-D at field instants
        if not res.stopped:
            from app.core.pipeline.process import pair_fields
            res, n = pair_fields(res, fields, spec.field_offset)
            res.spec.sync["fields"]["paired_points"] = n
    else:
        res = settle_sync(res, progress=progress, should_stop=should_stop, on_sample=on_sample)
        from app.core.pipeline.lag_check import check_lag_step
        res = check_lag_step(res, should_stop=should_stop)   # frames lost without a time-stamp gap: one offset cannot pair it all
    res.ident["seeds"] = spec.seed_labels        # the operator's labels, or the automatic identification's
    return res


def _auto_pair(spec) -> bool:
    """An automatic offset between two cameras at one frame rate (what the geometry can settle)."""
    return spec.sync_result is not None and len(spec.cameras) == 2 and spec.ratio(1) == 1.0


def _geometry_sync(spec, geo, motion, how: str) -> dict:
    """sync.json content for an offset decided by the geometry (the motion evidence kept beside it)."""
    d = motion.to_dict() if motion is not None else {"offsets": [0, int(spec.offsets[1])]}
    d["offsets"] = [0, int(geo.offset)]
    d["method"] = "auto"
    d["decided_by"] = "track-geometry"
    d["geometry"] = {**geo.to_dict(), "tracks": how}
    # the search over every lag is the verification by the tracks, over the whole range
    d["verification"] = {"verdict": "verified", "reason": f"{geo.explain()} ({how})", "best_offset": int(geo.offset),
                         "lags": [int(x) for x in geo.lags], "residual_px": d["geometry"]["curve_px"],
                         "runner_up": {"offset": geo.runner_up_lag, "residual_px": d["geometry"]["runner_up"]["residual_px"]}}
    if motion is not None and int(motion.offset) != int(geo.offset):
        d["motion_offset"] = int(motion.offset)
    return d


def _with_subframe(d: dict, geo) -> dict:
    """The fraction of a frame: stored always, used (``subframe.used``) when confident."""
    from app.core.sync.geometry import SUBFRAME_CONFIDENT, SUBFRAME_MIN
    d["subframe"] = {"value": geo.subframe, "spread": geo.subframe_spread, "used": bool(geo.subframe_confident),
                     "why": ("confident: camera 2's points interpolated to camera 1's instants for the 3-D"
                             if geo.subframe_confident else
                             "not used: " + ("the offset itself is not confident" if not geo.confident else
                                             f"below {SUBFRAME_MIN:g} frame, within the estimate's precision"
                                             if geo.subframe is not None and abs(geo.subframe) < SUBFRAME_MIN else
                                             "the estimates from the two halves of the take differ by "
                                             f"more than {2 * SUBFRAME_CONFIDENT:g} frame"
                                             if geo.subframe_spread is not None
                                             else "it could not be fitted"))}
    d["offset_exact"] = geo.offset_exact
    return d


def offset_from_geometry(spec, should_stop=None):
    """Before processing: where the motion score is not confident about an automatic offset, each
    camera is tracked on its own from its own seeds (:func:`app.core.pipeline.camera_tracks.track_cameras`)
    and the offset found from the tracks' geometry (:func:`app.core.sync.geometry.geometric_offset`,
    with the motion score as the prior among periodic minima).  A confident answer replaces the
    motion's offset (and its fraction, when confident, pairs the 3-D); otherwise the spec is
    returned as it was with the geometry's evidence added (the verification after processing
    and the warning still apply)."""
    motion = spec.sync_result
    if not _auto_pair(spec) or motion.verdict == "confident":
        return spec
    from app.core.pipeline.camera_tracks import track_cameras
    from app.core.sync.geometry import geometric_offset

    try:
        (uv1, f1), (uv2, f2) = track_cameras(spec, should_stop=should_stop)
        geo = geometric_offset(uv1, f1, uv2, f2, [c.calibration for c in spec.cameras],
                               prior=(int(motion.offset), motion.verdict))
    except ArmcapError as err:
        return replace(spec, sync={**(spec.sync or {}), "geometry": {"verdict": "none", "reasons": [str(err)]}})
    if not geo.confident:
        return replace(spec, sync={**(spec.sync or {}), "geometry": {**geo.to_dict(), "tracks": "each camera alone"}})
    d = _geometry_sync(spec, geo, motion, "each camera alone")
    # the fraction is measured again on the processed take's tracks, which the cameras checked
    return replace(spec, offsets=[0, int(geo.offset)], sync=d, sync_result=None, geometry=geo, subframe=None)


#: frames of camera 1 looked at (spread over its video) for two woven fields per frame
FIELD_CHECK_FRAMES = 24


def offset_from_fields(spec, should_stop=None):
    """Before processing: an automatic offset of interlaced footage (camera 1's frames weave two
    fields, :func:`app.core.video.fields.is_woven`) is found at field rate - each camera tracked
    alone with every field its own instant (:func:`app.core.pipeline.camera_tracks.track_cameras`
    with ``fields``), the geometry searched over every lag in fields.  A confident answer gives
    ``(spec at the whole frames of the offset, with sync.json's fields block and
    spec.field_offset, the field-rate tracks)``; otherwise ``(spec with the evidence, None)`` and
    the frame-rate search follows.  Not interlaced: ``(spec, None)``."""
    motion = spec.sync_result
    if not _auto_pair(spec):
        return spec, None
    from app.core.pipeline.camera_tracks import track_cameras
    from app.core.sync.geometry import field_offset_block, geometric_offset
    from app.core.video.fields import is_woven
    from app.core.video.source import open_video

    try:
        woven = spec.woven                       # judged beside the motion score (build_spec)
        if woven is None:
            with open_video(spec.cameras[0].video) as src:
                woven = is_woven(src, FIELD_CHECK_FRAMES)
        if not woven:
            return spec, None
        tracks = track_cameras(spec, should_stop=should_stop, fields=True)
        (uv1, k1), (uv2, k2) = tracks
        geo = geometric_offset(uv1, k1, uv2, k2, [c.calibration for c in spec.cameras],
                               prior=(2 * int(motion.offset), motion.verdict), unit="fields")
    except ArmcapError as err:
        return replace(spec, sync={**(spec.sync or {}), "fields": {"verdict": "none", "reasons": [str(err)]}}), None
    if not geo.confident:
        return replace(spec, sync={**(spec.sync or {}), "fields": {"verdict": geo.verdict, "reasons": geo.reasons,
                                                                   "geometry": geo.to_dict()}}), None
    block = field_offset_block(geo)
    whole = int(block["whole_frames"])
    d = _geometry_sync(spec, geo, motion, "each camera alone, at field rate")
    d.pop("motion_offset", None)                 # compared there in fields; here in frames
    d.update(offsets=[0, whole], fields=block, offset_exact=block["offset_frames"])
    if motion is not None and int(motion.offset) != whole:
        d["motion_offset"] = int(motion.offset)
    d["verification"]["best_offset"] = whole
    return replace(spec, offsets=[0, whole], sync=d, sync_result=None, geometry=geo, field_offset=int(geo.offset),
                   subframe=None), tracks


def settle_sync(res, progress=None, should_stop=None, on_sample=None):
    """The automatic offset settled by the processed take's tracks (see :func:`run_take`).

    An offset the geometry found before processing stands (its fraction measured and, when
    confident, used: :func:`_settle_fraction`).  Otherwise the processed tracks' geometry is
    searched over every offset they allow, and where it is not confident each camera's own tracks
    are: a confident minimum elsewhere reprocesses the take there (unless each camera's own
    tracks put it between the offset used and its neighbour with a fraction not sure:
    :func:`_between`); a confident one at the offset used confirms it (and pairs the 3-D at its
    fraction, when confident).  When neither is confident, the neighbouring lags' residuals
    verify or refine the offset as before."""
    spec = res.spec
    if getattr(spec, "geometry", None) is not None:        # the offset came from the geometry
        return _settle_fraction(res) if not res.stopped else res
    motion = spec.sync_result
    if res.stopped or motion is None or len(spec.cameras) != 2 or spec.ratio(1) != 1.0:
        return res
    geo = _processed_geometry(res, motion)
    how = "the processed take's tracks"
    if geo is None or not geo.confident:
        # the processed tracks cannot tell (the cross-checks at a pairing a fraction of a frame off
        # leave gaps where the markers move fast): each camera alone, from its own seeds
        alone = _alone_geometry(spec, motion, should_stop)
        if alone is not None and alone.confident:
            geo, how = alone, "each camera alone"
    between = None
    # (the processed tracks lean towards the pairing they were processed at: their minimum on the
    # neighbour is evidence; each camera's own tracks do not, and between the two they cannot choose)
    if geo is not None and geo.confident and how == "each camera alone" and _between(geo, int(spec.offsets[1])):
        between, geo = geo, None
    if geo is not None and geo.confident:
        d = _geometry_sync(spec, geo, motion, how)
        if geo.offset != int(spec.offsets[1]):       # processed again there; its fraction from those tracks
            spec2 = replace(spec, offsets=[0, int(geo.offset)], sync=_geometry_sync(spec, geo, motion, how),
                            sync_result=None, geometry=geo, subframe=None)
            return _settle_fraction(process_trial(spec2, progress=progress, should_stop=should_stop,
                                                  on_sample=on_sample))
        res.spec.sync = d
        res.spec.geometry = geo
        return _apply_fraction(res, geo, how)
    try:
        v, best = verify_sync(res)
    except ArmcapError as err:
        v, best = {"verdict": "ambiguous", "reason": str(err)}, int(spec.offsets[1])
    settled = motion.with_verification(v) if "lags" in v else motion
    d = settled.to_dict()
    d["method"] = "auto"
    if geo is not None:
        d["geometry"] = {**geo.to_dict(), "tracks": "the processed take's tracks"}
    if between is not None:
        d["geometry"] = {**between.to_dict(), "tracks": how,
                         "kept": f"the residual's minimum ({between.offset + between.subframe:+.2f}) lies between "
                                 f"the offset used, {int(spec.offsets[1])}, and {between.offset}, and its fraction "
                                 "is not sure: the offset used is kept"}
    d["verification"] = {k: v.get(k) for k in ("verdict", "reason", "best_offset", "lags", "residual_px",
                                                  "runner_up")}
    if v.get("verdict") == "refined" and best != spec.offsets[1]:
        d["motion_offset"] = int(spec.offsets[1])
        spec2 = replace(spec, offsets=[0, best], sync=d, sync_result=None)
        res = process_trial(spec2, progress=progress, should_stop=should_stop, on_sample=on_sample)
    else:
        res.spec.sync = d
    if d.get("evidence", {}).get("verdict", d.get("verdict")) not in ("confident", None) and \
            v.get("verdict") != "verified":
        res.spec.sync["warning"] = ("the automatic offset is not certain (the motion score is "
                                    f"{d.get('evidence', {}).get('verdict', d.get('verdict'))} and the tracks "
                                    f"could not confirm it: {v.get('reason', '')}); check it or give --offset")
    return res


def _settle_fraction(res):
    """An offset the geometry found from each camera alone (or from the processed tracks before a
    reprocessing): confirmed by the processed take's tracks, and its fraction of a frame taken from
    whichever of the two measures it confidently with the smaller spread (each camera's own tracks
    do not depend on the pairing; the processed ones were checked by the other camera) and, when
    confident, used."""
    geo0 = res.spec.geometry
    geo = _processed_geometry(res, None)
    d = dict(res.spec.sync or {})
    if geo is None or geo.offset != geo0.offset:
        d["subframe"] = {"value": None, "used": False, "why": "not used: the processed tracks' geometry does not "
                                                              "confirm the offset, so no fraction is measured"}
        d["verification"] = {**d.get("verification", {}), "verdict": "ambiguous",
                             "reason": "the processed take's tracks do not confirm the offset each camera's own "
                                       "tracks gave" + ("" if geo is None else f": {geo.explain()}")}
        d["warning"] = ("the automatic offset is not certain (each camera's own tracks gave it, the processed "
                        "take's tracks do not confirm it); check it or give --offset")
        res.spec.sync = d
        return res
    d["geometry"] = {**d.get("geometry", {}), "processed": geo.to_dict()}
    res.spec.sync = d
    best, how = _finer_fraction([(geo, "the processed take's tracks"),
                                 (geo0, (d.get("geometry") or {}).get("tracks", "each camera alone"))])
    return _apply_fraction(res, best, how)


def _finer_fraction(estimates):
    """The ``(geometry, tracks)`` whose fraction of a frame is confident with the smallest spread;
    when none is, the one with the smallest spread (the first one when none has a spread)."""
    for pick in (lambda g: g.subframe_confident, lambda g: True):
        sure = [(g, h) for g, h in estimates if g is not None and g.subframe is not None
                and g.subframe_spread is not None and pick(g)]
        if sure:
            return min(sure, key=lambda x: x[0].subframe_spread)
    return estimates[0]


def _between(geo, used: int) -> bool:
    """The geometry's residual minimum lies between the offset used and its neighbour ``geo.offset``
    with a fraction that is not sure: no reason to move to the neighbour."""
    return (abs(int(geo.offset) - used) == 1 and not geo.subframe_confident and geo.subframe is not None
            and abs(geo.offset + geo.subframe - used) < 1.0)


def _alone_geometry(spec, motion, should_stop=None):
    """The offset search from the geometry of each camera tracked alone (None when it fails)."""
    from app.core.pipeline.camera_tracks import track_cameras
    from app.core.sync.geometry import geometric_offset

    try:
        (uv1, f1), (uv2, f2) = track_cameras(spec, should_stop=should_stop)
        if should_stop is not None and should_stop():
            return None
        return geometric_offset(uv1, f1, uv2, f2, [c.calibration for c in spec.cameras],
                                prior=None if motion is None else (int(motion.offset), motion.verdict))
    except ArmcapError:
        return None


def _apply_fraction(res, geo, how: str = "the processed take's tracks"):
    """Store the fraction in sync.json (with the tracks it was measured on) and pair the 3-D at it
    when it is confident."""
    from app.core.pipeline.process import pair_subframe

    d = _with_subframe(res.spec.sync, geo)
    d["subframe"]["tracks"] = how
    if geo.subframe_confident:
        res = pair_subframe(res, float(geo.subframe))
        if res.spec.subframe is None:
            d["subframe"].update(used=False, why=f"not used: the take is output every {res.spec.every} frames "
                                                 "(the fraction needs every frame)")
            d["offset_exact"] = float(geo.offset)
    res.spec.sync = d
    return res


def _processed_geometry(res, motion):
    """The offset search from the geometry of a processed take's own tracks (None when it fails)."""
    from app.core.sync.geometry import geometric_offset

    tr = [np.asarray(res.tracks[c].uv) for c in range(2)]
    own = [np.asarray(res.own_frames[c]) for c in range(2)]
    keep = [own[c] >= 0 for c in range(2)]
    try:
        return geometric_offset(tr[0][keep[0]], own[0][keep[0]], tr[1][keep[1]], own[1][keep[1]],
                                [cam.calibration for cam in res.spec.cameras[:2]],
                                prior=None if motion is None else (int(motion.offset), motion.verdict))
    except ArmcapError:
        return None


def standard_deviation_offset(calibrations, videos, seeds, **kw) -> np.ndarray:
    """Initial deviation (K,) from a processed standard-position take."""
    res = run_take(calibrations, videos, seeds, **kw)
    return initial_deviation(res.angles)


def track_settings(method: str, every: int = 1) -> TrackSettings:
    """Gates for 30 fps video of a feeding task: the hand returns to the table at
    up to ~1.5 m/s (~40 px/frame at the thesis geometry), so the gate grows to
    60 px; sampling every k-th frame multiplies the motion between samples."""
    if method == "thesis":
        return TrackSettings(method="thesis")
    k = max(1, int(every))
    return TrackSettings(method=method, gate_px=min(20.0 * k, 150.0), gate_growth=1.0,
                         max_gate_px=min(60.0 * k, 300.0), max_gap=max(3, 15 // k))
