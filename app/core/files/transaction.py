"""Output folders written as one transaction.

A run's files go into a hidden sibling folder ``.<name>.armcap-new-<run>.<pid>``;
when every file is written (and fsync'ed) a manifest naming the run and the
SHA-256 of each file is written last, then the old folder is renamed to
``.<name>.armcap-old-<run>.<pid>`` (the backup), the new one to ``<name>``, and the
backup removed.  A crash at any moment therefore leaves either the old folder
whole (the new one is incomplete and is removed on the next write or read) or
the new one complete (its manifest verifies; the next write or read finishes
the swap).  No file of an earlier run survives unless the writer says it is
not its own (``carry``): a re-run never leaves stale results beside new ones.
The folders' names end in the writer's process id: a transaction still under
way in another process (a window reading while a worker writes) is left alone.

The manifest is a dict ``{"id": RUN, "files": {relative/path: sha256}}``; a
trial folder keeps it in ``trial.json`` under ``"run"``, other folders (export,
report) in ``.armcap-run.json``.  :func:`check_folder` verifies a folder
against it and raises :class:`MixedFolderError` naming the first file that
does not belong.

No Qt; standard library only.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import secrets
import shutil
import time
from pathlib import Path
from typing import Callable, Iterable

from app.core.errors import ArmcapError, InputFileError

RUN_FILE = ".armcap-run.json"
NEW_TAG = ".armcap-new-"
OLD_TAG = ".armcap-old-"
#: Most files of an existing folder a transaction keeps (by hard link) before it refuses the folder.
MAX_CARRY = 20000
#: Staging folders of this process's transactions under way (see :func:`abandon_all`).
_UNDER_WAY: set[Path] = set()
#: Folders this process's transactions replaced, in order (see :func:`committed_folders`).
_COMMITTED: list[Path] = []


def committed_folders(clear: bool = False) -> list[Path]:
    """The folders this process's transactions have replaced so far (``clear``: then forget them)."""
    out = list(_COMMITTED)
    if clear:
        _COMMITTED.clear()
    return out


def abandon_all() -> None:
    """Remove the staging folders of every transaction under way in this process, for a program that
    ends at once (Ctrl-C where no exception can be raised): the old folders stay as they are."""
    for p in list(_UNDER_WAY):
        _rmtree(p)
    _UNDER_WAY.clear()


class MixedFolderError(InputFileError):
    """A folder's files do not all belong to the run its manifest names."""


def new_run_id() -> str:
    """A run id: UTC time (sortable) + 6 random hex digits, e.g. ``20261216T203011Z-3fa2c1``."""
    return time.strftime("%Y%m%dT%H%M%SZ", time.gmtime()) + "-" + secrets.token_hex(3)


def sha256_of(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _files(folder: Path) -> list[str]:
    """Every regular file under ``folder`` (relative posix paths), the manifest and
    leftovers of nested transactions excluded."""
    out = []
    for root, dirs, names in os.walk(folder):
        dirs[:] = sorted(d for d in dirs if NEW_TAG not in d and OLD_TAG not in d)
        for n in sorted(names):
            if n == RUN_FILE or (n.startswith(".") and n.endswith(".tmp")):
                continue
            out.append(Path(root, n).relative_to(folder).as_posix())
    return out


def hash_files(folder, names: Iterable[str] | None = None) -> dict[str, str]:
    """``{relative name: sha256}`` of ``names`` (default: every file) under ``folder``."""
    folder = Path(folder)
    return {n: sha256_of(folder / n) for n in (_files(folder) if names is None else names)}


def read_run_file(folder) -> dict | None:
    """The ``.armcap-run.json`` manifest of ``folder`` (None when absent or unreadable)."""
    p = Path(folder) / RUN_FILE
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return d if isinstance(d, dict) and isinstance(d.get("files"), dict) else None


def verify(folder, manifest: dict | None) -> str | None:
    """None when every file ``manifest`` lists is in ``folder`` with its hash, else
    the reason (one line) naming the first file that does not belong."""
    folder = Path(folder)
    if not manifest or not isinstance(manifest.get("files"), dict):
        return "no run manifest"
    for name, digest in manifest["files"].items():
        p = folder / name
        if not p.is_file():
            return f"{name} of run {manifest.get('id')} is missing"
        try:
            if sha256_of(p) != digest:
                return f"{name} does not belong to run {manifest.get('id')} (its content changed after that run)"
        except OSError as err:
            return f"{name}: cannot read ({err.strerror})"
    return None


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _fsync_tree(folder: Path) -> None:
    for root, _dirs, names in os.walk(folder):
        for n in names:
            with contextlib.suppress(OSError):
                fd = os.open(os.path.join(root, n), os.O_RDONLY)
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
        _fsync_dir(Path(root))


def _rmtree(path: Path) -> None:
    shutil.rmtree(path, ignore_errors=True)
    if path.exists() and not path.is_dir():
        with contextlib.suppress(OSError):
            path.unlink()


def default_complete(folder: Path) -> bool:
    """A staging folder is complete when its ``.armcap-run.json`` verifies."""
    return verify(folder, read_run_file(folder)) is None


def _writer_alive(p: Path) -> bool:
    """True when the process that made staging/backup folder ``p`` (its name ends ``.<pid>``) still
    runs - its transaction is under way, not left behind (this process's own included)."""
    try:
        pid = int(p.name.rsplit(".", 1)[1])
    except (IndexError, ValueError):
        return False
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except OSError:
        return True
    try:                                    # killed but not reaped yet: gone
        with open(f"/proc/{pid}/stat", encoding="ascii") as f:
            return f.read().rsplit(")", 1)[-1].split()[0] != "Z"
    except OSError:
        return True


def leftovers(final) -> tuple[list[Path], list[Path]]:
    """(staging folders, backup folders) a crashed transaction on ``final`` left behind
    (those of a transaction still running are not)."""
    final = Path(final)
    parent = final.parent
    if not parent.is_dir():
        return [], []
    new, old = [], []
    with contextlib.suppress(OSError):
        for p in parent.iterdir():
            if p.name.startswith(f".{final.name}{NEW_TAG}") and not _writer_alive(p):
                new.append(p)
            elif p.name.startswith(f".{final.name}{OLD_TAG}") and not _writer_alive(p):
                old.append(p)
    return sorted(new), sorted(old)


def recover(final, complete: Callable[[Path], bool] = default_complete) -> None:
    """Finish or undo a transaction a crash interrupted on ``final``.

    ``final`` present: staging and backup leftovers are removed.  ``final``
    missing (the crash fell between the two renames): the newest complete
    staging folder becomes ``final``, else the backup is put back."""
    final = Path(final)
    new, old = leftovers(final)
    if not new and not old:
        return
    try:
        if not final.exists():
            done = [p for p in new if complete(p)]
            if done:
                os.rename(done[-1], final)
                new.remove(done[-1])
            elif old:
                os.rename(old[-1], final)
                old.remove(old[-1])
        for p in new + old:
            _rmtree(p)
    except OSError:
        pass          # a read-only place: the reader still sees a whole folder or none


def _link_tree(src: Path, dst: Path) -> None:
    """``src`` (file or folder) into ``dst`` by hard links (a copy where links fail)."""
    if src.is_dir():
        shutil.copytree(src, dst, copy_function=_link_or_copy, dirs_exist_ok=True)
    else:
        dst.parent.mkdir(parents=True, exist_ok=True)
        _link_or_copy(src, dst)


def _link_or_copy(src, dst):
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)
    return dst


def check_output_folder(final) -> Path:
    """Refuse (ArmcapError, one line) an output folder that is a file, lies under
    a file, or whose parent cannot be written."""
    final = Path(final)
    if final.exists() and not final.is_dir():
        raise ArmcapError(f"{final}: is a file, not a folder; choose a folder for --out")
    for p in [final, *final.parents]:
        if p.exists():
            if not p.is_dir():
                raise ArmcapError(f"{final}: {p} is a file, not a folder; choose another --out")
            break
    top = next((p for p in [final.parent, *final.parent.parents] if p.exists()), None)
    if top is not None and str(top.resolve()).startswith(("/proc", "/sys")):
        raise ArmcapError(f"{final}: {top} is a system folder (not for files); choose another --out")
    if top is not None and not os.access(top, os.W_OK | os.X_OK):
        raise ArmcapError(f"{final}: cannot write into {top} (read-only or no permission); choose another --out")
    return final


class FolderTransaction:
    """``with FolderTransaction(out) as tx: write into tx.path; tx.commit()``.

    ``carry(name)``: True for a top-level entry of the old folder that is not
    this writer's own (kept in the new folder, by hard link); everything else of
    the old folder is dropped.  ``manifest``: False when the writer records the
    manifest itself (a trial's ``trial.json``); ``complete``: how recovery tells
    a finished staging folder.  Leaving the ``with`` without ``commit()`` (an
    exception, Ctrl-C) removes the staging folder and leaves the old one whole.
    """

    def __init__(self, final, carry: Callable[[str], bool] | None = None, run_id: str | None = None,
                 manifest: bool = True, complete: Callable[[Path], bool] = default_complete):
        self.final = Path(final).absolute()
        self.run_id = run_id or new_run_id()
        self.carry = carry
        self.manifest = manifest
        self.complete = complete
        self.path = self.final.parent / f".{self.final.name}{NEW_TAG}{self.run_id}.{os.getpid()}"
        self.backup = self.final.parent / f".{self.final.name}{OLD_TAG}{self.run_id}.{os.getpid()}"
        self.committed = False

    def __enter__(self) -> "FolderTransaction":
        check_output_folder(self.final)
        recover(self.final, self.complete)
        self._check_takeover()
        self.final.parent.mkdir(parents=True, exist_ok=True)
        self.path.mkdir()
        _UNDER_WAY.add(self.path)
        return self

    def __exit__(self, exc_type, exc, tb):
        _UNDER_WAY.discard(self.path)
        if not self.committed:
            if self.backup.exists() and not self.final.exists():   # stopped between the swap's two renames
                os.rename(self.backup, self.final)
            _rmtree(self.path)
        return False

    def _check_takeover(self) -> None:
        """Refuse to replace a folder that is clearly not an output folder: the
        working folder (or one above it), a home folder, or one holding more than
        MAX_CARRY other files (they would all be linked into the new folder)."""
        if not self.final.is_dir():
            return
        cwd = Path.cwd().absolute()
        if self.final == cwd or self.final in cwd.parents or self.final == Path.home().absolute() \
                or self.final.parent == self.final:
            raise ArmcapError(f"{self.final}: the output replaces its folder as a whole; give a folder of its own "
                              "(e.g. a new subfolder) for --out")
        if self.carry is None:
            return
        n = 0
        for name in self.carried():
            p = self.final / name
            n += 1 if not p.is_dir() else sum(len(f) for _, _, f in os.walk(p))
            if n > MAX_CARRY:
                raise ArmcapError(f"{self.final}: holds more than {MAX_CARRY} other files; give the output a "
                                  "folder of its own for --out")

    def carried(self) -> list[str]:
        """Top-level names of the old folder that the new one keeps."""
        if self.carry is None or not self.final.is_dir():
            return []
        return [p.name for p in sorted(self.final.iterdir())
                if p.name != RUN_FILE and self.carry(p.name) and not (self.path / p.name).exists()]

    def commit(self, before_swap: Callable[[Path], None] | None = None) -> Path:
        """Carry the old folder's foreign entries, write the manifest, swap; returns ``final``.

        ``before_swap(staging)`` runs after the carry (a trial writer writes its
        ``trial.json`` with the hashes there)."""
        carried = self.carried()
        for name in carried:
            _link_tree(self.final / name, self.path / name)
        if before_swap is not None:
            before_swap(self.path)
        if self.manifest:
            own = [f for f in _files(self.path) if f.split("/", 1)[0] not in carried]
            d = {"id": self.run_id, "files": hash_files(self.path, own)}
            tmp = self.path / (RUN_FILE + ".part")
            tmp.write_text(json.dumps(d, indent=1) + "\n", encoding="utf-8")
            os.replace(tmp, self.path / RUN_FILE)
        _fsync_tree(self.path)
        backup = self.backup
        had_old = self.final.exists()
        _UNDER_WAY.discard(self.path)          # from here on an end at once is a crash that recovery finishes
        if had_old:
            os.rename(self.final, backup)
        os.rename(self.path, self.final)
        self.committed = True
        _COMMITTED.append(self.final)
        _fsync_dir(self.final.parent)
        if had_old:
            _rmtree(backup)
        return self.final


def write_outputs(final, overwrite: bool, write: Callable[[Path], tuple[list, bool]]) -> tuple[list[Path], bool]:
    """An output folder (export, report) written as one transaction.

    ``write(staging) -> (written paths, cancelled)`` writes the run's files.
    Without ``overwrite`` a file the run writes that the folder already holds
    is refused (ArmcapError naming it, the folder unchanged) and the folder's
    other files are kept; with ``overwrite`` the files of the folder's previous
    run are replaced or dropped (none stays stale) and only files that run did
    not write are kept.  A cancelled run leaves the old folder as it was.
    Returns (the written paths under ``final``, cancelled)."""
    final = Path(final).absolute()
    old = read_run_file(final) if final.is_dir() else None
    own_old = {n.split("/", 1)[0] for n in (old or {}).get("files", {})}
    carry = (lambda n: n not in own_old) if overwrite else (lambda n: True)
    with FolderTransaction(final, carry=carry) as tx:
        written, cancelled = write(tx.path)
        if cancelled:
            return [], True
        rel = [Path(p).absolute().relative_to(tx.path) for p in written]
        if not overwrite:
            clash = next((r for r in rel if (final / r).exists()), None)
            if clash is not None:
                raise ArmcapError(f"{final / clash} already exists; add --force to replace it (nothing was "
                                  "written)")
        tx.commit()
    return [final / r for r in rel], False


def check_folder(folder, manifest: dict | None = None, what: str = "folder") -> None:
    """Refuse a folder whose files are not all of one run (MixedFolderError naming
    the file), after :func:`recover` (a crash between the two renames leaves the
    folder missing and its backup or complete new run beside it).  ``manifest`` None: ``.armcap-run.json`` (a folder without any
    manifest, written before runs were recorded, is accepted)."""
    folder = Path(folder)
    recover(folder)                 # a write a crash interrupted is finished or undone first
    m = manifest if manifest is not None else read_run_file(folder)
    if m is None:
        return
    why = verify(folder, m)
    if why:
        raise MixedFolderError(f"this {what} mixes runs: {why}; write it again (re-run the command)", folder)


__all__ = ["FolderTransaction", "MixedFolderError", "RUN_FILE", "check_folder", "check_output_folder",
           "hash_files", "new_run_id", "read_run_file", "recover", "verify", "write_outputs"]
