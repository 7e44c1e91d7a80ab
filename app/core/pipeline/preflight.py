"""Inputs checked before the work (docs/CHECKS.md).

Each check raises an :class:`~app.core.errors.ArmcapError` whose message is
one line naming the file and what to do; the commands call them before they
decode a frame or write a byte, so a bad input costs seconds and leaves the
previous output as it was.

* the output place: :func:`app.core.files.place.check_output_place` (a
  folder or a file that can be written, with enough free disk for the estimate);
* :func:`check_calibrations` - every L finite and solvable (a camera position
  exists), the units equal across cameras;
* :func:`check_image_sizes` - each calibration's image size equals its
  video's (without a size: its principal point must lie near the video's
  centre, else it was calibrated on images of another size and is refused);
* :func:`check_timing` - dropped or duplicated frames of a video, refused
  with their frame numbers;
* :func:`check_distinct_files` - each camera its own video and calibration;
* :func:`check_seeds_inside` - every seed inside its camera's image;
* :func:`check_task_marks`, :func:`check_frame_number`, :func:`check_take_numbers`,
  :func:`check_positive` - numbers in range;
* :func:`check_swapped_calibrations` - the seeds' median triangulation
  residual with the calibrations as given against swapped (:func:`swap_evidence`);
  :func:`check_reconstruct_pairing` - the same for ``reconstruct``'s 2-D files, and
  one file given for two cameras;
* :func:`check_seed_frames` - a camera's two seed frames agree (no marker jumps while the others
  stay: two markers exchanged in one frame);
* :func:`check_frozen_cameras` - after tracking: a camera whose markers stand still to the pixel for
  some frames while the other camera sees them move (it froze: the same image, new time stamps);
* :func:`check_c3d_complete` - a C3D file holds all the frames its header
  announces;
* :func:`check_trial_for_export` - a trial folder holds what an export needs.

No Qt.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from app.core.errors import ArmcapError, InputFileError
from app.core.files.place import check_output_place

#: Bytes the trial folder takes per sample, camera and marker (tracks, points, angles rows), a generous bound.
BYTES_PER_SAMPLE_MARKER = 400
#: Median seed residual (px) above which the calibration order is looked at.
SWAP_RESIDUAL_PX = 4.0


# ----------------------------------------------------------------------------- output
def trial_estimate_bytes(n_samples: int, n_cameras: int, n_markers: int) -> int:
    """A generous size (bytes) of a trial folder of ``n_samples`` samples."""
    return int(n_samples) * (int(n_cameras) + 3) * int(n_markers) * BYTES_PER_SAMPLE_MARKER // 4 + 200_000


# ----------------------------------------------------------------------------- calibrations
def check_calibrations(cals, paths) -> None:
    """Every calibration's L finite and solvable; the same units for all cameras."""
    for cal, p in zip(cals, paths):
        L = np.asarray(cal.L, float)
        if L.shape != (11,) or not np.isfinite(L).all():
            raise InputFileError("the DLT coefficients L are not 11 finite numbers; calibrate the camera again", p)
        A = np.array([[L[0], L[1], L[2]], [L[4], L[5], L[6]], [L[8], L[9], L[10]]])
        s = np.linalg.svd(A, compute_uv=False)
        if not np.isfinite(s).all() or s[0] == 0 or s[-1] / s[0] < 1e-12:
            raise InputFileError("the DLT coefficients L do not describe a camera (their 3x3 part is singular, "
                                 "e.g. all zero); calibrate the camera again", p)
    units = [getattr(c, "units", "mm") for c in cals]
    if len(set(units)) > 1:
        listing = ", ".join(f"{Path(p).name}: {u}" for p, u in zip(paths, units))
        raise ArmcapError(f"the calibrations use different units ({listing}); calibrate all cameras in the same "
                          "units (--units)")


#: How far (fraction of the width / height) a calibration's principal point may lie from the video's centre
#: when the calibration records no image size.
PP_TOLERANCE = 0.2


def principal_point(L) -> tuple[float, float]:
    """The DLT's principal point (u0, v0) px: ``u0 = (L1 L9 + L2 L10 + L3 L11) / (L9² + L10² + L11²)``, v0 alike."""
    L = np.asarray(L, float)
    n = L[8] ** 2 + L[9] ** 2 + L[10] ** 2
    if not n > 0:
        return float("nan"), float("nan")
    return float(L[:3] @ L[8:11] / n), float(L[4:7] @ L[8:11] / n)


def check_image_sizes(cals, paths, sizes, video_paths) -> None:
    """Each calibration's (width, height) equals its video's ``sizes[c]``; a
    calibration without an image size is refused when its principal point lies
    more than :data:`PP_TOLERANCE` of the frame from the video's centre (it was
    made on images of another size)."""
    for c, (cal, p, size, v) in enumerate(zip(cals, paths, sizes, video_paths)):
        have = getattr(cal, "image_size", None)
        if not have:
            # no size recorded: the image it was calibrated on is told by the principal point (its centre)
            u0, v0 = principal_point(cal.L)
            w, h = size
            if not (np.isfinite(u0) and np.isfinite(v0)) or abs(u0 - w / 2) > PP_TOLERANCE * w \
                    or abs(v0 - h / 2) > PP_TOLERANCE * h:
                raise InputFileError(f"has no image size and its principal point ({u0:.0f}, {v0:.0f}) px is far "
                                     f"from the centre of camera {c + 1}'s video ({w}x{h}): calibrated on images of "
                                     "another size? Calibrate from an image of this camera (armcap calibrate "
                                     "--image) or add \"image_size\": [W, H]", p)
            continue
        if tuple(int(x) for x in have) != tuple(int(x) for x in size):
            raise InputFileError(f"image size {have[0]}×{have[1]} differs from the video {v} "
                                 f"({size[0]}×{size[1]}); use the calibration of this camera", p)


# ----------------------------------------------------------------------------- timing and numbers
def check_timing(src, camera: int) -> None:
    """Refuse a video whose timestamps show dropped or duplicated frames (frame
    numbers would then pair with the wrong instant of the other camera)."""
    f = src.findings() if hasattr(src, "findings") else {}
    dropped, dup = f.get("dropped") or [], f.get("duplicated") or []
    if dropped:
        d = dropped[0]
        more = f" (and {len(dropped) - 1} more gaps)" if len(dropped) > 1 else ""
        raise InputFileError(f"camera {camera}: {d['missing']} frame(s) dropped after frame {d['after_frame']}"
                             f"{more}: its frame numbers no longer count time, so pairing by number would be "
                             "wrong; re-encode the video with its gaps filled (e.g. ffmpeg -vf fps=RATE)", src.path)
    if dup:
        raise InputFileError(f"camera {camera}: frame(s) {dup[:8]}{' ...' if len(dup) > 8 else ''} repeat the "
                             "previous frame's timestamp (duplicated); re-encode the video at a constant rate",
                             src.path)


def check_frame_number(n: int, n_frames: int | None = None, what: str = "frame", path=None) -> int:
    """A frame number ≥ 0 (and < ``n_frames`` when known)."""
    if n < 0:
        raise InputFileError(f"{what} {n}: frame numbers start at 0", path)
    if n_frames is not None and n >= n_frames:
        raise InputFileError(f"{what} {n} is outside 0..{n_frames - 1} (the video has {n_frames} frames)", path)
    return n


def check_task_marks(start, end, n_frames: int | None = None) -> None:
    """--task-start before --task-end, both within camera 1's frames."""
    for name, v in (("--task-start", start), ("--task-end", end)):
        if v is not None:
            if v < 0:
                raise ArmcapError(f"{name} {v}: frame numbers start at 0")
            if n_frames is not None and v >= n_frames:
                raise ArmcapError(f"{name} {v} is outside camera 1's frames 0..{n_frames - 1}")
    if start is not None and end is not None and end <= start:
        raise ArmcapError(f"--task-end {end} is not after --task-start {start}; mark the task's start first")


def check_take_numbers(counts, offsets=None, ratios=None, every=None, start_frame=None) -> None:
    """``--offset``, ``--every`` and ``--start-frame`` against the take's length (``counts``: frames
    per camera): each camera's offset leaves some of camera 1's frames a partner (camera c's
    frame = camera 1's × ratio + offset), a sampling step leaves at least two samples, and the
    first output frame is one of camera 1's."""
    n1 = int(counts[0])
    if start_frame is not None and start_frame >= n1:
        raise ArmcapError(f"--start-frame {start_frame} is outside camera 1's frames 0..{n1 - 1} (the take has "
                          f"{n1} frames)")
    if every is not None and int(every) >= n1:
        raise ArmcapError(f"--every {every}: camera 1's take has {n1} frames, so a step of {every} leaves a single "
                          f"sample; give a step below {n1}")
    for c in range(1, len(counts)):
        if offsets is None or c >= len(offsets):
            break
        off, r, n = int(offsets[c]), float(ratios[c - 1]) if ratios and c - 1 < len(ratios) else 1.0, int(counts[c])
        lo, hi = -(n1 - 1) * r, n - 1                # the offsets that pair at least one frame
        if not lo <= off <= hi:
            raise ArmcapError(f"--offset {off}: camera {c + 1}'s frame = camera 1's{f' × {r:g}' if r != 1 else ''} "
                              f"{'+' if off >= 0 else '-'} {abs(off)} pairs none of camera 1's {n1} frames with "
                              f"camera {c + 1}'s {n} (frames 0..{n - 1}); give an offset from {lo:g} to {hi}")


def check_positive(name: str, value) -> None:
    """A length or ratio option that must be > 0 (None: not given)."""
    if value is not None and not (np.isfinite(value) and value > 0):
        raise ArmcapError(f"{name} {value:g}: must be a positive number")


# ----------------------------------------------------------------------------- seeds vs calibrations
def _seed_pairs(seeds, offsets) -> list[tuple[np.ndarray, np.ndarray]]:
    """(uv1 (M, 2), uv2 (M, 2)) of seed frames that show the same instant: camera
    2's frame = camera 1's + offset when the offset is known, else in order."""
    (f1, uv1), (f2, uv2) = seeds[0], seeds[1]
    pairs = []
    if offsets is not None:
        pos2 = {int(f): i for i, f in enumerate(f2)}
        for i, f in enumerate(f1):
            j = pos2.get(int(f) + int(offsets[1]))
            if j is not None:
                pairs.append((uv1[i], uv2[j]))
    if not pairs:
        pairs = [(uv1[i], uv2[i]) for i in range(min(len(f1), len(f2)))]
    return pairs


def _median_residual(cals, pairs) -> float:
    from app.core.calib.triangulate import reconstruct
    uv = np.stack([np.stack([a for a, _ in pairs]), np.stack([b for _, b in pairs])])   # (2, K, M, 2)
    rec = reconstruct(list(cals), uv)
    r = rec.residual_px[np.isfinite(rec.residual_px)]
    return float(np.median(r)) if len(r) else float("nan")


def swap_evidence(cals, pairs) -> tuple[float, float] | None:
    """``(median residual as given, with the two calibrations swapped)`` px of the point pairs
    ``pairs`` [(uv1 (M, 2), uv2 (M, 2)), ...], or None when the order is not in doubt: the residual
    as given at most :data:`SWAP_RESIDUAL_PX`, or swapped not under a third of it."""
    if len(cals) != 2 or not pairs:
        return None
    given = _median_residual(cals, pairs)
    if not np.isfinite(given) or given <= SWAP_RESIDUAL_PX:
        return None
    swapped = _median_residual(cals[::-1], pairs)
    return (given, swapped) if np.isfinite(swapped) and swapped < given / 3.0 else None


def check_swapped_calibrations(cals, paths, seeds, offsets=None) -> None:
    """Refuse calibrations given in the wrong camera order: the seeds triangulate
    with a median residual above :data:`SWAP_RESIDUAL_PX` as given and less than
    a third of it swapped.  ``seeds``: per camera (frames (K,), uv (K, M, 2))."""
    if len(cals) != 2 or len(seeds) != 2:
        return
    ev = swap_evidence(cals, _seed_pairs(seeds, offsets))
    if ev is not None:
        given, swapped = ev
        raise ArmcapError(f"the calibrations look swapped: the seeds triangulate with a median residual of "
                          f"{given:.1f} px as given and {swapped:.1f} px with {Path(paths[1]).name} for camera 1 "
                          f"and {Path(paths[0]).name} for camera 2; give --calibration in the cameras' order")


#: A seed marker moving more than this (px) between a camera's two seed frames ...
SEED_JUMP_PX = 25.0
#: ... and more than this many times the median marker's motion (plus 5 px) has been exchanged or misplaced.
SEED_JUMP_FACTOR = 6.0


def check_seed_frames(seeds, path=None) -> None:
    """The two seed frames of each camera agree: no two markers exchange places between them (each
    moving more than :data:`SEED_JUMP_PX` and :data:`SEED_JUMP_FACTOR` times the median marker's motion,
    each landing where the other was) - a marker cannot jump 300 px in a frame while the others stay;
    they were exchanged in one of the two frames.  Refused naming the camera, the frames and the markers.
    ``seeds``: per camera (frames (K,), uv (K, M, 2))."""
    for c, (frames, uv) in enumerate(seeds):
        uv = np.asarray(uv, float)
        if len(frames) != 2 or uv.shape[1] < 3:
            continue
        d = np.hypot(*(uv[1] - uv[0]).T)
        ok = np.isfinite(d)
        if ok.sum() < 3:
            continue
        med = float(np.median(d[ok]))
        jump = np.flatnonzero(ok & (d > max(SEED_JUMP_PX, SEED_JUMP_FACTOR * med + 5.0)))
        for i, a in enumerate(jump):
            for b in jump[i + 1:]:
                miss = max(np.hypot(*(uv[1, b] - uv[0, a])), np.hypot(*(uv[1, a] - uv[0, b])))
                if miss > max(5.0 + 3.0 * med, 0.2 * min(d[a], d[b])):
                    continue
                others = np.delete(d, [a, b])
                rest = float(np.nanmax(others)) if np.isfinite(others).any() else med
                f0, f1 = int(frames[0]), int(frames[1])
                raise InputFileError(
                    f"camera {c + 1}: the seeds of its frames {f0} and {f1} disagree: markers {a + 1} and {b + 1} "
                    f"exchange places between them ({d[a]:.0f} and {d[b]:.0f} px) while the others move at most "
                    f"{rest:.0f} px, so they are exchanged in one of the two frames; correct the rows of markers "
                    f"{a + 1} and {b + 1} of camera {c + 1}, frame {f0} or {f1}", path)


#: px: a camera's markers all within this of the previous frame's pixels show that frame's image again
FROZEN_PX = 1e-6
#: px: ... while another camera's markers move more than this (median; its noise alone does) between the same samples
FROZEN_OTHER_PX = 0.005


def check_frozen_cameras(tracks, own, step: int = 1) -> None:
    """Refuse a take in which a camera froze: consecutive frames of its own (``step`` camera-1 frames
    apart on the tracked grid) whose tracked markers (at least 3) sit at exactly the previous frame's
    pixels (:data:`FROZEN_PX`) while another camera sees them move (:data:`FROZEN_OTHER_PX`) - the same
    image repeated with new time stamps, so its frame numbers no longer count time and pair with the
    wrong instants.  ``tracks``: per camera ``uv (S, M, 2)``; ``own (C, S)``: each camera's own frame per
    sample (-1: none)."""
    from app.core.video.frozen import repeat_runs, repeat_text

    uv = [np.asarray(t, float) for t in tracks]
    own = np.asarray(own)
    C, S = own.shape
    for c in range(C):
        rep = []
        for j in range(1, S):
            a, b = uv[c][j - 1], uv[c][j]
            ok = np.isfinite(a).all(axis=1) & np.isfinite(b).all(axis=1)
            same = own[c, j] >= 0 and own[c, j - 1] >= 0 and own[c, j] > own[c, j - 1] and ok.sum() >= 3 and \
                float(np.max(np.abs(a[ok] - b[ok]))) <= FROZEN_PX
            if same:
                moved = False
                for d in range(C):
                    if d == c:
                        continue
                    oa, ob = uv[d][j - 1], uv[d][j]
                    k = np.isfinite(oa).all(axis=1) & np.isfinite(ob).all(axis=1)
                    if k.sum() >= 3 and float(np.median(np.hypot(*(ob[k] - oa[k]).T))) > FROZEN_OTHER_PX:
                        moved = True
                same = moved
            rep.append(same)
        runs = repeat_runs(rep, own[c, 1:])          # the probe's runs and words (app.core.video.frozen)
        if runs:
            r = runs[0]
            more = f" (and {len(runs) - 1} more freeze(s))" if len(runs) > 1 else ""
            raise ArmcapError(
                f"camera {c + 1} froze: its {repeat_text(*r)} (every marker at "
                f"the same pixel while the other camera sees them move){more}, with time stamps going on, so from "
                "there its frame numbers no longer count time and would pair with the wrong instants; cut the "
                "repeated frames out of the video and process it again")


def check_reconstruct_pairing(cals, cal_paths, uv, points_paths) -> None:
    """``armcap reconstruct``'s cameras: refuse two cameras given the same 2-D points (the same file, or
    a copy of it), and calibrations and 2-D files in different camera orders - the same residual
    evidence as :func:`check_swapped_calibrations`, on every frame both cameras see.
    ``uv (C, F, M, 2)`` px, NaN where a camera has no point."""
    C = len(cals)
    for a in range(C):
        for b in range(a + 1, C):
            both = np.isfinite(uv[a]).all(axis=-1) & np.isfinite(uv[b]).all(axis=-1)
            if both.sum() >= 3 and np.allclose(uv[a][both], uv[b][both], atol=1e-6):
                same = Path(points_paths[a]).resolve() == Path(points_paths[b]).resolve()
                raise InputFileError(f"cameras {a + 1} and {b + 1} are given the same 2-D points"
                                     f"{' (the same file twice)' if same else f' as {Path(points_paths[a]).name}'}"
                                     "; give each camera's own 2-D file, in the order of --calibration",
                                     points_paths[b])
    if C != 2:
        return
    both = np.isfinite(uv[0]).all(axis=-1) & np.isfinite(uv[1]).all(axis=-1)      # (F, M)
    rows = np.flatnonzero(both.any(axis=1))
    pairs = [(np.where(both[f][:, None], uv[0][f], np.nan), np.where(both[f][:, None], uv[1][f], np.nan))
             for f in rows]
    ev = swap_evidence(cals, pairs)
    if ev is not None:
        given, swapped = ev
        raise ArmcapError(f"the calibrations and the 2-D files are in different camera orders: the points "
                          f"triangulate with a median residual of {given:.1f} px as given and {swapped:.1f} px with "
                          f"{Path(cal_paths[1]).name} for {Path(points_paths[0]).name} and {Path(cal_paths[0]).name} "
                          f"for {Path(points_paths[1]).name}; give --calibration and --points2d in the same camera "
                          "order")


# ----------------------------------------------------------------------------- files read whole
def check_c3d_complete(path) -> None:
    """Refuse a C3D file that ends before the last frame its header announces.

    The announced frames come from the file's own header words (first and last
    frame, bytes 6-9) - a reader pads or shortens a cut file silently; the
    frames present from the file size: data start (parameter DATA_START, 512-
    byte blocks) + frames × (points × 4 + analog samples) × word size."""
    import ezc3d
    path = Path(path)
    try:
        raw = path.read_bytes()[:512]
        c = ezc3d.c3d(str(path))
    except Exception as err:  # ezc3d raises plain RuntimeError for corrupt files
        raise InputFileError(f"not a readable C3D file ({err})", path) from None
    if len(raw) < 10:
        raise InputFileError("not a C3D file (shorter than its header)", path)
    order = "big" if c["parameters"].get("PROCESSOR_TYPE", {}).get("value", [84])[0] == 86 else "little"
    first = int.from_bytes(raw[6:8], order)
    last = int.from_bytes(raw[8:10], order)
    announced = last - first + 1
    p = c["parameters"]["POINT"]
    try:
        start = (int(p["DATA_START"]["value"][0]) - 1) * 512
        n_points = int.from_bytes(raw[2:4], order)
        n_analog = int.from_bytes(raw[4:6], order)           # analog samples per 3-D frame, all channels
        word = 4 if float(p["SCALE"]["value"][0]) < 0 else 2
    except (KeyError, IndexError, TypeError, ValueError):
        return
    per_frame = (n_points * 4 + n_analog) * word
    if announced <= 0 or per_frame <= 0:
        return
    present = max(0, (path.stat().st_size - start) // per_frame)
    if present < announced:
        raise InputFileError(f"truncated: {present} of the {announced} frames its header announces are in the "
                             "file; export the recording again", path)


def _seeds_for_check(path, n_cameras: int):
    """The seeds CSV as per camera (frames (K,), uv (K, M, 2)) for the order test
    (malformed rows are left to the engine's reader, which names them)."""
    from app.core.files.tables import read_table
    t = read_table(path, ["camera", "frame", "marker", "u_px", "v_px"], what="seeds")
    rows = []
    for cells in t.rows:
        try:
            rows.append((int(cells[0]), int(cells[1]), int(cells[2]), float(cells[3]), float(cells[4])))
        except ValueError:
            return None
    if not rows:
        return None
    M = max(r[2] for r in rows)
    out = []
    for c in range(1, n_cameras + 1):
        frames = sorted({r[1] for r in rows if r[0] == c})
        uv = np.full((len(frames), M, 2), np.nan)
        pos = {f: i for i, f in enumerate(frames)}
        for cam, f, m, u, v in rows:
            if cam == c and 1 <= m <= M:
                uv[pos[f], m - 1] = (u, v)
        out.append((np.array(frames, np.int64), uv))
    return out


def check_distinct_files(paths, what: str) -> None:
    """Each camera's file (``what``: "video", "calibration") is its own: the same file given for two
    cameras is refused naming both cameras."""
    import os
    seen: dict = {}
    for c, p in enumerate(paths):
        try:
            st = os.stat(p)
            key = (st.st_dev, st.st_ino)
        except OSError:
            key = os.path.realpath(p)
        if key in seen:
            raise ArmcapError(f"{p}: the same {what} is given for camera {seen[key] + 1} and camera {c + 1}; give "
                              f"each camera its own {what}, in the cameras' order")
        seen[key] = c


def check_seeds_inside(path, sizes) -> None:
    """Every seed lies inside its camera's image (``sizes``: (width, height) per camera); a seed
    outside is refused with its row (rows the engine's reader refuses are left to it)."""
    from app.core.files.tables import read_table
    t = read_table(path, ["camera", "frame", "marker", "u_px", "v_px"], what="seeds")
    for cells, no in zip(t.rows, t.row_numbers):
        try:
            c, f, m, u, v = int(cells[0]), int(cells[1]), int(cells[2]), float(cells[3]), float(cells[4])
        except ValueError:
            continue
        if not 1 <= c <= len(sizes) or not (np.isfinite(u) and np.isfinite(v)):
            continue
        w, h = sizes[c - 1]
        if not (0 <= u < w and 0 <= v < h):
            raise InputFileError(f"camera {c} frame {f} marker {m} at ({u:g}, {v:g}) px is outside the image "
                                 f"({w}x{h}: u 0..{w - 1}, v 0..{h - 1}); label the marker where the camera "
                                 "shows it", path, row=no)


def check_process_inputs(calibrations, videos, seeds, out, offset=None, task_start=None, task_end=None,
                         ruler_mm=None, m_ratio=None, every: int = 1, start_frame=None, ratio=None) -> None:
    """Everything ``armcap process`` can check before it decodes a frame (docs/CHECKS.md):
    the output, the calibrations (finite, solvable, units, image sizes, order),
    the videos' timing, the task marks and the numeric options."""
    from app.core.calib.calibration import Calibration
    from app.core.video.source import open_video
    check_output_place(out, own_folder=False)       # the command checks its --out itself, as its own folder
    check_positive("--ruler-mm", ruler_mm)
    check_positive("--m-ratio", m_ratio)
    check_distinct_files(videos, "video")
    check_distinct_files(calibrations, "calibration")
    cals = [Calibration.load(p) for p in calibrations]
    check_calibrations(cals, calibrations)
    sizes, counts = [], []
    for c, v in enumerate(videos):
        try:
            src = open_video(v)
        except ArmcapError as err:
            raise ArmcapError(f"camera {c + 1} is unreadable: {err}") from None
        with src:
            sizes.append((src.width, src.height))
            counts.append(len(src))
            check_timing(src, c + 1)
    check_image_sizes(cals, calibrations, sizes, videos)
    check_task_marks(task_start, task_end, counts[0] if counts else None)
    offs = None
    if offset is not None and str(offset).strip().lower() != "auto":
        try:
            offs = [0] + [int(x) for x in str(offset).split(",")]
        except ValueError:
            offs = None
    try:
        ratios = [float(x) for x in str(ratio).split(",")] if ratio is not None else None
    except ValueError:
        ratios = None                       # the engine's reader says what is wrong with it
    if counts:
        check_take_numbers(counts, offs, ratios, every if every and every > 1 else None, start_frame)
    if seeds and Path(seeds).is_file():
        check_seeds_inside(seeds, sizes)
    sd = _seeds_for_check(seeds, len(cals)) if seeds and Path(seeds).is_file() else None
    if sd is not None and all(len(f) for f, _ in sd):
        check_swapped_calibrations(cals, calibrations, sd, offs)
    n_samples = (counts[0] if counts else 0) // max(1, int(every or 1)) + 1
    check_output_place(out, own_folder=False, estimate_bytes=trial_estimate_bytes(n_samples, len(cals), 12))


def check_trial_for_export(trial) -> None:
    """A trial with some cameras' 2-D tracks must have every camera's."""
    from app.core.formats.export import check_exportable
    check_exportable(trial, ("csv",))


__all__ = ["check_process_inputs", "trial_estimate_bytes", "check_calibrations", "check_image_sizes",
           "check_timing", "check_frame_number", "check_take_numbers", "check_distinct_files", "check_seeds_inside",
           "principal_point", "check_task_marks", "check_positive", "check_swapped_calibrations",
           "swap_evidence", "check_reconstruct_pairing", "check_seed_frames", "check_frozen_cameras",
           "check_c3d_complete", "check_trial_for_export"]
