"""The project: a folder holding a versioned manifest of subjects → tasks → trials.

``<folder>/armcap_project.json``::

    {"schema_version": 1, "kind": "armcap.project", "name": ..., "software": ..., "saved": ...,
     "trials": [{"id": "S01/drinking/1", "subject", "task", "trial",
                 "videos": [{"path": "raw/S01/drinking/1/camera1.avi", "size": 123456, "frames": 120}, ...],
                 "calibrations": ["results/S01/drinking/1/calibration1.json", ...],
                 "seeds": "raw/S01/drinking/1/seeds.csv" | null,
                 "results": "results/S01/drinking/1" | null,
                 "offsets": [0, 3], "every": 1, "m_ratio": 0.333, "ruler_mm": 110.0 | null,
                 ("ratios": [1.0, 2.0], only for cameras at different frame rates),
                 "detect_settings": [{...}, {...}] | null, "standard": "S01/standard/1" | null,
                 "sync_frame": 18 | null, "marks": {"start": 27 | null, "end": 108 | null},
                 "recorded": "2024-05-02" | null,
                 "state": {"calibrated": true, "synced": true, "tracked": true, "reconstructed": true}}]}

Paths are relative to the folder (POSIX separators) when the file lies
inside it, absolute otherwise; "Save As" to another folder re-bases them.
Each video's size (bytes) and frame count are recorded; :meth:`Project.check_videos`
compares them on open and asks a relink hook for a video that moved.

Saving never loses work: a temporary file in the same folder is
``os.replace``-d over the manifest, the previous manifest is kept as
``armcap_project.json.bak1`` (… ``.bak3``), a manifest written by a newer
armcap is refused and never overwritten, and a failed or partial load gives
no project object to save over.  No Qt here: the model is usable headless.
"""
from __future__ import annotations

import datetime as _dt
import json
import os
import shutil
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

from app import __version__
from app.core.errors import ArmcapError
from app.core.fileio import atomic_write_text

SCHEMA_VERSION = 1
KIND = "armcap.project"
MANIFEST = "armcap_project.json"
N_BACKUPS = 3
STATE_KEYS = ("calibrated", "synced", "tracked", "reconstructed")


class ProjectError(ArmcapError):
    """A project folder or manifest that cannot be used, with the reason."""


class NewerSchemaError(ProjectError):
    """The manifest was written by a newer armcap; it is left untouched."""


# --------------------------------------------------------------------------- entries
@dataclass
class VideoRef:
    """One camera's video: ``path`` as stored (relative to the project folder
    or absolute), ``size`` in bytes and ``frames`` (count) when known."""
    path: str
    size: int | None = None
    frames: int | None = None

    def resolve(self, root: Path | None) -> Path:
        p = Path(self.path)
        return p if p.is_absolute() or root is None else Path(root) / p


@dataclass
class TrialState:
    calibrated: bool = False
    synced: bool = False
    tracked: bool = False
    reconstructed: bool = False

    def label(self) -> str:
        """Short text: the steps done, e.g. ``"calibrated, synced, tracked"``."""
        done = [k for k in STATE_KEYS if getattr(self, k)]
        return ", ".join(done) if done else "raw"


@dataclass
class TrialEntry:
    id: str
    subject: str
    task: str
    trial: str
    videos: list[VideoRef] = field(default_factory=list)
    calibrations: list[str] = field(default_factory=list)
    seeds: str | None = None
    results: str | None = None
    offsets: list[int] = field(default_factory=lambda: [0, 0])
    every: int = 1
    m_ratio: float = 1.0 / 3.0
    ruler_mm: float | None = None
    detect_settings: list | None = None
    standard: str | None = None
    sync_frame: int | None = None       # camera-1 frame of the sync event (the take's frame 0)
    marks: dict = field(default_factory=lambda: {"start": None, "end": None})
    state: TrialState = field(default_factory=TrialState)
    recorded: str | None = None         # ISO date the take was recorded (None: the first video's file date)
    ratios: list[float] | None = None   # camera-c frames per camera-1 frame (None: all 1, one-to-one)

    def __post_init__(self):
        self.ratios = normal_ratios(self.ratios)

    def to_dict(self) -> dict:
        d = asdict(self)
        if d.get("ratios") is None:
            del d["ratios"]                 # one-to-one: manifests stay as they were
        return d

    @classmethod
    def from_dict(cls, d: dict, where: str = "trial") -> "TrialEntry":
        if not isinstance(d, dict) or "id" not in d:
            raise ProjectError(f"{where}: a trial entry needs an 'id'")
        try:
            parts = str(d["id"]).split("/")
            vids = [VideoRef(str(v["path"]), v.get("size"), v.get("frames")) if isinstance(v, dict)
                    else VideoRef(str(v)) for v in d.get("videos", [])]
            marks = dict(d.get("marks") or {})
            return cls(
                id=str(d["id"]), subject=str(d.get("subject", parts[0])),
                task=str(d.get("task", parts[1] if len(parts) > 1 else "")),
                trial=str(d.get("trial", parts[2] if len(parts) > 2 else "")),
                videos=vids, calibrations=[str(c) for c in d.get("calibrations", [])],
                seeds=d.get("seeds"), results=d.get("results"),
                offsets=[int(o) for o in d.get("offsets", [0] * max(2, len(vids)))],
                every=int(d.get("every", 1) or 1), m_ratio=float(d.get("m_ratio", 1.0 / 3.0)),
                ruler_mm=None if d.get("ruler_mm") is None else float(d["ruler_mm"]),
                detect_settings=d.get("detect_settings"), standard=d.get("standard"),
                sync_frame=None if d.get("sync_frame") is None else int(d["sync_frame"]),
                marks={"start": marks.get("start"), "end": marks.get("end")},
                state=TrialState(**{k: bool((d.get("state") or {}).get(k, False)) for k in STATE_KEYS}),
                recorded=None if d.get("recorded") in (None, "") else str(d["recorded"]),
                ratios=d.get("ratios"),
            )
        except (KeyError, TypeError, ValueError) as err:
            raise ProjectError(f"{where} '{d.get('id')}': malformed entry ({type(err).__name__}: {err})") from None


def normal_ratios(ratios) -> list[float] | None:
    """Pairing ratios as floats, None when absent or all 1 (ValueError when not positive numbers)."""
    if ratios is None:
        return None
    vals = [float(r) for r in ratios]
    if not all(r > 0 for r in vals):
        raise ValueError(f"pairing ratios {vals} must be positive")
    return None if all(r == 1.0 for r in vals) else vals


#: relink(trial_id, camera_index (0-based), expected_path) -> new Path, or None to leave it missing
RelinkHook = Callable[[str, int, Path], "Path | None"]


@dataclass
class VideoProblem:
    trial_id: str
    camera: int
    path: Path
    reason: str           # "missing" | "size" | "frames"
    detail: str = ""

    def __str__(self) -> str:
        return f"{self.trial_id} camera {self.camera + 1}: {self.path}: {self.detail or self.reason}"


# --------------------------------------------------------------------------- the project
@dataclass
class Project:
    name: str = "untitled"
    root: Path | None = None                        # the folder; None until saved
    trials: list[TrialEntry] = field(default_factory=list)
    settings: dict = field(default_factory=dict)
    source: str | None = None                       # where the trials were imported from (study.json ...)

    # -- structure ------------------------------------------------------------
    @property
    def manifest_path(self) -> Path | None:
        return None if self.root is None else self.root / MANIFEST

    def trial(self, trial_id: str) -> TrialEntry:
        for t in self.trials:
            if t.id == trial_id:
                return t
        raise ProjectError(f"no trial '{trial_id}' in project '{self.name}'")

    def tree(self) -> dict[str, dict[str, list[TrialEntry]]]:
        """subject → task → trials, in the order the trials are listed."""
        out: dict[str, dict[str, list[TrialEntry]]] = {}
        for t in self.trials:
            out.setdefault(t.subject, {}).setdefault(t.task, []).append(t)
        return out

    def path(self, rel: str | None) -> Path | None:
        """A stored path resolved against the project folder."""
        if rel is None:
            return None
        p = Path(rel)
        return p if p.is_absolute() or self.root is None else self.root / p

    def store_path(self, p) -> str:
        """A path as stored: relative to the folder when inside it, else absolute."""
        p = Path(p).absolute()
        if self.root is not None:
            try:
                return p.relative_to(Path(self.root).absolute()).as_posix()
            except ValueError:
                pass
        return str(p)

    def add_trial(self, entry: TrialEntry) -> None:
        if any(t.id == entry.id for t in self.trials):
            raise ProjectError(f"trial '{entry.id}' is already in the project")
        self.trials.append(entry)

    # -- state ------------------------------------------------------------------
    def refresh_state(self, entry: TrialEntry) -> TrialState:
        """Recompute a trial's state from the files present."""
        res = self.path(entry.results)
        cals = [self.path(c) for c in entry.calibrations]
        entry.state = TrialState(
            calibrated=bool(cals) and all(c.is_file() for c in cals),
            synced=len(entry.offsets) == max(2, len(entry.videos)),
            tracked=res is not None and any(res.glob("camera*_tracks.csv")),
            reconstructed=res is not None and (res / "points3d.csv").is_file() and (res / "angles.csv").is_file(),
        )
        return entry.state

    def recorded_date(self, entry: TrialEntry) -> str | None:
        """The date a trial was recorded (ISO ``YYYY-MM-DD``): the entry's ``recorded``, else the
        local date of its first video file's modification time, else None."""
        if entry.recorded:
            return entry.recorded
        for v in entry.videos:
            p = v.resolve(self.root)
            try:
                return _dt.date.fromtimestamp(p.stat().st_mtime).isoformat()
            except OSError:
                continue
        return None

    # -- videos -----------------------------------------------------------------
    def check_videos(self, relink: RelinkHook | None = None, trials=None) -> tuple[list[VideoProblem], bool]:
        """Check every video exists with its recorded size; returns (problems, changed).

        A missing video is offered to ``relink``; the folder change of an
        accepted relink is tried first for the videos missing after it (a
        moved raw folder is relinked once).  ``changed``: entries were updated.
        """
        problems, changed, moves = [], False, []
        for t in (self.trials if trials is None else trials):
            for c, ref in enumerate(t.videos):
                p = ref.resolve(self.root)
                if not p.exists():
                    new = next((q for q in (_apply_move(p, m) for m in moves) if q is not None and q.exists()), None)
                    if new is None and relink is not None:
                        got = relink(t.id, c, p)
                        new = Path(got) if got else None
                        if new is not None and new.exists():
                            moves.append(_move_of(p, new))
                        else:
                            new = None
                    if new is None:
                        problems.append(VideoProblem(t.id, c, p, "missing", "video not found"))
                        continue
                    size = new.stat().st_size
                    if ref.size is not None and size != ref.size:
                        problems.append(VideoProblem(t.id, c, new, "size",
                                                     f"relinked video has {size} bytes, the project recorded "
                                                     f"{ref.size}: is it the same recording?"))
                    t.videos[c] = VideoRef(self.store_path(new), size, ref.frames)
                    changed = True
                    continue
                size = p.stat().st_size
                if ref.size is None:
                    ref.size, changed = size, True
                elif size != ref.size:
                    problems.append(VideoProblem(t.id, c, p, "size", f"video changed since the project was saved "
                                                 f"({ref.size} → {size} bytes)"))
        return problems, changed

    def check_frames(self, entry: TrialEntry, camera: int, n_frames: int) -> tuple[VideoProblem | None, bool]:
        """Compare an opened video's frame count with the recorded one;
        returns (problem or None, changed: the count was recorded now)."""
        ref = entry.videos[camera]
        if ref.frames is None:
            ref.frames = int(n_frames)
            return None, True
        if int(ref.frames) != int(n_frames):
            return VideoProblem(entry.id, camera, ref.resolve(self.root), "frames",
                                f"the video has {n_frames} frames, the project recorded {ref.frames}"), False
        return None, False

    # -- files ------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {"schema_version": SCHEMA_VERSION, "kind": KIND, "name": self.name,
                "source": self.source, "settings": self.settings,
                "trials": [t.to_dict() for t in self.trials]}

    @classmethod
    def from_dict(cls, d: dict, root: Path | None = None, where: str = MANIFEST) -> "Project":
        check_schema(d, where)
        trials = d.get("trials")
        if not isinstance(trials, list):
            raise ProjectError(f"{where}: no 'trials' list")
        p = cls(name=str(d.get("name") or (root.name if root else "untitled")), root=root,
                settings=dict(d.get("settings") or {}), source=d.get("source"))
        for k, e in enumerate(trials, start=1):
            p.add_trial(TrialEntry.from_dict(e, f"{where}: trial {k}"))
        return p

    def save(self, folder=None) -> Path:
        """Write the manifest (atomically, with a backup); ``folder`` = Save As."""
        new_root = Path(folder).absolute() if folder is not None else self.root
        if new_root is None:
            raise ProjectError("the project has no folder yet: choose one (Save As)")
        if self.root is not None and Path(new_root) != Path(self.root).absolute():
            self._rebase(Path(new_root))
        self.root = Path(new_root)
        self.root.mkdir(parents=True, exist_ok=True)
        path = self.root / MANIFEST
        if path.exists():
            _refuse_newer(path)
            _rotate_backups(path)
        d = self.to_dict()
        d["software"] = f"armcap {__version__}"
        d["saved"] = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        atomic_write_text(path, json.dumps(d, indent=1) + "\n")
        return path

    def _rebase(self, new_root: Path) -> None:
        """Stored relative paths made relative to ``new_root`` (Save As)."""
        old = self

        def move(rel):
            if rel is None:
                return None
            p = old.path(rel).absolute()
            try:
                return Path(os.path.relpath(p, new_root)).as_posix()
            except ValueError:         # another drive
                return str(p)
        for t in self.trials:
            for v in t.videos:
                v.path = move(v.path)
            t.calibrations = [move(c) for c in t.calibrations]
            t.seeds, t.results = move(t.seeds), move(t.results)

    @classmethod
    def load(cls, folder) -> "Project":
        """Read ``folder/armcap_project.json`` (or that file itself)."""
        p = Path(folder)
        path = p if p.suffix == ".json" else p / MANIFEST
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ProjectError(f"{path}: no project manifest here") from None
        except OSError as err:
            raise ProjectError(f"{path}: cannot read the project manifest ({err.strerror})") from None
        d = parse_manifest(text, path)
        return cls.from_dict(d, root=path.parent.absolute(), where=str(path))


# --------------------------------------------------------------------------- import
STUDY_FILE = "study.json"
TRIAL_FILE = "trial.json"


def _read_json(path: Path, what: str) -> dict:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ProjectError(f"{path}: cannot read the {what} ({err.strerror})") from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as err:
        raise ProjectError(f"{path}: the {what} is damaged (truncated?): {err.msg} at line {err.lineno}") from None
    if not isinstance(d, dict):
        raise ProjectError(f"{path}: not an armcap {what}")
    if int(d.get("schema_version", 1) or 1) > 1:
        raise NewerSchemaError(f"{path}: written by a newer armcap (schema {d.get('schema_version')})")
    return d


def _raw_takes(root: Path, raw: Path | None = None) -> dict[str, tuple[Path, dict]]:
    """Raw takes by id: (the take's folder, its take.json facts), from raw/demo.json or take.json files."""
    out: dict[str, tuple[Path, dict]] = {}
    raw = raw if raw is not None and raw.is_dir() else root / "raw"
    man = raw / "demo.json"
    if man.is_file():
        try:
            d = json.loads(man.read_text(encoding="utf-8"))
            for e in d.get("takes", []):
                out[str(e["id"])] = (raw / e.get("path", e["id"]), {**e, "_relative_to": str(raw)})
        except (OSError, ValueError, KeyError, TypeError):
            pass
    if raw.is_dir():
        for tj in raw.glob("*/*/*/take.json"):
            tid = "/".join(tj.parent.relative_to(raw).parts)
            if tid not in out:
                try:
                    out[tid] = (tj.parent, {**json.loads(tj.read_text(encoding="utf-8")),
                                            "_relative_to": str(tj.parent)})
                except (OSError, ValueError):
                    pass
    return out


def entry_from_trial_folder(project: Project, folder: Path, tid: str | None = None, videos=(),
                            take: tuple[Path, dict] | None = None, standard=None, seeds=None) -> TrialEntry:
    """A trial entry from a processed trial folder (trial.json) and, when known,
    its raw take (seeds, offsets); paths made relative to the project."""
    folder = Path(folder)
    meta = _read_json(folder / TRIAL_FILE, "trial file") if (folder / TRIAL_FILE).is_file() else {}
    try:
        ratios = normal_ratios(meta.get("ratios"))
    except (TypeError, ValueError) as err:
        raise ProjectError(f"{folder}: trial.json 'ratios' {meta.get('ratios')!r}: {err}") from None
    tk = take[1] if take else {}
    subj = str(meta.get("subject") or tk.get("subject") or "")
    task = str(meta.get("task") or tk.get("task") or "")
    trial = str(meta.get("trial") or tk.get("trial") or "")
    tid = tid or f"{subj}/{task}/{trial}"
    base = project.root or folder

    def find(rel, *anchors):
        if not rel:
            return None
        p = Path(rel)
        if p.is_absolute():
            return p
        for a in anchors:
            if a is not None and (Path(a) / p).exists():
                return Path(a) / p
        return Path(anchors[0]) / p if anchors and anchors[0] is not None else p
    raw_anchor = Path(tk["_relative_to"]) if tk.get("_relative_to") else None
    vids = list(videos) or list(meta.get("videos") or []) or [str(v) for v in tk.get("videos", [])]
    vpaths = [find(v, base, raw_anchor, folder) for v in vids]
    cals = [find(c, folder) for c in (meta.get("calibrations") or [])]
    if not cals:
        for k in range(1, len(vpaths) + 1):
            for cand in (base / "calibration" / f"camera{k}.json", base / "raw" / "calibration" / f"camera{k}.json"):
                if cand.is_file():
                    cals.append(cand)
                    break
    if seeds is not None:
        seeds = find(seeds, base)
    elif tk.get("seeds"):
        seeds = find(tk.get("seeds"), raw_anchor, base)
    offsets = meta.get("offsets")
    if offsets is None and "offset" in tk:
        offsets = [0, int(tk["offset"])]
    if offsets is None and isinstance(tk.get("offsets"), list):
        offsets = tk["offsets"]
    entry = TrialEntry(
        id=tid, subject=subj or tid.split("/")[0], task=task, trial=trial,
        videos=[VideoRef(project.store_path(p), p.stat().st_size if p.exists() else None) for p in vpaths],
        calibrations=[project.store_path(c) for c in cals],
        seeds=project.store_path(seeds) if seeds is not None else None,
        results=project.store_path(folder) if (folder / TRIAL_FILE).is_file() else None,
        offsets=[int(o) for o in (offsets or [0] * max(2, len(vpaths)))],
        every=int(meta.get("every") or tk.get("every") or 1),
        m_ratio=float(meta.get("m_ratio") or tk.get("m_ratio") or 1.0 / 3.0),
        ruler_mm=meta.get("ruler_mm") or tk.get("ruler_mm"),
        detect_settings=meta.get("detect_settings"),
        standard=standard if standard is not None else tk.get("standard"),
        sync_frame=_sync_frame(tk, meta),
        marks={"start": meta.get("start_frame", tk.get("start_frame")),
               "end": meta.get("end_frame", tk.get("end_frame"))},
        recorded=meta.get("recorded") or tk.get("recorded") or None,
        ratios=ratios,
    )
    project.refresh_state(entry)
    return entry


def _sync_frame(take: dict, meta: dict) -> int | None:
    """The sync event's camera-1 frame: the raw take's event, else the first processed frame
    (processing starts at the seeds, given at the sync frame)."""
    ev = (take.get("events") or {}).get("sync")
    if ev is not None:
        return int(ev)
    frames = meta.get("frames")
    return int(frames[0]) if isinstance(frames, list) and frames else None


def project_from_study(folder) -> Project:
    """A project over a study folder (study.json, results/, raw/); not saved yet."""
    root = Path(folder).absolute()
    sj = root / STUDY_FILE
    d = _read_json(sj, "study file")
    if d.get("kind") not in (None, "armcap.study"):
        raise ProjectError(f"{sj}: not an armcap study (kind '{d.get('kind')}')")
    entries = d.get("trials")
    if not isinstance(entries, list):
        raise ProjectError(f"{sj}: no 'trials' list")
    project = Project(name=str(d.get("name") or root.name), root=root, source=STUDY_FILE)
    takes = _raw_takes(root, project.path(d["raw"]) if d.get("raw") else None)
    for k, e in enumerate(entries, start=1):
        if not isinstance(e, dict) or "path" not in e:
            raise ProjectError(f"{sj}: trial entry {k} has no 'path'")
        tf = project.path(e["path"])
        tid = str(e.get("id") or f"{e.get('subject')}/{e.get('task')}/{e.get('trial')}")
        project.add_trial(entry_from_trial_folder(project, tf, tid, e.get("video_paths") or (),
                                                  takes.get(tid), e.get("standard"), e.get("seeds")))
    return project


def open_project(folder) -> Project:
    """A project folder (or its manifest), a study folder or a processed trial folder."""
    p = Path(folder)
    if p.is_file():
        p = p.parent if p.name in (MANIFEST, STUDY_FILE, TRIAL_FILE) else p
    if not p.exists():
        raise ProjectError(f"{p}: no such folder")
    if (p / MANIFEST).exists():
        return Project.load(p)
    if (p / STUDY_FILE).exists():
        return project_from_study(p)
    if (p / TRIAL_FILE).exists():
        project = Project(name=p.name, root=p.absolute(), source=TRIAL_FILE)
        project.add_trial(entry_from_trial_folder(project, p.absolute()))
        return project
    raise ProjectError(f"{p}: neither a project ({MANIFEST}), a study ({STUDY_FILE}) nor a processed trial "
                       f"({TRIAL_FILE})")


def parse_manifest(text: str, path) -> dict:
    try:
        d = json.loads(text)
    except json.JSONDecodeError as err:
        hint = " (the file ends early: truncated?)" if err.pos >= len(text.rstrip()) else ""
        backup = Path(path).with_name(Path(path).name + ".bak1")
        extra = f"; the previous version is kept in {backup.name}" if backup.exists() else ""
        raise ProjectError(f"{path}: the project manifest is damaged{hint}: {err.msg} at line {err.lineno} "
                           f"column {err.colno}. It was left unchanged{extra}.") from None
    if not isinstance(d, dict):
        raise ProjectError(f"{path}: not an armcap project manifest (expected a JSON object)")
    return d


def check_schema(d: dict, where) -> None:
    if d.get("kind") not in (None, KIND):
        raise ProjectError(f"{where}: not an armcap project (kind '{d.get('kind')}')")
    try:
        version = int(d.get("schema_version", 0))
    except (TypeError, ValueError):
        raise ProjectError(f"{where}: schema_version '{d.get('schema_version')}' is not a whole number") from None
    if version > SCHEMA_VERSION:
        raise NewerSchemaError(f"{where}: written by a newer armcap (project schema {version}; this one reads up "
                               f"to {SCHEMA_VERSION}). Open it with that version; it was not changed.")


def _refuse_newer(path: Path) -> None:
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return  # a damaged manifest: it is backed up before being replaced
    if isinstance(d, dict):
        try:
            v = int(d.get("schema_version", 0))
        except (TypeError, ValueError):
            v = 0
        if v > SCHEMA_VERSION:
            raise NewerSchemaError(f"{path}: holds a project of a newer armcap (schema {v}); not overwritten. "
                                   "Save to another folder.")


def _rotate_backups(path: Path) -> None:
    for k in range(N_BACKUPS - 1, 0, -1):
        src = path.with_name(f"{path.name}.bak{k}")
        if src.exists():
            os.replace(src, path.with_name(f"{path.name}.bak{k + 1}"))
    shutil.copy2(path, path.with_name(f"{path.name}.bak1"))


def _move_of(old: Path, new: Path) -> tuple[Path, Path]:
    """The folder change of a relink: the longest common tail of the two
    paths removed (``/a/raw/S01/x.avi`` → ``/b/raw/S01/x.avi`` gives ``/a`` → ``/b``)."""
    o, n = Path(old).absolute().parts, Path(new).absolute().parts
    k = 0
    while k < min(len(o), len(n)) - 1 and o[-1 - k] == n[-1 - k]:
        k += 1
    k = max(k, 1)
    return Path(*o[:-k]), Path(*n[:-k])


def _apply_move(p: Path, move) -> Path | None:
    old, new = move
    try:
        return new / p.relative_to(old)
    except ValueError:
        return None
