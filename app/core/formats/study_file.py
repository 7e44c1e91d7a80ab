"""The study record: one file, ``<study>/study.json``, that the window, ``armcap study``, ``report``,
``export`` and the demo all read and write (docs/FORMATS.md, "A study folder").

``{"schema_version": 3, "kind": "armcap.study", "name", "tasks", "subjects", "control_points",
"sessions": {...}, "checks": [ids], "trials": [{"id", "subject", "task", "trial", "videos": [{"path",
"size", "frames", "hash"}], "results": "results/S01/drinking/1" | null, "standard", "check", ...}]}``
— every trial of the study, processed or not (``results`` null until it is).  The engine reads
the parts it needs (:func:`app.core.formats.trial_folder.read_study`); the workbench's project
model (``app/workbench/project.py``) reads and writes every field.

Older folders hold an older file: ``armcap_project.json`` (the window's and ``armcap study``'s
manifest, schemas 1-2) or a schema-1 ``study.json`` (the demo's, and the list of processed trials
``armcap study process`` wrote beside the manifest).  :func:`find_study` tells which a folder holds;
the readers read each; opening one to change it migrates it (the old file is kept as
:func:`backup_name`).

Changes are made under the study's lock (:func:`study_lock`, ``.armcap-study.lock`` in the folder):
read, change, write, so that two commands changing one study never write a stale copy over
each other's change.  Writing is atomic, keeps the last three versions (``study.json.bak1`` …
``.bak3``) and refuses to overwrite a record of a newer armcap.  No Qt; standard library only.
"""
from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import shutil
from pathlib import Path

from app.core.errors import InputFileError
from app.core.files.atomic import atomic_write_text
from app.core.files.transaction import file_lock

STUDY_FILE = "study.json"
KIND = "armcap.study"
SCHEMA_VERSION = 3          # 3: one record for every command (the project manifest's fields, every trial)
OLD_PROJECT_FILE = "armcap_project.json"
OLD_PROJECT_KIND = "armcap.project"
LOCK_FILE = ".armcap-study.lock"
N_BACKUPS = 3
#: Bytes read from each of the start, middle and end of a video for its content hash.
HASH_BLOCK = 1 << 20


class StudyFileError(InputFileError):
    """A study record that cannot be used, with the reason (one line)."""


class NewerStudyError(StudyFileError):
    """The record was written by a newer armcap; it is left untouched."""


# --------------------------------------------------------------------------- which file
def find_study(folder) -> tuple[str, Path] | None:
    """Which study file ``folder`` holds: ``("record", study.json)`` (this schema),
    ``("old-project", armcap_project.json)``, ``("old-study", study.json)`` (schema 1), or None.
    An old project manifest wins over the schema-1 ``study.json`` written beside it."""
    folder = Path(folder)
    sj, pj = folder / STUDY_FILE, folder / OLD_PROJECT_FILE
    head = _peek(sj) if sj.is_file() else None
    if head is not None and (head.get("kind") == OLD_PROJECT_KIND or _version(head) >= SCHEMA_VERSION):
        return "record", sj
    if pj.is_file():
        return "old-project", pj
    if sj.is_file():
        return ("old-study" if head is not None else "record"), sj      # unreadable: the reader says why
    return None


def _peek(path: Path) -> dict | None:
    try:
        d = json.loads(path.read_text(encoding="utf-8-sig"))
    except (OSError, ValueError):
        return None
    return d if isinstance(d, dict) else None


def _version(d: dict) -> int:
    try:
        return int(d.get("schema_version", 1) or 1)
    except (TypeError, ValueError):
        return 0


def missing_study_line(folder, trial_too: bool = False) -> str:
    """Why ``folder`` holds no study, and what to do: its record deleted (a backup to restore named),
    or never a study (``trial_too``: for a reader that also takes a processed trial's folder, said
    in the same line)."""
    folder = Path(folder)
    backups = sorted(folder.glob(f"{STUDY_FILE}.bak*")) + sorted(folder.glob("*-backup.json"))
    if backups:
        return (f"no {STUDY_FILE} (the study's record) here, but its backup {backups[0].name} is: the record was "
                f"deleted or moved; copy {backups[0].name} to {STUDY_FILE} to restore it")
    if (folder / "results").is_dir() or (folder / "raw").is_dir() or (folder / "calibration").is_dir():
        return (f"no {STUDY_FILE} (the study's record) here, though the folder holds a study's results or "
                "recordings: the record was deleted or moved; put it back (nothing was changed)")
    if trial_too:
        return (f"no {STUDY_FILE} (a study's record) nor trial.json (a processed trial) here: give a study folder "
                "or a processed trial's folder (armcap study new DIR makes a study)")
    return f"no {STUDY_FILE} here: not a study folder (armcap study new DIR makes one)"


def backup_name(path) -> Path:
    """Where an old-format study file is kept when its folder is migrated:
    ``armcap_project.json`` -> ``armcap_project.schema2-backup.json``."""
    path = Path(path)
    d = _peek(path) or {}
    return path.with_name(f"{path.stem}.schema{_version(d)}-backup{path.suffix}")


# --------------------------------------------------------------------------- reading and writing
def read_record(path) -> dict:
    """A study file (``study.json`` of any schema, or an old ``armcap_project.json``) as a dict;
    :class:`StudyFileError` naming the file when it is not one, :class:`NewerStudyError` when a
    newer armcap wrote it."""
    path = Path(path)
    if path.is_dir():
        path = path / STUDY_FILE
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise StudyFileError(missing_study_line(path.parent), path.parent) from None
    except UnicodeDecodeError as err:
        raise StudyFileError(f"not a study record (not UTF-8 text at byte {err.start})", path) from None
    except OSError as err:
        raise StudyFileError(f"cannot read the study record ({err.strerror})", path) from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as err:
        hint = " (the file ends early: truncated?)" if err.pos >= len(text.rstrip()) else ""
        bak = path.with_name(path.name + ".bak1")
        extra = f"; the previous version is kept in {bak.name}" if bak.exists() else ""
        raise StudyFileError(f"the study record is damaged{hint}: {err.msg} at line {err.lineno} column "
                             f"{err.colno}; it was left unchanged{extra}", path) from None
    if not isinstance(d, dict):
        raise StudyFileError("not a study record (expected a JSON object)", path)
    if d.get("kind") not in (None, KIND, OLD_PROJECT_KIND):
        raise StudyFileError(f"not an armcap study (kind '{d.get('kind')}')", path)
    v = _version(d)
    if v <= 0:
        raise StudyFileError(f"schema_version '{d.get('schema_version')}' is not a whole number", path)
    if v > SCHEMA_VERSION:
        raise NewerStudyError(f"written by a newer armcap (study schema {v}; this one reads up to "
                              f"{SCHEMA_VERSION}); open it with that version; it was not changed", path)
    if not isinstance(d.get("trials"), list):
        raise StudyFileError("no 'trials' list", path)
    return d


def study_lock(folder, wait_s: float = 60.0):
    """The study's lock (a ``with`` block): changes to its record are made one at a time."""
    folder = Path(folder).absolute()
    return file_lock(folder / LOCK_FILE, wait_s,
                     busy=f"{folder}: {{who}} has been changing this study for over {wait_s:g} s; try again "
                          "when it is done")


def write_record(folder, record: dict, software: str) -> Path:
    """Write ``record`` as ``folder/study.json`` (under the study's lock, atomically, the last
    versions kept as ``.bak1``…); a record of a newer armcap there is refused, never overwritten."""
    folder = Path(folder)
    path = folder / STUDY_FILE
    d = dict(record)
    d["schema_version"], d["kind"] = SCHEMA_VERSION, KIND
    d["software"] = software
    d["saved"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    folder.mkdir(parents=True, exist_ok=True)
    with study_lock(folder):
        if path.exists():
            old = _peek(path)
            if old is not None and _version(old) > SCHEMA_VERSION and old.get("kind") != OLD_PROJECT_KIND:
                raise NewerStudyError(f"holds the study of a newer armcap (schema {_version(old)}); not "
                                      "overwritten: save to another folder", path)
            _rotate_backups(path)
        atomic_write_text(path, json.dumps(d, indent=1) + "\n")
    return path


def _rotate_backups(path: Path) -> None:
    for k in range(N_BACKUPS - 1, 0, -1):
        src = path.with_name(f"{path.name}.bak{k}")
        if src.exists():
            os.replace(src, path.with_name(f"{path.name}.bak{k + 1}"))
    shutil.copy2(path, path.with_name(f"{path.name}.bak1"))


def keep_old_files(folder) -> list[Path]:
    """After a migration: the old-format study files of ``folder`` moved to their backup names
    (:func:`backup_name`); returns the backups.  A schema-1 ``study.json`` already replaced by the
    record is not touched (the caller copies it first)."""
    out = []
    p = Path(folder) / OLD_PROJECT_FILE
    if p.is_file():
        dst = backup_name(p)
        os.replace(p, dst)
        out.append(dst)
    return out


# --------------------------------------------------------------------------- videos
def video_fingerprint(path) -> dict:
    """``{"size": bytes, "hash": hex}`` of a video: the size and a SHA-256 of the size and of
    :data:`HASH_BLOCK` bytes at the start, middle and end - fast on any length, and another
    recording (or the same file re-encoded) gives another hash."""
    path = Path(path)
    size = path.stat().st_size
    h = hashlib.sha256(str(size).encode("ascii"))
    with open(path, "rb") as f:
        for at in sorted({0, max(0, size // 2 - HASH_BLOCK // 2), max(0, size - HASH_BLOCK)}):
            f.seek(at)
            h.update(f.read(HASH_BLOCK))
    return {"size": size, "hash": h.hexdigest()[:32]}


def video_change(path, size: int | None, digest: str | None) -> str | None:
    """None when the video at ``path`` is the recording the record describes (its ``size`` and
    ``hash``; unknown ones not compared), else what changed (one line)."""
    try:
        now = video_fingerprint(path)
    except OSError as err:
        return f"cannot read the video ({err.strerror})"
    if size is not None and now["size"] != int(size):
        return (f"the video changed since it was added ({int(size)} -> {now['size']} bytes): another recording? "
                "add the trial again with this video, or put the original back")
    if digest and now["hash"] != digest:
        return ("the video's content changed since it was added (same size, another content hash): another "
                "recording? add the trial again with this video, or put the original back")
    return None


__all__ = ["KIND", "LOCK_FILE", "NewerStudyError", "OLD_PROJECT_FILE", "OLD_PROJECT_KIND", "SCHEMA_VERSION",
           "STUDY_FILE", "StudyFileError", "backup_name", "find_study", "keep_old_files", "missing_study_line",
           "read_record", "study_lock", "video_change", "video_fingerprint", "write_record"]
