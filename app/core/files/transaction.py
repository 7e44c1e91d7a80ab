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

One writer at a time: a transaction holds the output's lock (:func:`output_lock`, a hidden
``.<name>.armcap-lock`` file beside it, locked by the operating system, so a killed writer's lock
is free at once); a second writer to the same output is refused with one line naming the
process that writes it.  A command may take the lock before its work (``armcap process`` does),
so that the second run is refused before it starts, not after.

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
import threading
import time
from pathlib import Path
from typing import Callable, Iterable

from app.core.errors import ArmcapError, InputFileError
from app.core.files.place import check_output_place

RUN_FILE = ".armcap-run.json"
NEW_TAG = ".armcap-new-"
OLD_TAG = ".armcap-old-"
LOCK_TAG = ".armcap-lock"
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
    release_all_locks()


# --------------------------------------------------------------------------- one writer at a time
class LockedError(ArmcapError):
    """Another process holds the lock of an output or a record."""


#: Locks this process holds: lock file -> [open file descriptor, depth] (re-entrant in a process).
_HELD: dict[str, list] = {}
_HELD_GUARD = threading.Lock()


def lock_path_of(final) -> Path:
    """The lock file of output ``final``: ``.<name>.armcap-lock`` beside it."""
    final = Path(final).absolute()
    return final.parent / f".{final.name}{LOCK_TAG}"


def _try_lock(fd: int) -> bool:
    try:
        import fcntl
    except ImportError:                                   # Windows
        import msvcrt
        try:
            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
            return True
        except OSError:
            return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except BlockingIOError:
        return False


def _holder(path: Path) -> str:
    """Who holds a lock file, as written into it by its holder ("process 1234")."""
    try:
        text = path.read_text(encoding="ascii").strip()
    except (OSError, UnicodeDecodeError):
        return "another process"
    return f"process {text}" if text.isdigit() else "another process"


@contextlib.contextmanager
def file_lock(path, wait_s: float = 0.0, busy: str | None = None):
    """Hold the lock file ``path`` (created when absent) for the ``with`` block.

    Locked by the operating system (``flock``; Windows: ``msvcrt.locking``): the lock ends with its
    process, however it ends, and a leftover lock file is never mistaken for a live lock.
    Re-entrant within a process.  Held by another process: wait up to ``wait_s`` seconds, then
    raise :class:`LockedError` with ``busy`` (``{who}`` replaced by the holder, e.g. "process 1234")."""
    path = Path(path).absolute()
    key = str(path)
    with _HELD_GUARD:
        held = _HELD.get(key)
        if held is not None:
            held[1] += 1
    if held is None:
        made = [d for d in [path.parent, *path.parent.parents] if not d.exists()]
        path.parent.mkdir(parents=True, exist_ok=True)
        deadline = time.monotonic() + max(0.0, wait_s)
        while True:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                if _try_lock(fd):
                    if _same_file(fd, path):
                        break
                    os.close(fd)               # its holder removed the file as it let go: lock the new one
                    continue
                os.close(fd)
            except BaseException:
                os.close(fd)
                raise
            if time.monotonic() >= deadline:
                who = _holder(path)
                raise LockedError((busy or "{path}: locked by {who}").format(who=who, path=path))
            time.sleep(0.05)
        with contextlib.suppress(OSError):
            os.ftruncate(fd, 0)
            os.pwrite(fd, str(os.getpid()).encode("ascii"), 0)
        with _HELD_GUARD:
            _HELD[key] = [fd, 1, made]
    try:
        yield path
    finally:
        with _HELD_GUARD:
            entry = _HELD.get(key)
            done = entry is not None and entry[1] == 1
            if entry is not None:
                entry[1] -= 1
            if done:
                del _HELD[key]
        if done:
            _release(path, entry[0], entry[2])


def _same_file(fd: int, path: Path) -> bool:
    """The locked descriptor is still the file at ``path`` (not one its last holder removed)."""
    try:
        a, b = os.fstat(fd), os.stat(path)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def _release(path: Path, fd: int, made: list[Path] = ()) -> None:
    """Remove the lock file while still holding it (a waiter then finds it gone and locks a new one:
    :func:`_same_file`), then let go; nothing is left beside the output, and the folders made for
    the lock file go again when nothing else was written into them."""
    with contextlib.suppress(OSError):
        os.unlink(path)
    with contextlib.suppress(OSError):
        os.close(fd)
    for d in made:                       # deepest first
        try:
            os.rmdir(d)
        except OSError:
            break


def release_all_locks() -> None:
    """Let go of every lock this process holds (its lock files removed), for a program that ends at once."""
    with _HELD_GUARD:
        held = list(_HELD.items())
        _HELD.clear()
    for key, (fd, _depth, made) in held:
        _release(Path(key), fd, made)


def output_lock(final, wait_s: float = 0.0):
    """The lock of output folder ``final`` (see :func:`file_lock`): a second writer is refused."""
    final = Path(final).absolute()
    return file_lock(lock_path_of(final), wait_s,
                     busy=f"{final}: {{who}} is writing this output now; wait for it to finish or choose "
                          "another --out")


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
            if n == RUN_FILE or (n.startswith(".") and (n.endswith(".tmp") or n.endswith(LOCK_TAG))):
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
        check_output_place(self.final, own_folder=False)      # the takeover check below says more
        self.final.parent.mkdir(parents=True, exist_ok=True)
        self._lock = contextlib.ExitStack()
        self._lock.enter_context(output_lock(self.final))     # one writer at a time
        try:
            recover(self.final, self.complete)
            self._check_takeover()
            self.path.mkdir()
        except BaseException:
            self._lock.close()
            raise
        _UNDER_WAY.add(self.path)
        return self

    def __exit__(self, exc_type, exc, tb):
        _UNDER_WAY.discard(self.path)
        try:
            if not self.committed:
                if self.backup.exists() and not self.final.exists():   # stopped between the swap's two renames
                    os.rename(self.backup, self.final)
                _rmtree(self.path)
        finally:
            self._lock.close()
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

    def commit(self, before_swap: Callable[[Path], None] | None = None, keep: Iterable[str] = (),
               listed: Iterable[str] = ()) -> Path:
        """Carry the old folder's foreign entries, write the manifest, swap; returns ``final``.

        ``before_swap(staging)`` runs after the carry (a trial writer writes its
        ``trial.json`` with the hashes there).  ``keep``: files of the old folder (relative
        paths, at any depth) linked into the new one where it has none; those also in
        ``listed`` join the new manifest (files of an earlier run the new one keeps), the
        others stay foreign to it."""
        carried = self.carried()
        for name in carried:
            _link_tree(self.final / name, self.path / name)
        listed = set(listed)
        kept_listed = []
        for name in keep:
            dst = self.path / name
            if not dst.exists() and (self.final / name).is_file():
                _link_tree(self.final / name, dst)
                if name in listed:
                    kept_listed.append(name)
        foreign = {n for n in keep if n not in listed}
        if before_swap is not None:
            before_swap(self.path)
        if self.manifest:
            own = [f for f in _files(self.path) if f.split("/", 1)[0] not in carried and f not in foreign]
            d = {"id": self.run_id, "files": hash_files(self.path, own)}
            if kept_listed:
                d["kept"] = sorted(kept_listed)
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


def write_outputs(final, overwrite: bool, write: Callable[[Path], tuple[list, bool]],
                  keep: Callable[[str], bool] | None = None, kept: list | None = None) -> tuple[list[Path], bool]:
    """An output folder (export, report) written as one transaction.

    ``write(staging) -> (written paths, cancelled)`` writes the run's files.
    Without ``overwrite`` a file the run writes that the folder already holds
    is refused (ArmcapError naming it, the folder unchanged) and the folder's
    other files are kept; with ``overwrite`` the files of the folder's previous
    run are replaced, and those this run does not write are dropped (none stays
    stale) unless ``keep(relative path)`` says to keep them (an export of another
    format than this one's); files that no run wrote (the operator's) are always kept.
    The kept files of earlier runs stay in the new manifest; ``kept`` (a list) gets their
    relative paths.  A cancelled run leaves the old folder as it was.
    Returns (the written paths under ``final``, cancelled)."""
    final = Path(final).absolute()
    with FolderTransaction(final) as tx:
        old = read_run_file(final) if final.is_dir() else None
        old_files = _files(final) if final.is_dir() else []
        listed = set((old or {}).get("files", {}))
        written, cancelled = write(tx.path)
        if cancelled:
            return [], True
        rel = [Path(p).absolute().relative_to(tx.path) for p in written]
        if not overwrite:
            clash = next((r for r in rel if (final / r).exists()), None)
            if clash is not None:
                raise ArmcapError(f"{final / clash} already exists; add --force to replace it (nothing was "
                                  "written)")
        new = set(_files(tx.path))
        keep_names = [n for n in old_files if n not in new
                      and (n not in listed or not overwrite or (keep is not None and keep(n)))]
        if len(keep_names) > MAX_CARRY:
            raise ArmcapError(f"{final}: holds more than {MAX_CARRY} other files; give the output a folder of its "
                              "own for --out")
        if kept is not None:
            kept.extend(n for n in keep_names if n in listed)
        tx.commit(keep=keep_names, listed=listed)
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


__all__ = ["FolderTransaction", "LockedError", "MixedFolderError", "RUN_FILE", "check_folder",
           "file_lock", "hash_files", "lock_path_of", "new_run_id", "output_lock", "read_run_file", "recover",
           "verify", "write_outputs"]
