"""The project: the workbench's model of a study (subjects → tasks → trials, with its
recording sessions and their calibrations), read from and written to the study's one record,
``<folder>/study.json`` (:mod:`app.core.formats.study_file`, docs/FORMATS.md), which
``armcap study``, ``report``, ``export`` and the demo read and write too::

    {"schema_version": 3, "kind": "armcap.study", "name": ..., "software": ..., "saved": ...,
     "tasks": ["standard", "drinking", "fork", "spoon"], "subjects": ["S01", ...],
     "control_points": "control_points.csv" | null, "checks": [ids of the checks],
     "sessions": {"day1": {"name": "day1", "date": "2024-05-02" | null,
                           "calibrations": ["calibration/day1/camera1.json", null],
                           "image_sizes": [[640, 480], null], "calibration_frames": [null, 12],
                           "sources": ["raw/day1/calib1.png", "raw/day1/calib2.avi"]}},
     "trials": [{"id": "S01/drinking/1", "subject", "task", "trial",
                 "videos": [{"path": "raw/S01/drinking/1/camera1.avi", "size": 123456, "frames": 120,
                             "hash": "3fa2..."}, ...],
                 "calibrations": ["results/S01/drinking/1/calibration1.json", ...],
                 "session": "day1" | null, "check": false,
                 "seeds": "raw/S01/drinking/1/seeds.csv" | null,
                 "results": "results/S01/drinking/1" | null,
                 "offsets": [0, 3], "offset_mode": "auto" | "manual",
                 "every": 1, "m_ratio": 0.333, "ruler_mm": 110.0 | null,
                 ("ratios": [1.0, 2.0], only for cameras at different frame rates),
                 "detect_settings": [{...}, {...}] | null, "standard": "S01/standard/1" | null,
                 "sync_frame": 18 | null, "start_frame": 18 | null, "end_frame": 108 | null,
                 "marks": {"start": 27 | null, "end": 108 | null},
                 "recorded": "2024-05-02" | null,
                 "state": {"calibrated": true, "synced": true, "tracked": true, "reconstructed": true}}]}

A trial's calibration is its session's (per camera) when the session has one, else the
trial's own ``calibrations`` (:meth:`Project.calibration_paths`).  ``offset_mode``
``auto``: the camera offset is found from the videos each time the trial is processed
(``offsets`` then holds the last one found); ``manual``: the operator's ``offsets`` are used.
``check``: a take that checks the tracker (the demo's occlusion take), left out of the
task tables and shown apart.  Top-level keys this model does not know are kept as they are.

Paths are relative to the folder (POSIX separators) when the file lies
inside it, absolute otherwise; "Save As" to another folder re-bases them.
Videos are referenced, never copied.  Each video's size (bytes), a fast content hash
(:func:`app.core.formats.study_file.video_fingerprint`) and frame count are recorded;
:meth:`Project.check_videos` compares them on open and asks a relink hook for a video that moved.

Saving never loses work: the record is written atomically under the study's lock, the previous
one kept as ``study.json.bak1`` (… ``.bak3``), a record written by a newer armcap is refused and
never overwritten, and a failed or partial load gives no project object to save over.  A model
read from the record saves only its own changes (:meth:`Project.changes`, measured against the
record as it was read or last written) into the record as it is then, so that a trial added, a
session calibrated or a trial processed by another command meanwhile is kept
(:mod:`app.core.formats.study_merge`; a value changed both ways: this model's).  The old
``armcap_project.json`` (schemas 1-2) loads as it is; :func:`app.workbench.project_import.open_project`
migrates a folder holding one.  No Qt here: the model is usable headless.
"""
from __future__ import annotations

import datetime as _dt
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable

from app.core.formats import study_file as sf
from app.core.formats import study_merge as sm
from app.core.formats.trial_folder import trial_processed
from app.workbench.project_errors import NewerSchemaError, ProjectError
from app.workbench.project_record import RecordMixin

TRIAL_FILE = "trial.json"

DEFAULT_TASKS = ("standard", "drinking", "fork", "spoon")
OFFSET_MODES = ("auto", "manual")
STATE_KEYS = ("calibrated", "synced", "tracked", "reconstructed")
#: Top-level keys of the record this model reads and writes itself (others are kept as they are).
_OWN_KEYS = {"schema_version", "kind", "name", "source", "settings", "tasks", "subjects", "control_points",
             "sessions", "trials", "checks", "software", "saved"}


# --------------------------------------------------------------------------- entries
@dataclass
class VideoRef:
    """One camera's video: ``path`` as stored (relative to the project folder
    or absolute), ``size`` in bytes, a fast content ``hash`` and ``frames`` (count) when known."""
    path: str
    size: int | None = None
    frames: int | None = None
    hash: str | None = None

    def resolve(self, root: Path | None) -> Path:
        p = Path(self.path)
        return p if p.is_absolute() or root is None else Path(root) / p

    def change(self, root: Path | None) -> str | None:
        """None when the file is the recording this reference was made of (size and content hash,
        where known), else what changed (one line)."""
        return sf.video_change(self.resolve(root), self.size, self.hash)


def video_ref(project: "Project", path, frames: int | None = None) -> VideoRef:
    """A reference to the video at ``path`` (as the project stores it) with its size and content hash."""
    p = Path(path)
    fp = sf.video_fingerprint(p) if p.is_file() else {"size": None, "hash": None}
    return VideoRef(project.store_path(p), fp["size"], frames, fp["hash"])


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
    session: str | None = None          # the recording session (its calibrations), None: the trial's own
    check: bool = False                 # a check of the tracker, not a task: left out of the task tables
    offset_mode: str | None = "auto"    # "auto": found from the videos when processed; "manual": ``offsets``
    start_frame: int | None = None      # first camera-1 frame to output (None: the sync frame)
    end_frame: int | None = None        # last camera-1 frame to process (None: to the end of the videos)

    def __post_init__(self):
        self.ratios = normal_ratios(self.ratios)
        if self.offset_mode is not None and self.offset_mode not in OFFSET_MODES:
            raise ValueError(f"offset_mode '{self.offset_mode}' is not one of {', '.join(OFFSET_MODES)}")

    @property
    def is_standard(self) -> bool:
        """A standard-position take (its angles give the subject's initial deviation)."""
        return self.task == "standard"

    def to_dict(self) -> dict:
        d = asdict(self)
        if d.get("ratios") is None:
            del d["ratios"]                 # one-to-one: records stay as they were
        return d

    @classmethod
    def from_dict(cls, d: dict, where: str = "trial") -> "TrialEntry":
        if not isinstance(d, dict) or "id" not in d:
            raise ProjectError(f"{where}: a trial entry needs an 'id'")
        try:
            parts = str(d["id"]).split("/")
            vids = [VideoRef(str(v["path"]), v.get("size"), v.get("frames"), v.get("hash")) if isinstance(v, dict)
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
                session=None if d.get("session") in (None, "") else str(d["session"]),
                check=bool(d.get("check", False)),
                offset_mode=d.get("offset_mode"),          # None (schema 1): settled by Project.from_dict
                start_frame=_int_or_none(d.get("start_frame")), end_frame=_int_or_none(d.get("end_frame")),
            )
        except (KeyError, TypeError, ValueError) as err:
            raise ProjectError(f"{where} '{d.get('id')}': malformed entry ({type(err).__name__}: {err})") from None


def _int_or_none(v) -> int | None:
    return None if v is None or v == "" else int(v)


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


@dataclass
class Session:
    """A recording session (a day, a set-up): per camera its calibration (stored path or None),
    the calibration image's size ``[width, height]`` px, the frame of a calibration video used
    (None for an image) and the image or video it was made from (stored path)."""
    name: str
    date: str | None = None                          # ISO YYYY-MM-DD
    calibrations: list[str | None] = field(default_factory=list)
    image_sizes: list[list[int] | None] = field(default_factory=list)
    calibration_frames: list[int | None] = field(default_factory=list)
    sources: list[str | None] = field(default_factory=list)

    def camera_slot(self, camera: int) -> None:
        """Make the per-camera lists long enough for 0-based ``camera``."""
        for lst in (self.calibrations, self.image_sizes, self.calibration_frames, self.sources):
            lst.extend([None] * (camera + 1 - len(lst)))

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict, where: str = "session") -> "Session":
        if not isinstance(d, dict) or not d.get("name"):
            raise ProjectError(f"{where}: a session needs a 'name'")
        try:
            return cls(name=str(d["name"]), date=None if d.get("date") in (None, "") else str(d["date"]),
                       calibrations=[None if c is None else str(c) for c in d.get("calibrations") or []],
                       image_sizes=[None if s is None else [int(s[0]), int(s[1])] for s in d.get("image_sizes") or []],
                       calibration_frames=[_int_or_none(f) for f in d.get("calibration_frames") or []],
                       sources=[None if s is None else str(s) for s in d.get("sources") or []])
        except (TypeError, ValueError, IndexError) as err:
            raise ProjectError(f"{where} '{d.get('name')}': malformed ({type(err).__name__}: {err})") from None


# --------------------------------------------------------------------------- the project
@dataclass
class Project(RecordMixin):
    name: str = "untitled"
    root: Path | None = None                        # the folder; None until saved
    trials: list[TrialEntry] = field(default_factory=list)
    settings: dict = field(default_factory=dict)
    source: str | None = None                       # where the trials were imported from (study.json ...)
    tasks: list[str] = field(default_factory=lambda: list(DEFAULT_TASKS))    # editable; checks are not tasks
    subjects: list[str] = field(default_factory=list)
    sessions: dict[str, Session] = field(default_factory=dict)
    control_points: str | None = None               # the study's control points CSV (stored path)
    extra: dict = field(default_factory=dict)       # the record's top-level keys this model does not know
    #: the record as this model last read or wrote it: the base its own changes are measured against
    loaded: dict | None = field(default=None, repr=False, compare=False)
    #: what the last save kept from changes made elsewhere, and the values it wrote over (None: a whole write)
    last_merge: sm.Merge | None = field(default=None, repr=False, compare=False)

    # -- structure ------------------------------------------------------------
    @property
    def manifest_path(self) -> Path | None:
        return None if self.root is None else self.root / sf.STUDY_FILE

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
        """Append a trial; its subject joins ``subjects`` and its task ``tasks`` (unless a check)."""
        if any(t.id == entry.id for t in self.trials):
            raise ProjectError(f"trial '{entry.id}' is already in the project")
        self.trials.append(entry)
        if entry.subject and entry.subject not in self.subjects:
            self.subjects.append(entry.subject)
        if entry.task and not entry.check and entry.task not in self.tasks:
            self.tasks.append(entry.task)

    def task_trials(self) -> list[TrialEntry]:
        """The trials that count in the task tables (not checks)."""
        return [t for t in self.trials if not t.check]

    def check_trials(self) -> list[TrialEntry]:
        """The checks of the tracker, shown apart."""
        return [t for t in self.trials if t.check]

    def standard_of(self, entry: TrialEntry) -> TrialEntry | None:
        """The standard-position trial whose initial deviation ``entry`` uses (None: none known)."""
        if entry.is_standard or not entry.standard:
            return None
        return next((t for t in self.trials if t.id == entry.standard), None)

    def calibration_paths(self, entry: TrialEntry) -> list[str | None]:
        """Per camera of the trial (stored paths): its session's calibration when the session has
        one for that camera, else the trial's own; None: no calibration."""
        n = max(len(entry.videos), len(entry.calibrations))
        ses = self.sessions.get(entry.session) if entry.session else None
        out: list[str | None] = []
        for c in range(n):
            s = ses.calibrations[c] if ses is not None and c < len(ses.calibrations) else None
            out.append(s if s is not None else (entry.calibrations[c] if c < len(entry.calibrations) else None))
        return out

    # -- state ------------------------------------------------------------------
    def refresh_state(self, entry: TrialEntry) -> TrialState:
        """Recompute a trial's state from the files present."""
        res = self.path(entry.results)
        cals = [self.path(c) for c in self.calibration_paths(entry)]
        entry.state = TrialState(
            calibrated=bool(cals) and all(c is not None and c.is_file() for c in cals),
            synced=len(entry.offsets) == max(2, len(entry.videos)),
            tracked=res is not None and any(res.glob("camera*_tracks.csv")),
            reconstructed=self.processed(entry),
        )
        return entry.state

    def processed(self, entry: TrialEntry) -> bool:
        """Whether the trial's results are there (:func:`app.core.formats.trial_folder.trial_processed`,
        from the files, never the saved state): the one answer for status, ``--missing`` and the window."""
        return entry.results is not None and trial_processed(self.path(entry.results))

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
                    why = sf.video_change(new, ref.size, ref.hash)
                    if why is not None:
                        problems.append(VideoProblem(t.id, c, new, "size", f"relinked video: {why}"))
                    fp = sf.video_fingerprint(new)
                    t.videos[c] = VideoRef(self.store_path(new), fp["size"], ref.frames, fp["hash"])
                    changed = True
                    continue
                why = ref.change(self.root)
                if why is not None:
                    problems.append(VideoProblem(t.id, c, p, "size", why))
                elif ref.size is None or ref.hash is None:
                    fp = sf.video_fingerprint(p)          # recorded now (a record of before hashes)
                    ref.size, ref.hash, changed = fp["size"], fp["hash"], True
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
        return {**self.extra, "schema_version": sf.SCHEMA_VERSION, "kind": sf.KIND, "name": self.name,
                "source": self.source, "settings": self.settings,
                "tasks": list(self.tasks), "subjects": list(self.subjects),
                "control_points": self.control_points,
                "sessions": {k: s.to_dict() for k, s in self.sessions.items()},
                "checks": [t.id for t in self.check_trials()],
                "trials": [t.to_dict() for t in self.trials]}

    @classmethod
    def from_dict(cls, d: dict, root: Path | None = None, where: str = sf.STUDY_FILE) -> "Project":
        """A project from the study record (schema 3) or an old project manifest (schemas 1-2,
        the same fields); a schema-1 study list (the demo's) is read by
        :func:`app.workbench.project_import.project_from_study`."""
        check_schema(d, where)
        trials = d.get("trials")
        if not isinstance(trials, list):
            raise ProjectError(f"{where}: no 'trials' list")
        tasks = d.get("tasks")
        p = cls(name=str(d.get("name") or (root.name if root else "untitled")), root=root,
                settings=dict(d.get("settings") or {}), source=d.get("source"),
                tasks=[str(t) for t in tasks] if isinstance(tasks, list) else list(DEFAULT_TASKS),
                subjects=[str(s) for s in d.get("subjects") or []],
                control_points=d.get("control_points"),
                extra={k: v for k, v in d.items() if k not in _OWN_KEYS})
        sessions = d.get("sessions") or {}
        if not isinstance(sessions, dict):
            raise ProjectError(f"{where}: 'sessions' is not an object of named sessions")
        for k, s in sessions.items():
            p.sessions[str(k)] = Session.from_dict(s, f"{where}: session '{k}'")
        for k, e in enumerate(trials, start=1):
            entry = TrialEntry.from_dict(e, f"{where}: trial {k}")
            if entry.offset_mode is None:
                entry.offset_mode = p._old_offset_mode(entry)
            p.add_trial(entry)
        return p

    def _old_offset_mode(self, entry: TrialEntry) -> str:
        """A schema-1 entry's offset mode: what its results' sync.json says, else ``manual`` when
        the offsets were set (non-zero), else ``auto``."""
        res = self.path(entry.results)
        if res is not None and (res / "sync.json").is_file():
            try:
                m = json.loads((res / "sync.json").read_text(encoding="utf-8")).get("method")
                if m in OFFSET_MODES:
                    return m
            except (OSError, ValueError, AttributeError):
                pass
        return "manual" if any(int(o) for o in entry.offsets[1:]) else "auto"

def check_schema(d: dict, where) -> None:
    """Refuse (one line) a record that is not a study this model reads."""
    if d.get("kind") not in (None, sf.KIND, sf.OLD_PROJECT_KIND):
        raise ProjectError(f"{where}: not an armcap study (kind '{d.get('kind')}')")
    try:
        version = int(d.get("schema_version", 0))
    except (TypeError, ValueError):
        raise ProjectError(f"{where}: schema_version '{d.get('schema_version')}' is not a whole number") from None
    if version > sf.SCHEMA_VERSION:
        raise NewerSchemaError(f"{where}: written by a newer armcap (study schema {version}; this one reads up "
                               f"to {sf.SCHEMA_VERSION}). Open it with that version; it was not changed.")
    if d.get("kind") == sf.KIND and version < sf.SCHEMA_VERSION:
        raise ProjectError(f"{where}: a study list of an older armcap (schema {version}): open its folder "
                           "(it is migrated to this armcap's study record)")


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
