"""Result files of a take: points3d.csv, angles.csv, summary.csv.

Each begins with ``#`` lines naming units, conventions and the software, so
a file read years later says what its numbers mean.
"""
from __future__ import annotations

import numpy as np

from app import __version__
from app.core.calib.triangulate import REASON_NAMES, Reconstruction
from app.core.files.tables import pairing_comment, write_csv
from app.core.kinematics.angles import FLAG_COLUMNS, JointAngles
from app.core.study.ranges import RotationRange

POINTS3D_HEADER = ["frame", "marker", "X", "Y", "Z", "residual_px", "n_cameras"]
TRACKS_HEADER = ["frame", "marker", "u_px", "v_px", "status", "confidence"]


def write_tracks(path, camera: int, frames, uv, status, confidence=None, video="", keep=None,
                 offset: int | None = None, ratio: float | None = None) -> None:
    """One camera's 2-D tracks: one row per sample x marker (``camera`` 1-based).

    ``frames (F,)`` the camera's own frame indices; ``uv (F, M, 2)`` px, NaN in
    gaps; ``status (F, M)`` :class:`~app.core.ident.track.PointStatus` codes;
    ``confidence (F, M)`` 0..1 (1 where None); ``keep (F,)`` bool: the samples
    to write (default all - a sample outside the camera's video is left out).
    """
    from app.core.ident.track_types import status_labels
    uv = np.asarray(uv, float)
    F, M = uv.shape[:2]
    labels = status_labels(status)
    conf = np.ones((F, M)) if confidence is None else np.asarray(confidence, float)
    rows = [[int(frames[i]), m + 1, uv[i, m, 0], uv[i, m, 1], labels[i, m], conf[i, m]]
            for i in range(F) if keep is None or keep[i] for m in range(M)]
    write_csv(path, TRACKS_HEADER, rows,
              [f"armcap {__version__} 2-D tracks of camera {camera} ({video})",
               "units: pixels, u = column right, v = row down; frame = this camera's own index",
               "status: seeded / tracked / missing / edited / filled / hidden / ambiguous (a gap: the label "
               "could not be settled, trial.json 'identification' says why); confidence 0..1",
               *([pairing_comment(offset, ratio or 1.0)] if offset is not None else [])], digits=3)


def write_points3d(path, frames: np.ndarray, rec: Reconstruction, units: str = "mm",
                   filled: np.ndarray | None = None, extra_comments=(), over_gate=None, residual_mm=None,
                   gates=None, names=None, interpolated=None, interpolated_note=None) -> None:
    """One row per frame × marker; gaps are literal NaN with n_cameras < 2.

    A ``filled`` (F, M) array adds a ``filled`` column (1 = gap-filled value);
    ``residual_mm`` and ``over_gate`` (F, M) add those columns (1 = over a
    residual gate: not used for angles); ``interpolated`` (F, M) adds a last
    column (1 = a camera's point interpolated in time to camera 1's instant),
    explained by ``interpolated_note``.
    """
    F, M = rec.xyz.shape[:2]
    header = list(POINTS3D_HEADER) + (["filled"] if filled is not None else []) + \
        (["residual_mm", "over_gate"] if over_gate is not None else []) + \
        (["interpolated"] if interpolated is not None else [])
    rows = []
    for i in range(F):
        for m in range(M):
            r = [int(frames[i]), m + 1, *rec.xyz[i, m], rec.residual_px[i, m], int(rec.n_cameras[i, m])]
            if filled is not None:
                r.append(int(filled[i, m]))
            if over_gate is not None:
                r += [float(residual_mm[i, m]) if residual_mm is not None else float("nan"), int(over_gate[i, m])]
            if interpolated is not None:
                r.append(int(interpolated[i, m]))
            rows.append(r)
    if over_gate is not None and gates is not None:
        extra_comments = [f"residual_mm = the residual carried to the point ({units}); over_gate: 1 = residual "
                          f"above {gates[0]:g} px or {gates[1]:g} {units}: not used for angles", *extra_comments]
    if interpolated is not None and interpolated_note:
        extra_comments = [interpolated_note, *extra_comments]
    if names is not None and list(names) != [str(k) for k in range(1, M + 1)]:
        extra_comments = ["markers: " + ", ".join(f"{k + 1} = {n}" for k, n in enumerate(names)), *extra_comments]
    comments = [f"armcap {__version__} 3-D marker positions",
                f"units: X, Y, Z in {units} (right-handed object frame, Z up); residual_px = RMS reprojection "
                "distance over the cameras used, pixels",
                f"frame = camera 1's frame index; NaN = no 3-D point ({REASON_NAMES[1]})",
                *extra_comments]
    write_csv(path, header, rows, comments, digits=4)


def angles_header(angles: JointAngles) -> list[str]:
    return ["frame", "time_s", *angles.columns, *FLAG_COLUMNS]


def write_angles(path, frames: np.ndarray, time_s: np.ndarray, angles: JointAngles, extra_comments=()) -> None:
    flags = angles.flags_table()
    rows = [[int(frames[i]), float(time_s[i]), *angles.values[i], *flags[i]] for i in range(angles.n_frames)]
    comments = [f"armcap {__version__} joint angles",
                f"convention: {angles.description}",
                f"units: degrees; time_s in seconds; wrist point M = (1-r)*P5 + r*P6 with r = {angles.m_ratio:.4f}",
                "flags: 1 = gimbal lock near (|theta| > 80 deg), degenerate segment frame, marker missing "
                "(angles NaN), gap-filled marker used",
                *extra_comments]
    if angles.offset is not None:
        comments.append("initial deviation subtracted (deg): " +
                        ", ".join(f"{c}={o:.3f}" for c, o in zip(angles.columns, angles.offset)))
    write_csv(path, angles_header(angles), rows, comments, digits=4)


SUMMARY_HEADER = ["rotation", "positive_means", "negative_means", "min_deg", "max_deg", "arc_deg",
                  "pronation_deg", "supination_deg", "outside_normal_rom", "n_samples"]


def write_summary(path, ranges: list[RotationRange], convention_text: str, extra_comments=(),
                  corrected: list[RotationRange] | None = None) -> None:
    rows = []
    for label, rr in (("raw", ranges), ("corrected", corrected)):
        if rr is None:
            continue
        for r in rr:
            d = r.as_row()
            rows.append([label] + [d[k] for k in SUMMARY_HEADER])
    comments = [f"armcap {__version__} range and arc per rotation",
                f"convention: {convention_text}",
                "units: degrees; arc = max - min; pronation/supination = magnitudes of elbow_psi - 90",
                "outside_normal_rom: 1 = beyond the normal range of motion (thesis Table 2.1, mean + 2 SD)",
                "angles: raw = as measured, corrected = initial deviation subtracted",
                *extra_comments]
    write_csv(path, ["angles", *SUMMARY_HEADER], rows, comments, digits=3)
