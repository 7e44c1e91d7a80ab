"""A subject's template: the distances between the markers of each rigid segment,
measured on one of the subject's labelled trials (the standard-position take,
normally), that the automatic identification (:mod:`.auto`) of the subject's
later trials scores a labelling against instead of the set's nominal geometry.

A template is read from a processed trial folder's ``points3d.csv``
(``frame,marker,X,Y,Z,...``, mm): each rigid pair's median distance over the
frames where both markers have a 3-D point that is neither gap-filled nor over
the residual gate.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.core.errors import ArmcapError
from app.core.ident.markerset import MarkerSet

#: a template distance needs this many frames with both markers
MIN_FRAMES = 3


@dataclass(frozen=True)
class SubjectTemplate:
    distances_mm: dict = field(default_factory=dict)    # (a, b) 1-based rigid pair -> median distance, mm
    source: str = ""
    frames: int = 0

    def to_dict(self) -> dict:
        return {"source": self.source, "frames": self.frames,
                "distances_mm": {f"{a}-{b}": round(float(v), 3) for (a, b), v in sorted(self.distances_mm.items())}}


def from_points(P: np.ndarray, mset: MarkerSet, source: str = "") -> SubjectTemplate:
    """The template of 3-D markers ``P`` (F, M, 3) mm, NaN where unknown."""
    P = np.asarray(P, float)
    out = {}
    for a, b in mset.rigid_pairs():
        d = np.linalg.norm(P[:, a - 1] - P[:, b - 1], axis=-1)
        d = d[np.isfinite(d)]
        if len(d) >= MIN_FRAMES:
            out[(a, b)] = float(np.median(d))
    return SubjectTemplate(out, source, int(np.isfinite(P[..., 0]).all(axis=1).sum()))


def load(trial_dir, mset: MarkerSet) -> SubjectTemplate:
    """The template of a processed trial folder (its ``points3d.csv``)."""
    from app.core.files.tables import parse_float, parse_int, read_table

    path = Path(trial_dir) / "points3d.csv"
    if not path.is_file():
        raise ArmcapError(f"--template {trial_dir}: no points3d.csv there; give a processed trial folder of the "
                          "same subject")
    t = read_table(path, ["frame", "marker", "X", "Y", "Z"], allow_extra=True, what="3-D points")
    cols = {name: i for i, name in enumerate(t.header)}
    rows = {}
    for cells, no in zip(t.rows, t.row_numbers):
        f = parse_int(cells[cols["frame"]], path, no, "frame")
        m = parse_int(cells[cols["marker"]], path, no, "marker")
        if not 1 <= m <= mset.n:
            raise ArmcapError(f"{path} row {no}: marker {m} is not in the marker set '{mset.name}' (1..{mset.n}); "
                              "give a template of a trial with the same marker set")
        xyz = [parse_float(cells[cols[k]], path, no, k, allow_missing=True) for k in ("X", "Y", "Z")]
        bad = any(k in cols and cells[cols[k]].strip() not in ("", "0", "NaN") for k in ("filled", "over_gate"))
        rows.setdefault(f, {})[m] = [np.nan] * 3 if bad else xyz
    frames = sorted(rows)
    P = np.full((len(frames), mset.n, 3), np.nan)
    for i, f in enumerate(frames):
        for m, xyz in rows[f].items():
            P[i, m - 1] = xyz
    tpl = from_points(P, mset, source=str(trial_dir))
    missing = [f"{a}-{b}" for a, b in mset.rigid_pairs() if (a, b) not in tpl.distances_mm]
    if missing:
        raise ArmcapError(f"--template {trial_dir}: points3d.csv has fewer than {MIN_FRAMES} frames with both "
                          f"markers of {', '.join(missing)}; give a trial where every marker was tracked")
    return tpl
