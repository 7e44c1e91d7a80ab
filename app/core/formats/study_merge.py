"""A writer's own changes to the study record, written into the record as it is now (a three-way merge).

A writer that keeps a copy of the record for a while (the window, between opening a study and
Save) measures what it changed against the record as it last read or wrote it, the *base*:
:func:`changes` gives that change set, one :class:`Change` per value set, added or removed.
:func:`merge` applies it to the record as it is on disk now (read under the study's lock), so
that whatever another command changed meanwhile (``armcap study add``, ``study calibrate``,
``study process``) is kept, and only the writer's own changes are written over it.

The change set is taken on the record in a keyed form (:func:`keyed`), so that a change names what
it changes: trials by their id (``("trials", "S01/drinking/1", "offsets", 1)``), sessions by name,
subjects and tasks as members (added or removed, the other side's order kept), any other list of
the same length element by element (one camera's calibration, one camera's offset), every other
value whole.  A trial's ``state`` is no change of anyone's (the caller recomputes it from the files).

Where a value was changed both by the writer and elsewhere, the writer's value is written (its
save is the later change) and the replaced value is returned as a :class:`Conflict`, so that the
writer can say which values it replaced; the record before the save is kept as ``study.json.bak1``.
A change inside a trial or session that was removed elsewhere puts the writer's whole entry back;
a removal of something changed elsewhere removes it (and is a conflict).  No Qt; standard library only.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any

from app.core.formats.study_file import KIND, SCHEMA_VERSION


class _Missing:
    def __repr__(self) -> str:
        return "MISSING"


#: The value of a path that is not there (before an addition, after a removal).
MISSING: Any = _Missing()

#: Keys written by the record's writer itself or derived from the rest: never a change of anyone's.
DERIVED_KEYS = ("schema_version", "kind", "software", "saved", "checks")
#: Lists of names whose members are added or removed (the other side's order kept).
MEMBER_LISTS = ("subjects", "tasks")
#: A trial's keys recomputed from its files, not merged.
TRIAL_DERIVED = ("state",)


@dataclass(frozen=True)
class Change:
    """One value of the keyed record: ``old`` (the base's, :data:`MISSING` for an addition) became
    ``new`` (:data:`MISSING` for a removal)."""
    path: tuple
    old: Any
    new: Any


@dataclass(frozen=True)
class Conflict:
    """A value changed both by the writer and elsewhere: ``elsewhere`` was replaced by ``kept``."""
    path: tuple
    elsewhere: Any
    kept: Any

    def __str__(self) -> str:
        return f"{where(self.path)} = {_short(self.kept)} (not {_short(self.elsewhere)}, set elsewhere)"


@dataclass
class Merge:
    """What a merged save did: ``elsewhere`` the changes made by others since the base (one line each,
    e.g. ``trial S02/spoon/1 added``), ``conflicts`` the values of theirs the writer's replaced."""
    elsewhere: list[str] = field(default_factory=list)
    conflicts: list[Conflict] = field(default_factory=list)

    def line(self) -> str:
        """One line for a status bar or a log ('' when nothing was changed elsewhere)."""
        if not self.elsewhere and not self.conflicts:
            return ""
        parts = []
        if self.elsewhere:
            shown = ", ".join(self.elsewhere[:4]) + (f" and {len(self.elsewhere) - 4} more" if len(self.elsewhere) > 4
                                                      else "")
            parts.append(f"merged with the changes made elsewhere since it was read ({shown})")
        if self.conflicts:
            shown = "; ".join(str(c) for c in self.conflicts[:3]) + (" …" if len(self.conflicts) > 3 else "")
            parts.append(f"changed both ways, written as here: {shown}")
        return "; ".join(parts)


# --------------------------------------------------------------------------- the keyed form
def keyed(record: dict) -> dict:
    """The record with trials keyed by id, sessions by name, subjects and tasks as members
    (``{name: True}``), the derived keys left out."""
    out = {k: copy.deepcopy(v) for k, v in record.items() if k not in DERIVED_KEYS}
    trials = {}
    for e in record.get("trials") or []:
        if isinstance(e, dict) and "id" in e:
            trials[str(e["id"])] = copy.deepcopy(e)
    out["trials"] = trials
    for k in MEMBER_LISTS:
        if isinstance(record.get(k), list):
            out[k] = {str(x): True for x in record[k]}
    return out


def unkeyed(k: dict) -> dict:
    """A keyed record back as the record (trials and members as lists, ``checks`` from the trials)."""
    out = {"schema_version": SCHEMA_VERSION, "kind": KIND}
    for key, v in k.items():
        if key == "trials":
            out["trials"] = list(v.values())
        elif key in MEMBER_LISTS and isinstance(v, dict):
            out[key] = list(v)
        else:
            out[key] = v
    out["checks"] = [t["id"] for t in out.get("trials", []) if t.get("check")]
    return out


# --------------------------------------------------------------------------- change sets
def changes(base: dict, now: dict) -> list[Change]:
    """What changed from the record ``base`` to the record ``now``, as a change set."""
    out: list[Change] = []
    _diff(keyed(base), keyed(now), (), out)
    return out


def _derived(path: tuple) -> bool:
    return len(path) == 3 and path[0] == "trials" and path[2] in TRIAL_DERIVED


def _diff(a, b, path: tuple, out: list[Change]) -> None:
    if a == b or _derived(path):
        return
    if isinstance(a, dict) and isinstance(b, dict):
        for k, v in b.items():
            if k not in a:
                if not _derived(path + (k,)):
                    out.append(Change(path + (k,), MISSING, copy.deepcopy(v)))
            else:
                _diff(a[k], v, path + (k,), out)
        for k, v in a.items():
            if k not in b and not _derived(path + (k,)):
                out.append(Change(path + (k,), copy.deepcopy(v), MISSING))
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b)):
            _diff(x, y, path + (i,), out)
    else:
        out.append(Change(path, copy.deepcopy(a), copy.deepcopy(b)))


def _has(node, key) -> bool:
    if isinstance(node, dict):
        return key in node
    return isinstance(node, list) and isinstance(key, int) and 0 <= key < len(node)


def _at(node, path: tuple):
    for p in path:
        if not _has(node, p):
            return MISSING
        node = node[p]
    return node


def _apply(theirs: dict, mine: dict, c: Change) -> Conflict | None:
    """Write one change into the keyed record ``theirs``; ``mine`` (the writer's keyed record) gives
    the whole entry where ``theirs`` lacks the place of the change."""
    node = theirs
    for i, p in enumerate(c.path):
        last = i == len(c.path) - 1
        if not isinstance(node, dict) and not _has(node, p):
            # a list of another length (or another kind of value) elsewhere: this writer's whole value
            parent = _at(theirs, c.path[:i - 1]) if i > 0 else MISSING
            want = _at(mine, c.path[:i])
            if parent is MISSING or want is MISSING:
                return None
            was = parent[c.path[i - 1]]
            parent[c.path[i - 1]] = copy.deepcopy(want)
            return Conflict(c.path[:i], was, want)
        if not last and not _has(node, p):
            if c.new is MISSING:
                return None                       # removed both ways
            want = _at(mine, c.path[:i + 1])
            if want is MISSING:
                return None
            node[p] = copy.deepcopy(want)         # removed elsewhere, changed here: this writer's entry back
            return Conflict(c.path[:i + 1], MISSING, want)
        if last:
            cur = node[p] if _has(node, p) else MISSING
            if cur == c.new:
                return None                       # the same change both ways
            if c.new is MISSING:
                del node[p]
            else:
                node[p] = copy.deepcopy(c.new)
            return None if cur == c.old else Conflict(c.path, cur, c.new)
        node = node[p]
    return None


def merge(base: dict, mine: dict, theirs: dict) -> tuple[dict, Merge]:
    """The record ``theirs`` (as it is now) with the writer's changes from ``base`` to ``mine``
    written into it; returns (the merged record, what was kept from elsewhere and the conflicts)."""
    t, m = keyed(theirs), keyed(mine)
    conflicts = [x for x in (_apply(t, m, c) for c in changes(base, mine)) if x is not None]
    return unkeyed(t), Merge(describe(changes(base, theirs)), conflicts)


# --------------------------------------------------------------------------- saying it
def where(path: tuple) -> str:
    """A path of the keyed record in words: ``trial S01/drinking/1 offsets[1]``, ``session day1 calibrations[0]``."""
    if not path:
        return "the record"
    head = {"trials": "trial", "sessions": "session", "subjects": "subject", "tasks": "task"}.get(path[0])
    if head is not None and len(path) > 1:
        out, rest = f"{head} {path[1]}", path[2:]
    else:
        out, rest = str(path[0]), path[1:]
    for p in rest:
        out += f"[{p}]" if isinstance(p, int) else f" {p}"
    return out


def describe(cs: list[Change]) -> list[str]:
    """A change set in words, one line per trial, session, subject or task (``trial S02/spoon/1 added``,
    ``trial S01/drinking/1 changed (results, offsets)``, ``session day1 changed (calibrations)``)."""
    lines: dict[str, list[str]] = {}
    for c in cs:
        if c.path[0] in ("trials", "sessions", "subjects", "tasks") and len(c.path) >= 2:
            key = where(c.path[:2])
            if len(c.path) == 2:
                lines[key] = ["added" if c.old is MISSING else "removed" if c.new is MISSING else "replaced"]
            else:
                got = lines.setdefault(key, [])
                if str(c.path[2]) not in got and got[:1] != ["added"]:
                    got.append(str(c.path[2]))
        else:
            lines.setdefault(where(c.path[:1]) + " changed", [])
    rank = {"trial": 0, "session": 1, "subject": 2, "task": 3}
    out = []
    for key, what in sorted(lines.items(), key=lambda kv: rank.get(kv[0].split(" ")[0], 4)):
        if what in (["added"], ["removed"], ["replaced"]):
            out.append(f"{key} {what[0]}")
        elif what:
            out.append(f"{key} changed ({', '.join(what)})")
        else:
            out.append(key)
    return out


def _short(v) -> str:
    if v is MISSING:
        return "absent"
    s = repr(v) if not isinstance(v, str) else v
    return s if len(s) <= 40 else s[:37] + "…"


__all__ = ["Change", "Conflict", "DERIVED_KEYS", "MEMBER_LISTS", "MISSING", "Merge", "TRIAL_DERIVED", "changes",
           "describe", "keyed", "merge", "unkeyed", "where"]
