"""Drawn report figures kept between runs, keyed by what they are drawn from.

A figure's drawing (SVG text, a one-page PDF, a PNG) is stored under a key
made of the SHA-256 of the trial's result files (:data:`TRIAL_RESULT_FILES`),
the figure's name and parameters, and the source that makes a report
(:data:`REPORT_CODE`) and this armcap version: a trial whose files did not change
is not drawn again, by the trial report, the study report or another format,
and a changed file, or changed code, draws it anew.  Nothing is ever
looked up by time stamps.

A whole report folder is kept the same way (:meth:`FigureCache.get_files`):
the report of a trial whose files, output place and formats did not change
is the same report, written again from the cache without reading the trial.

The cache lives in the user cache folder (``platformdirs``), or in the folder
named by the environment variable ``ARMCAP_FIGURE_CACHE``; ``off`` there
turns it off.  Entries are written atomically, so two processes drawing the
same figure at once leave one whole entry.

Its size is limited (:data:`DEFAULT_LIMIT_MB`, or ``ARMCAP_FIGURE_CACHE_MB``):
after each report is written the entries used longest ago go first (an entry
read counts as used: its file time is renewed) until the cache is within
the limit.  A report whose pieces went out is drawn again.
"""
from __future__ import annotations

import functools
import hashlib
import os
from pathlib import Path

from app import __version__
from app.core.files.atomic import atomic_write_bytes

#: The files of a trial folder its figures are drawn from.
TRIAL_RESULT_FILES = ("trial.json", "points3d.csv", "angles.csv", "angles_corrected.csv", "camera1_tracks.csv",
                      "camera2_tracks.csv", "camera3_tracks.csv", "sync.json", "calibration1.json",
                      "calibration2.json", "calibration3.json")
ENV = "ARMCAP_FIGURE_CACHE"
LIMIT_ENV = "ARMCAP_FIGURE_CACHE_MB"
#: The cache's size limit (MB) when ``ARMCAP_FIGURE_CACHE_MB`` does not set one; the 10-subject demo's
#: reports (PDF and HTML, the study report's pages and every trial's) take about 55 MB.
DEFAULT_LIMIT_MB = 1000.0
#: The packages of app/core whose source makes a report (hashed into every key).
REPORT_CODE = ("report", "study", "formats", "kinematics")


@functools.lru_cache(maxsize=1)
def code_digest() -> str:
    """SHA-256 of the source a report is made by (:data:`REPORT_CODE`: the figures and reports, the
    study tables, the trial-folder reader, the angle conventions) and the armcap version: a change
    of either makes every figure and report anew."""
    h = hashlib.sha256(__version__.encode())
    core = Path(__file__).resolve().parents[1]
    for p in sorted(q for pkg in REPORT_CODE for q in (core / pkg).rglob("*.py")):
        h.update(p.relative_to(core).as_posix().encode() + b"\0" + p.read_bytes())
    return h.hexdigest()


def trial_digest(folder) -> str:
    """SHA-256 over the names and bytes of the trial folder's result files."""
    h = hashlib.sha256()
    folder = Path(folder)
    for name in TRIAL_RESULT_FILES:
        p = folder / name
        if p.is_file():
            h.update(name.encode() + b"\0")
            h.update(p.read_bytes())
            h.update(b"\0")
    return h.hexdigest()


def figure_key(trial_hash: str, name: str, *params) -> str:
    """The key of one figure of one trial: its files' digest, its name and parameters, the code."""
    text = "\0".join([trial_hash, name, *map(repr, params), code_digest()])
    return hashlib.sha256(text.encode()).hexdigest()


def cache_root() -> Path | None:
    """The cache folder, or None when ``ARMCAP_FIGURE_CACHE=off``."""
    env = os.environ.get(ENV, "").strip()
    if env.lower() == "off":
        return None
    if env:
        return Path(env)
    import platformdirs
    return Path(platformdirs.user_cache_dir("armcap", appauthor=False)) / "figures"


def limit_bytes() -> int:
    """The cache's size limit in bytes (``ARMCAP_FIGURE_CACHE_MB``, else :data:`DEFAULT_LIMIT_MB`)."""
    from app.core.errors import ArmcapError
    text = os.environ.get(LIMIT_ENV, "").strip()
    try:
        mb = float(text) if text else DEFAULT_LIMIT_MB
    except ValueError:
        mb = -1.0
    if not mb >= 0:
        raise ArmcapError(f"{LIMIT_ENV}={text!r}: give the figure cache's size limit in MB (a number ≥ 0, "
                          f"e.g. {DEFAULT_LIMIT_MB:g})")
    return int(mb * 1e6)


class FigureCache:
    """Drawn figures by key and format (``svg``, ``pdf``, ``png``), at most
    ``limit`` bytes (default :func:`limit_bytes`) after each :meth:`trim`."""

    def __init__(self, root: Path | None = None, limit: int | None = None):
        self.root = Path(root) if root is not None else cache_root()
        self.limit = limit if limit is not None else (limit_bytes() if self.root is not None else 0)
        self.hits = 0
        self.misses = 0
        self.page_hits = 0           # whole PDF pages of text (get_page), counted apart from the figures
        self.page_misses = 0

    def _path(self, key: str, fmt: str) -> Path:
        return self.root / key[:2] / f"{key}.{fmt}"

    def get(self, key: str | None, fmt: str) -> bytes | None:
        if self.root is None or not key:
            return None
        p = self._path(key, fmt)
        try:
            data = p.read_bytes()
        except OSError:
            self.misses += 1
            return None
        self.hits += 1
        try:
            os.utime(p)                    # used now: the last to go when the cache is trimmed
        except OSError:
            pass
        return data

    def put(self, key: str | None, fmt: str, data: bytes) -> None:
        if self.root is None or not key:
            return
        try:
            p = self._path(key, fmt)
            p.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(p, data)
        except OSError:                # a read-only or full cache only costs drawing again
            pass

    def get_page(self, key: str) -> bytes | None:
        """A one-page PDF of a report's text page (:mod:`.pdf_layout`), counted in
        :attr:`page_hits` / :attr:`page_misses` rather than with the figures."""
        hits, misses = self.hits, self.misses
        data = self.get(key, "pdf")
        self.hits, self.misses = hits, misses
        if data is None:
            self.page_misses += 1
        else:
            self.page_hits += 1
        return data

    def size(self) -> int:
        """Bytes the cache's entries take."""
        return sum(sz for _, sz, _ in self._entries())

    def _entries(self) -> list[tuple[float, int, Path]]:
        out = []
        if self.root is None or not self.root.is_dir():
            return out
        for sub in os.scandir(self.root):
            if not sub.is_dir():
                continue
            for e in os.scandir(sub.path):
                try:
                    st = e.stat()
                except OSError:            # removed by another process meanwhile
                    continue
                if e.is_file():
                    out.append((st.st_mtime, st.st_size, Path(e.path)))
        return out

    def trim(self) -> int:
        """Remove the entries used longest ago until the cache holds at most
        :attr:`limit` bytes; returns the number removed."""
        entries = self._entries()
        total = sum(sz for _, sz, _ in entries)
        removed = 0
        for _, sz, p in sorted(entries, key=lambda e: e[0]):
            if total <= self.limit:
                break
            try:
                p.unlink()
                removed += 1
            except OSError:                # gone already (another process trimming)
                pass
            total -= sz
        return removed

    # -- whole reports: every file of a report folder under one key ---------
    def get_files(self, key: str) -> dict[str, bytes] | None:
        """{relative name: bytes} of a report stored under ``key``, or None."""
        manifest = self.get(key, "files.json")
        if manifest is None:
            return None
        import json
        out = {}
        for name in json.loads(manifest.decode("utf-8")):
            data = self.get(figure_key(key, name), "bin")
            if data is None:
                return None
            out[name] = data
        return out

    def put_files(self, key: str, root: Path, paths) -> None:
        """Keep the files ``paths`` (under ``root``) of a report under ``key``."""
        if self.root is None:
            return
        import json
        names = []
        for p in paths:
            name = Path(p).relative_to(root).as_posix()
            self.put(figure_key(key, name), "bin", Path(p).read_bytes())
            names.append(name)
        self.put(key, "files.json", json.dumps(names).encode("utf-8"))
        self.trim()
