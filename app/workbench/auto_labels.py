"""A study trial without labels, labelled by the automatic identification
(:func:`app.core.pipeline.auto_seeds.identify_seeds`) - what ``armcap study add`` without
``--seeds`` and ``armcap study process`` do for every such trial.

The instant identified is the one processing starts from (the trial's start frame, else its sync
frame, else the first frame both cameras recorded) and the one a sampling step later.  The
subject's template comes from the subject's processed trials labelled by the operator (the
standard-position take first).  The seeds are written where the window writes the seeds of a
trial labelled from scratch, ``<project>/labels/<subject>/<task>/<trial>/seeds.csv``, with the
identification's record beside them (``seeds.auto.json``: the labels are ``auto``), and become
the trial's seeds.  An identification that is not sure is refused
(:class:`~app.core.ident.auto.IdentificationRefused`, naming the markers): the trial stays
without labels.
"""
from __future__ import annotations

import json
from pathlib import Path

from app.core.errors import ArmcapError

RECORD = "seeds.auto.json"


def labels_folder(project, entry) -> Path:
    return project.root / "labels" / entry.subject / entry.task / entry.trial


def auto_record(project, entry) -> dict | None:
    """The identification's record of a trial whose seeds it found (None: the operator's)."""
    if not entry.seeds:
        return None
    rec = project.path(entry.seeds).parent / RECORD
    try:
        return json.loads(rec.read_text()) if rec.is_file() else None
    except (OSError, ValueError):
        return None


def subject_template(project, entry):
    """The folder of the subject's first processed trial labelled by the operator (standard first), or None."""
    others = [e for e in project.trials if e.subject == entry.subject and e.id != entry.id and e.seeds
              and auto_record(project, e) is None and e.results and project.processed(e)]
    others.sort(key=lambda e: (not e.is_standard, e.id))
    return project.path(others[0].results) if others else None


def label_trial(project, entry) -> Path:
    """Identify the trial's markers, write its seeds and set them as the entry's; the seeds file."""
    from app.core.calib.calibration import Calibration
    from app.core.files.atomic import atomic_write_text
    from app.core.files.tables import write_csv
    from app.core.ident.markerset import default_set
    from app.core.pipeline.auto_seeds import identify_seeds
    from app.core.pipeline.runner import find_offset

    cals = project.calibration_paths(entry)
    if len(cals) < len(entry.videos) or any(c is None for c in cals):
        raise ArmcapError(f"trial {entry.id}: no labels, and the markers cannot be identified without every "
                          "camera's calibration; calibrate first")
    videos = [v.resolve(project.root) for v in entry.videos]
    if entry.offset_mode == "auto":
        offsets = [0, find_offset(videos)[0]]
    else:
        offsets = [int(o) for o in entry.offsets]
    tpl = subject_template(project, entry)
    start = entry.start_frame if entry.start_frame is not None else entry.sync_frame
    data, record = identify_seeds([Calibration.load(project.path(c)) for c in cals], videos, default_set(),
                                  offsets, list(entry.ratios) if entry.ratios else None, entry.every,
                                  template=tpl, m_ratio=entry.m_ratio, start_frame=start)
    folder = labels_folder(project, entry)
    folder.mkdir(parents=True, exist_ok=True)
    rows = []
    for c, (frames, uv) in enumerate(data):
        for i, f in enumerate(frames):
            for m in range(uv.shape[1]):
                rows.append([c + 1, int(f), m + 1, round(float(uv[i, m, 0]), 4), round(float(uv[i, m, 1]), 4)])
    write_csv(folder / "seeds.csv", ["camera", "frame", "marker", "u_px", "v_px"], rows,
              comments=["labels: auto (armcap's automatic identification; the record beside, seeds.auto.json)",
                        "camera 1-based; frame = that camera's own 0-based frame number"])
    atomic_write_text(folder / RECORD, json.dumps(record, indent=1) + "\n")
    entry.seeds = project.store_path(folder / "seeds.csv")
    return folder / "seeds.csv"
