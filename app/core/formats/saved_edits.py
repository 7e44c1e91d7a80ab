"""Label edits saved in a processed trial folder, and the rule that processing must not replace
them unasked.

The window writes the operator's label edits into the trial folder (File ▸ Save:
``camera<k>_tracks.csv`` with status ``edited`` / ``filled`` / ``hidden`` and
trial.json's ``edited`` block, docs/FORMATS.md).  Processing the trial again tracks it
from its seeds and replaces those tracks.  One rule for every way in: the window asks
before it does (once, naming the trials), ``armcap study process`` and ``armcap process
--out`` refuse such a trial unless ``--force`` is given.
"""
from __future__ import annotations

import json
import logging
from pathlib import Path

log = logging.getLogger(__name__)


def saved_edits(folder) -> dict | None:
    """trial.json's ``edited`` block of the trial folder ``folder`` (``{"saved", "edited_points",
    "filled_points", "hidden_points", "points", ...}``), or None: no folder, no trial.json, no
    saved edits.  A trial.json that cannot be read has none to lose here (its reader says why)."""
    if folder is None:
        return None
    tj = Path(folder) / "trial.json"
    if not tj.is_file():
        return None
    try:
        ed = json.loads(tj.read_text(encoding="utf-8")).get("edited")
    except (OSError, ValueError, AttributeError) as err:
        log.warning("cannot read %s: %s", tj, err)
        return None
    return ed if isinstance(ed, dict) else None


def edited_count(edited: dict) -> int:
    """Points an ``edited`` block records as changed by the operator: edited (placed, moved, deleted,
    hidden, swapped, re-tracked) plus gap-filled."""
    def n(key):
        try:
            return int(edited.get(key) or 0)
        except (TypeError, ValueError):
            return 0
    return n("edited_points") + n("filled_points")


def overwrite_refusal(folder, name: str) -> str | None:
    """The one line that refuses to process ``folder`` again (its saved label edits would be
    replaced), naming ``name`` (a trial id or the folder) and what to do; None: nothing to lose."""
    ed = saved_edits(folder)
    if ed is None:
        return None
    when = f", saved {ed['saved']}" if ed.get("saved") else ""
    return (f"{name} holds label edits saved in the window ({edited_count(ed)} point(s) edited or filled{when}): "
            "processing would track it again from its seeds and replace them; give --force to replace them, "
            "or leave this trial out")


__all__ = ["saved_edits", "edited_count", "overwrite_refusal"]
