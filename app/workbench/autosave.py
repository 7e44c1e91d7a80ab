"""Autosave, crash recovery and the project lock of the workbench (the Kinovea pattern). No Qt.

* :class:`RecoveryStore` - one folder per project (``<user data>/armcap/
  recovery/<key>/``, platformdirs; ``ARMCAP_RECOVERY_DIR`` overrides the
  base) holding the last autosave: ``recovery.json`` (the project manifest as
  edited, the record it was read from - the base its own changes are measured
  against when it is saved, so that a restored autosave is merged into the record
  as Save merges - the trials whose labels were edited, when, by which process) and
  ``labels.npz`` (every edited camera's label arrays, exactly).  Written
  atomically, the JSON last; removed when the project is saved or the window
  closes cleanly, so a recovery folder that outlives its process means a crash.
* :class:`ProjectLock` - ``.armcap.lock`` in the project folder naming the
  process (pid, host) that edits it; a second window finds it held by a live
  process and opens the project read-only.  A lock of a dead process is stale
  and taken over.
* :class:`Autosaver` - ``tick()`` (every :data:`INTERVAL_S` seconds, from a
  timer the window owns) writes a snapshot when it differs from the last one.

Label arrays: per camera a :class:`~app.core.ident.labels.LabelState` - ``uv (F, M,
2)`` px, ``status (F, M)`` int8, ``confidence (F, M)``, ``predicted (F, M,
2)``, ``det_index (F, M)``, ``frames (F,)`` own frames, ``hidden (F, M)``.
"""
from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import shutil
import socket
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from app.core.files.atomic import atomic_target, atomic_write_text

INTERVAL_S = 30.0
RECOVERY_JSON = "recovery.json"
LABELS_NPZ = "labels.npz"
LOCK_FILE = ".armcap.lock"
_ARRAYS = ("uv", "status", "confidence", "predicted", "det_index", "frames")


def recovery_base() -> Path:
    env = os.environ.get("ARMCAP_RECOVERY_DIR")
    if env:
        return Path(env)
    from platformdirs import user_data_dir
    return Path(user_data_dir("armcap", appauthor=False)) / "recovery"


def project_key(root) -> str:
    """A folder name for a project: its absolute path hashed (an unsaved project: 'untitled')."""
    if root is None:
        return "untitled"
    return hashlib.sha1(str(Path(root).absolute()).encode("utf-8")).hexdigest()[:16]


def pid_alive(pid: int) -> bool:
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except (OSError, ValueError, TypeError):
        return False
    try:                                    # a zombie (killed, not yet reaped) is not alive
        with open(f"/proc/{int(pid)}/stat", encoding="ascii") as f:
            return f.read().rsplit(")", 1)[-1].split()[0] != "Z"
    except OSError:
        return True


# ----------------------------------------------------------------------------- what is recovered
@dataclass
class Recovery:
    """An autosave found at start: the project manifest as it was edited (or None
    when only labels changed), the record it had been read from (``base``; None in an
    autosave of an older armcap or of a study never saved), the edited labels
    ``{trial id: {camera: arrays}}``, when it was saved and by which process."""
    folder: Path
    project_root: str | None
    project: dict | None
    labels: dict = field(default_factory=dict)
    saved: str = ""
    pid: int | None = None
    base: dict | None = None

    def describe(self) -> str:
        parts = []
        if self.project is not None:
            parts.append("project changes")
        if self.labels:
            parts.append(f"label edits of {len(self.labels)} trial(s) ({', '.join(sorted(self.labels))})")
        return f"{' and '.join(parts) or 'nothing'} autosaved {self.saved}"


def label_arrays(state) -> dict:
    """The arrays of a LabelState (copies)."""
    d = {k: np.array(getattr(state.track, k), copy=True) for k in _ARRAYS}
    d["hidden"] = np.array(state.hidden, copy=True)
    return d


def label_state(arrays: dict, settings):
    """A LabelState from :func:`label_arrays`' dict and the session's tracking settings."""
    from app.core.ident.labels import LabelState
    from app.core.ident.track_types import TrackResult
    tr = TrackResult(arrays["uv"].copy(), arrays["status"].astype(np.int8), arrays["confidence"].copy(),
                     arrays["predicted"].copy(), arrays["det_index"].astype(np.int64),
                     arrays["frames"].astype(np.int64), settings)
    return LabelState.of(tr, arrays["hidden"].astype(bool))


class RecoveryStore:
    """The recovery folder of one project (see the module doc)."""

    def __init__(self, project_root, base: Path | None = None):
        self.project_root = None if project_root is None else str(Path(project_root).absolute())
        self.folder = Path(base or recovery_base()) / project_key(project_root)

    def save(self, project: dict | None, labels: dict, base: dict | None = None) -> Path:
        """Write a snapshot: ``project`` the manifest dict (None: unchanged), ``labels``
        ``{trial id: {camera: arrays}}`` and ``base`` the record the manifest was read from;
        returns the folder."""
        self.folder.mkdir(parents=True, exist_ok=True)
        flat, index = {}, {}
        for k, (tid, cams) in enumerate(sorted(labels.items())):
            index[tid] = {}
            for c, arrays in sorted(cams.items()):
                index[tid][str(c)] = f"t{k}c{c}"
                for name, a in arrays.items():
                    flat[f"t{k}c{c}_{name}"] = a
        with atomic_target(self.folder / LABELS_NPZ) as tmp:
            with open(tmp, "wb") as f:
                np.savez(f, **flat)
        meta = {"kind": "armcap.recovery", "schema_version": 1, "project_root": self.project_root,
                "project": project, "base": base, "labels": index, "pid": os.getpid(), "host": socket.gethostname(),
                "saved": _dt.datetime.now().isoformat(timespec="seconds")}
        atomic_write_text(self.folder / RECOVERY_JSON, json.dumps(meta, indent=1, default=_np_default) + "\n")
        return self.folder

    def load(self) -> Recovery | None:
        """The snapshot in the folder (None when there is none or it is unreadable)."""
        try:
            meta = json.loads((self.folder / RECOVERY_JSON).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        labels = {}
        if meta.get("labels"):
            try:
                with np.load(self.folder / LABELS_NPZ) as z:
                    for tid, cams in meta["labels"].items():
                        labels[tid] = {int(c): {n: z[f"{p}_{n}"] for n in (*_ARRAYS, "hidden")}
                                       for c, p in cams.items()}
            except (OSError, KeyError, ValueError):
                return None
        return Recovery(self.folder, meta.get("project_root"), meta.get("project"), labels,
                        str(meta.get("saved", "")), meta.get("pid"), meta.get("base"))

    def pending(self) -> Recovery | None:
        """A snapshot left by a process that is gone (a crash) - None otherwise."""
        r = self.load()
        if r is None or (r.pid is not None and r.pid != os.getpid() and pid_alive(r.pid)):
            return None
        if r.pid == os.getpid():
            return None
        return r

    def clear(self) -> None:
        shutil.rmtree(self.folder, ignore_errors=True)


def _np_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o).__name__)


# ----------------------------------------------------------------------------- the lock
class ProjectLock:
    """``.armcap.lock`` in a project folder (see the module doc)."""

    def __init__(self, root):
        self.path = Path(root) / LOCK_FILE
        self.held = False

    def holder(self) -> dict | None:
        """The live process holding the lock (pid, host, since), None when free or stale."""
        try:
            d = json.loads(self.path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        if not isinstance(d, dict):
            return None
        if d.get("pid") == os.getpid() and d.get("host") == socket.gethostname():
            return None
        if d.get("host") == socket.gethostname() and not pid_alive(d.get("pid", -1)):
            return None                    # stale: its process is gone
        return d

    def acquire(self) -> bool:
        """Take the lock; False when another live process holds it (open read-only)."""
        if self.holder() is not None:
            return False
        try:
            atomic_write_text(self.path, json.dumps({"pid": os.getpid(), "host": socket.gethostname(),
                                                     "since": _dt.datetime.now().isoformat(timespec="seconds")})
                              + "\n")
        except OSError:
            return True                    # a read-only folder: nothing to guard against here
        self.held = True
        return True

    def release(self) -> None:
        if self.held:
            try:
                d = json.loads(self.path.read_text(encoding="utf-8"))
                if d.get("pid") == os.getpid():
                    self.path.unlink()
            except (OSError, ValueError):
                pass
            self.held = False


# ----------------------------------------------------------------------------- the periodic save
class Autosaver:
    """``snapshot() -> (project dict | None, labels[, base record])`` taken every tick;
    written to ``store`` only when it changed since the last write (and something is
    unsaved: an all-None snapshot clears the store)."""

    def __init__(self, store: RecoveryStore, snapshot):
        self.store = store
        self.snapshot = snapshot
        self._last: str | None = None
        self.writes = 0

    def tick(self) -> bool:
        """True when a snapshot was written."""
        project, labels, *rest = self.snapshot()
        base = rest[0] if rest else None
        if project is None and not labels:
            if self._last is not None:
                self.store.clear()
                self._last = None
            return False
        digest = _digest(project, labels)
        if digest == self._last:
            return False
        self.store.save(project, labels, base)
        self._last = digest
        self.writes += 1
        return True

    def saved(self) -> None:
        """The project was saved: nothing to recover any more."""
        self.store.clear()
        self._last = None


def _digest(project, labels) -> str:
    h = hashlib.sha1(json.dumps(project, sort_keys=True, default=_np_default).encode("utf-8"))
    for tid in sorted(labels):
        for c in sorted(labels[tid]):
            for n in sorted(labels[tid][c]):
                h.update(f"{tid}/{c}/{n}".encode())
                h.update(np.ascontiguousarray(labels[tid][c][n]).tobytes())
    return h.hexdigest()


__all__ = ["INTERVAL_S", "Autosaver", "ProjectLock", "Recovery", "RecoveryStore", "label_arrays", "label_state",
           "pid_alive", "project_key", "recovery_base"]
