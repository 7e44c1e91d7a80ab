"""Where an output may go: the one check every command makes before its work, and the
file system's refusals said with their real reason and the user's own path.

:func:`check_output_place` refuses, as one line naming the path given: a folder
output that is a file (or a file output that is a folder), a path under a file,
/proc, /sys or /dev, a place that cannot be written (read-only file system, no
permission, an immutable folder: proved by making a hidden folder there), a
name too long for the file system once the hidden staging name is added, a
folder that is not the output's own (the home folder, the working folder or one
above it, the root), and less free disk than an estimate.

:func:`os_error_line` turns an :class:`OSError` met while writing into the same
kind of line: the user's path (not the hidden temporary or staging name), the
reason (read-only, no permission, not a folder, is a folder, name too long, disk
full) and what to do.

No Qt; standard library only.
"""
from __future__ import annotations

import errno
import os
import re
import shutil
import tempfile
from pathlib import Path

from app.core.errors import ArmcapError

#: Characters the hidden staging names add to an output's own name: a folder's
#: ``.NAME.armcap-new-<run id>.<pid>`` (run id 23, pid up to 7), a file's ``.NAME.<8>.tmp``.
STAGING_EXTRA = {"folder": len("..armcap-new-") + 23 + 1 + 7, "file": len("..") + 8 + len(".tmp")}
SYSTEM_FOLDERS = ("/proc", "/sys", "/dev")

_REASONS = {
    errno.EROFS: ("the file system is read-only", "choose another place"),
    errno.EACCES: ("no permission to write there", "choose another place or change the folder's permissions"),
    errno.EPERM: ("writing there is not permitted, an immutable or protected folder", "choose another place"),
    errno.ENOTDIR: ("a part of the path is a file, not a folder", "choose another place"),
    errno.EISDIR: ("is a folder, not a file", "give a file name"),
    errno.ENAMETOOLONG: ("the name is too long for the file system", "choose a shorter name"),
    errno.ENOSPC: ("No space left on device (the disk is full)", "free some space or choose another place"),
    errno.EDQUOT: ("the disk quota is used up", "free some space or choose another place"),
    errno.EEXIST: ("already exists", "choose another name"),
    errno.ENOENT: ("a folder on the way does not exist (or was removed while writing)", "check the path"),
    errno.EXDEV: ("lies on another disk than its staging folder", "choose another place"),
}


def os_reason(err: OSError) -> tuple[str, str]:
    """(the reason in words, what to do) for an OSError of a write."""
    if err.errno in _REASONS:
        return _REASONS[err.errno]
    return (err.strerror or str(err)), "choose another place"


_STAGED = re.compile(r"^\.(.+)\.armcap-(?:new|old)-[^/]+$")
_TMP_FILE = re.compile(r"^\.(.+)\.[A-Za-z0-9_]{8}\.tmp$")
_TMP_TARGET = re.compile(r"^\.(.+)\.[A-Za-z0-9_]{8}(\.[A-Za-z0-9]+)$")
_PROBE = re.compile(r"^\.armcap-probe-")


def user_path(path) -> str:
    """``path`` with armcap's hidden staging and temporary names put back to the names the
    user gave: ``/x/.trial.armcap-new-RUN.PID/points3d.csv`` -> ``/x/trial/points3d.csv``,
    ``/x/.cam.json.ab12cd34.tmp`` -> ``/x/cam.json``; a probe folder -> the folder it was made in."""
    if path is None:
        return ""
    parts = []
    for part in Path(str(path)).parts:
        if _PROBE.match(part):
            break
        m = _STAGED.match(part) or _TMP_FILE.match(part)
        if m:
            part = m.group(1)
        else:
            m = _TMP_TARGET.match(part)
            if m:
                part = m.group(1) + m.group(2)
        parts.append(part)
    return str(Path(*parts)) if parts else str(path)


def os_error_line(err: OSError, out=None) -> str:
    """One line for an OSError met while writing: ``PATH: reason; what to do``.  ``out``: the
    output the user gave, named when the error carries no path."""
    reason, todo = os_reason(err)
    where = user_path(err.filename) if err.filename else (str(out) if out is not None else "the output")
    return f"{where}: {reason}; {todo}" + (" for --out" if out is not None and todo.startswith("choose") else "")


def _existing_ancestor(p: Path) -> Path | None:
    for q in [p, *p.parents]:
        if q.exists() or q.is_symlink():
            return q
    return None


def _name_max(folder: Path) -> int:
    try:
        return int(os.pathconf(folder, "PC_NAME_MAX"))
    except (OSError, ValueError, AttributeError):
        return 255


def _probe_write(folder: Path, out: Path, option: str) -> None:
    """Make and remove a hidden folder in ``folder`` (root passes os.access on an immutable folder or a
    read-only mount: only a write proves it)."""
    try:
        probe = tempfile.mkdtemp(prefix=".armcap-probe-", dir=folder)
        os.rmdir(probe)
    except OSError as err:
        reason, todo = os_reason(err)
        raise ArmcapError(f"{out}: cannot write into {folder}: {reason}; {todo} for {option}") from None


def check_output_place(out, kind: str = "folder", estimate_bytes: int = 0, own_folder: bool = True,
                       option: str = "--out") -> Path:
    """``out`` (a folder, or a file with ``kind="file"``) can be written: raises ArmcapError (one
    line naming ``out``) before any work when it cannot.  ``own_folder``: a folder output must not
    be the home folder, the working folder or one above it (its contents would be replaced, or
    mixed with the output's).  ``estimate_bytes``: the free disk needed.  ``option``: the command
    line option the messages name."""
    out = Path(out)
    absolute = Path(os.path.abspath(out))
    if kind == "folder" and out.exists() and not out.is_dir():
        raise ArmcapError(f"{out}: is a file, not a folder; give a folder for {option}")
    if kind == "file" and out.is_dir():
        raise ArmcapError(f"{out}: is a folder; give a file name for {option}")
    top = _existing_ancestor(absolute if kind == "folder" else absolute.parent)
    if top is None:
        raise ArmcapError(f"{out}: no part of this path exists")
    if not top.is_dir():
        raise ArmcapError(f"{out}: {top} is a file, not a folder; choose another {option}")
    real = str(top.resolve())
    if any(real == s or real.startswith(s + "/") for s in SYSTEM_FOLDERS):
        raise ArmcapError(f"{out}: {top} is a system folder (not for files); choose another {option}")
    if kind == "folder" and own_folder:
        here = Path(os.path.abspath(os.getcwd()))
        home = Path(os.path.abspath(Path.home()))
        target = Path(os.path.realpath(absolute))
        if target in (Path(os.path.realpath(home)), Path("/")) or target == Path(os.path.realpath(here)) \
                or target in Path(os.path.realpath(here)).parents:
            what = ("the home folder" if target == Path(os.path.realpath(home)) else
                    "the working folder" if target == Path(os.path.realpath(here)) else "a folder above the working one")
            raise ArmcapError(f"{out}: is {what}; the output is written as folders of its own - give a new "
                              f"subfolder for {option} (e.g. {option} results)")
    limit = _name_max(top)
    new_parts, q = [], absolute
    while q != top and q != q.parent:           # the names this output makes, from the output up
        new_parts.append(q)
        q = q.parent
    for p in new_parts or [absolute]:
        extra = STAGING_EXTRA[kind] if p == absolute else 0
        size = len(os.fsencode(p.name))
        if size + extra > limit:
            more = f" with the {extra} characters of armcap's hidden staging name" if extra else ""
            raise ArmcapError(f"{out}: the name {p.name[:24]}… is {size} bytes long{more}, above the file "
                              f"system's limit of {limit}; choose a shorter name for {option}")
    # where the new entries are made: beside an existing folder (it is replaced as a whole by a
    # sibling) and inside it (a study's trials), else in the nearest existing folder on the way
    places = [top] if top != absolute else [absolute.parent, absolute]
    for folder in places:
        _probe_write(folder, out, option)           # the file system's own answer, with its reason
    if estimate_bytes > 0:
        try:
            free = shutil.disk_usage(top).free
        except OSError:
            free = None
        if free is not None and free < estimate_bytes:
            raise ArmcapError(f"{out}: {free / 1e6:.1f} MB free on its disk, the output needs about "
                              f"{estimate_bytes / 1e6:.1f} MB; free some space or choose another {option}")
    return out


__all__ = ["STAGING_EXTRA", "check_output_place", "os_error_line", "os_reason", "user_path"]
