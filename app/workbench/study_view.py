"""What the study browser and the new-study tools show, Qt-free.

* :func:`pair_videos` - which dropped file is which camera's video: files
  named for their camera (``*cam1*`` / ``*cam2*``, ``camera_2``, ``c1``,
  ``left`` / ``right``, ``A`` / ``B``) are put in camera order; two files
  that do not say are returned with ``sure=False`` (the window asks).
* :func:`trial_view` - one trial's line in the browser: its session, per
  camera the calibration it uses (with its date and image size), what it
  lacks (:func:`app.workbench.study_ops.trial_status`) and the warnings
  (:func:`app.workbench.study_ops.trial_calibrations`).

The study operations themselves are :mod:`app.workbench.study_ops` (the
same ones the ``armcap study`` commands run).
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

VIDEO_SUFFIXES = (".avi", ".mp4", ".mov", ".mkv", ".m4v", ".mpg", ".mpeg", ".wmv", ".mts")

#: camera tags in file names: (pattern, camera index 0-based); the first pattern that tells the
#: files apart wins.  Digits are matched only after a camera word, so "trial1_cam2.avi" is camera 2.
_TAGS = (
    re.compile(r"(?:cam(?:era)?|view|ch)[ _\-.]?0*([1-9])(?!\d)", re.I),
    re.compile(r"(?:^|[ _\-.])c0*([1-9])(?:$|[ _\-.])", re.I),
)
_SIDES = (("left", "right"), ("l", "r"), ("a", "b"))


def is_video(path) -> bool:
    return Path(path).suffix.lower() in VIDEO_SUFFIXES


def partner_name(name: str, camera: int) -> str | None:
    """The file name camera ``camera`` (0-based) would have beside ``name``, by its camera tag
    (``trial3_cam1.mp4`` → ``trial3_cam2.mp4``; ``camera1``, ``view1``, ``c1``); None without a tag."""
    path = Path(name)
    for pat in _TAGS:
        m = pat.search(path.stem)
        if m:
            stem = path.stem[:m.start(1)] + str(camera + 1) + path.stem[m.end(1):]
            return stem + path.suffix
    return None


def guesses_near(folder, camera: int) -> Path | None:
    """A CSV of approximate control-point positions in ``folder`` for ``camera`` (0-based): "guess" in
    its name and the camera's tag (``guess_camera2.csv``, ``cam2_guess.csv``, ``guesses-c2.csv``)."""
    try:
        files = sorted(q for q in Path(folder).iterdir() if q.is_file() and q.suffix.lower() == ".csv"
                       and "guess" in q.name.lower())
    except OSError:
        return None
    return next((q for q in files if camera_tag(q.name.lower().replace("guesses", "").replace("guess", "")) == camera),
                None)


def videos_in(paths) -> list[Path]:
    """The video files among ``paths`` (files, or the videos directly inside a folder), sorted by name."""
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            out += sorted(q for q in p.iterdir() if q.is_file() and is_video(q))
        elif is_video(p):
            out.append(p)
    return out


def camera_tag(name: str) -> int | None:
    """The 0-based camera a file name says it holds (``trial3_cam2.avi`` → 1), else None."""
    stem = Path(name).stem
    for pat in _TAGS:
        m = pat.search(stem)
        if m:
            return int(m.group(1)) - 1
    low = re.split(r"[ _\-.]", stem.lower())
    for pair in _SIDES:
        for k, side in enumerate(pair):
            if side in low:
                return k
    return None


@dataclass
class Pairing:
    """Videos in camera order (``videos[c]`` = camera c + 1); ``sure``: the names said which is which;
    ``why``: when not sure or not usable, the reason in words."""
    videos: list[Path] = field(default_factory=list)
    sure: bool = False
    why: str = ""


def pair_videos(paths, n_cameras: int = 2) -> Pairing:
    """Dropped files or a folder → one video per camera, in camera order (see the module docstring)."""
    vids = videos_in(paths)
    if len(vids) < n_cameras:
        names = ", ".join(Path(p).name for p in paths) or "nothing"
        return Pairing(vids, False, f"{len(vids)} video(s) in {names}; a trial needs one per camera "
                                    f"({n_cameras})")
    tags = [camera_tag(v.name) for v in vids]
    by_cam: dict[int, list[Path]] = {}
    for v, t in zip(vids, tags):
        if t is not None:
            by_cam.setdefault(t, []).append(v)
    if all(len(by_cam.get(c, [])) == 1 for c in range(n_cameras)):
        return Pairing([by_cam[c][0] for c in range(n_cameras)], True)
    if len(vids) == n_cameras:
        return Pairing(vids, False, "the file names do not say which camera each is: check the order")
    return Pairing(vids[:n_cameras], False, f"{len(vids)} videos and their names do not pair them into "
                                            f"{n_cameras} cameras: choose the videos")


# --------------------------------------------------------------------------- one trial's line
_CAMERA = re.compile(r"^camera (\d+): ")


def short_lack(line: str) -> str:
    """A status line in a few words for the browser's column (the tooltip keeps the whole line)."""
    low = line.lower()
    cam = _CAMERA.match(line)
    who = f"camera {cam.group(1)} " if cam else ""
    if low.startswith("no calibration"):
        return "not calibrated"
    if "will not open" in low or "cannot open" in low or "no such" in low or "not found" in low \
            or "not a video" in low:
        return f"{who}video will not open".strip()
    if "video changed since" in low or "content changed since" in low:
        return f"{who}video replaced".strip()
    if "frames/s" in low:
        return "frame rates differ"
    if "frames but" in low:
        return "lengths differ"
    if low.startswith("no labels"):
        return "no labels"
    if "labels (seeds)" in low and "missing" in low:
        return "labels missing"
    if "standard-position take" in low:
        return "standard take not processed"
    if "calibration" in low and "missing" in low:
        return f"{who}calibration missing".strip()
    return line if len(line) <= 40 else line[:38] + "…"
@dataclass
class TrialView:
    """One trial as the browser shows it."""
    id: str
    session: str | None
    calibrations: list[str] = field(default_factory=list)    # per camera, e.g. "day1 camera 1 (2024-05-02, 640x480)"
    lacks: list[str] = field(default_factory=list)           # what the trial lacks (status lines)
    warnings: list[str] = field(default_factory=list)        # calibration older than the trial / other size
    check: bool = False
    processed: bool = False

    @property
    def ok(self) -> bool:
        return not self.lacks and not self.warnings

    def status_text(self) -> str:
        """The short status column: what it lacks (short), else the first warning, else ready / processed."""
        if self.lacks:
            short = list(dict.fromkeys(short_lack(x) for x in self.lacks))
            return "; ".join(short[:2]) + (f" (+{len(short) - 2})" if len(short) > 2 else "")
        if self.warnings:
            more = f" (+{len(self.warnings) - 1})" if len(self.warnings) > 1 else ""
            return "⚠ " + self.warnings[0] + more
        return "processed" if self.processed else "ready to process"

    def tooltip(self) -> str:
        lines = [self.id + (" (a check of the tracker, not counted in the task tables)" if self.check else "")]
        lines.append(f"session: {self.session or '— (the trial keeps its own calibrations)'}")
        lines += [f"camera {c + 1}: {t}" for c, t in enumerate(self.calibrations)]
        lines += [f"lacks: {x}" for x in self.lacks]
        lines += [f"⚠ {w}" for w in self.warnings]
        return "\n".join(lines)


_VIEW_CACHE: dict = {}
_CACHE_MAX = 2000


def _stamp(p) -> tuple:
    try:
        st = Path(p).stat()
        return (str(p), st.st_size, st.st_mtime_ns)
    except OSError:
        return (str(p), None, None)


def _fingerprint(project, entry) -> str:
    """What a trial's view depends on: its entry, its session, and the files' sizes and times."""
    import json
    ses = project.sessions.get(entry.session) if entry.session else None
    files = [_stamp(v.resolve(project.root)) for v in entry.videos]
    files += [_stamp(project.path(c)) for c in project.calibration_paths(entry) if c]
    for rel in (entry.seeds, entry.results):
        if rel:
            files.append(_stamp(project.path(rel)))
    res = project.path(entry.results) if entry.results else None
    if res is not None:
        files += [_stamp(res / f) for f in ("points3d.csv", "angles.csv")]
    std = project.standard_of(entry)
    if std is not None and std.results:
        files.append(_stamp(project.path(std.results) / "angles.csv"))
    return json.dumps([str(project.root), entry.to_dict(), ses.to_dict() if ses else None, files], default=str)


def trial_view(project, entry) -> TrialView:
    """:func:`compute_trial_view`, kept while nothing it depends on changed (opening the videos of
    every trial at each refresh would stall the window)."""
    key = _fingerprint(project, entry)
    v = _VIEW_CACHE.get(key)
    if v is None:
        if len(_VIEW_CACHE) > _CACHE_MAX:
            _VIEW_CACHE.clear()
        v = _VIEW_CACHE[key] = compute_trial_view(project, entry)
    return v


def compute_trial_view(project, entry) -> TrialView:
    """The browser's view of one trial (never raises for a bad trial: the problem becomes a line).

    ``lacks``: :func:`~app.workbench.study_ops.status_items`'s lines that stop processing;
    ``warnings``: the others (calibration age or size, a standard take still to process)
    except "not processed" (a trial ready to process lacks nothing)."""
    from app.workbench import study_ops
    v = TrialView(entry.id, entry.session, check=bool(entry.check))
    try:
        facts = [study_ops.video_facts(r.resolve(project.root)) for r in entry.videos]
        cals = study_ops.trial_calibrations(project, entry, sizes=[f.get("size") for f in facts])
        items = study_ops.status_items(project, entry)
    except Exception as err:  # noqa: BLE001 - a bad trial is a line, the others still show
        v.lacks = [f"cannot read the trial: {err}"]
        return v
    v.lacks = [text for text, stops in items if stops]
    v.warnings = [text for text, stops in items if not stops and text != study_ops.NOT_PROCESSED]
    v.processed = all(text != study_ops.NOT_PROCESSED for text, _ in items)
    ses = project.sessions.get(entry.session) if entry.session else None
    for c, (path, src) in enumerate(zip(cals.paths, cals.sources)):
        if path is None:
            v.calibrations.append("no calibration")
            continue
        bits = []
        if src and src.startswith("session") and ses is not None:
            if ses.date:
                bits.append(ses.date)
            size = ses.image_sizes[c] if c < len(ses.image_sizes) else None
            if size:
                bits.append(f"{size[0]}x{size[1]}")
        v.calibrations.append(f"{src or 'own'}: {path.name}" + (f" ({', '.join(bits)})" if bits else ""))
    return v


def calibration_summary(view: TrialView) -> str:
    """The browser's short calibration column: the session, or what is missing."""
    if not view.calibrations or all(c == "no calibration" for c in view.calibrations):
        return f"{view.session}: not calibrated" if view.session else "no calibration"
    if any(c == "no calibration" for c in view.calibrations):
        n = sum(c != "no calibration" for c in view.calibrations)
        return f"{view.session or 'own'}: {n} of {len(view.calibrations)} cameras"
    return view.session or "own calibrations"



# --------------------------------------------------------------------------- sessions
@dataclass
class SessionRow:
    """One camera of one session, as the Sessions view lists it."""
    session: str
    camera: int                       # 0-based
    date: str | None = None
    calibration: str | None = None    # the stored path, None: not calibrated
    image_size: str | None = None     # "640x480"
    source: str | None = None         # "calib1.png" or "calib.avi frame 12"
    trials: str = ""                  # "3 trials"
    rms_px: float | None = None       # the calibration's RMS reprojection error
    made: str | None = None           # when the calibration was made (ISO date)
    warnings: list[str] = field(default_factory=list)


def _n_cameras(project, session: str) -> int:
    ses = project.sessions.get(session)
    n = max([len(t.videos) for t in project.trials if t.session == session] or [2])
    return max(n, len(ses.calibrations) if ses is not None else 0)


def session_rows(project) -> list[SessionRow]:
    """Every camera of every session, with its calibration's facts."""
    out = []
    for name, ses in project.sessions.items():
        trials = [t for t in project.trials if t.session == name]
        for c in range(_n_cameras(project, name)):
            cal = ses.calibrations[c] if c < len(ses.calibrations) else None
            size = ses.image_sizes[c] if c < len(ses.image_sizes) else None
            src = ses.sources[c] if c < len(ses.sources) else None
            frame = ses.calibration_frames[c] if c < len(ses.calibration_frames) else None
            row = SessionRow(name, c, ses.date, cal, f"{size[0]}x{size[1]}" if size else None,
                             (Path(src).name + (f" frame {frame}" if frame is not None else "")) if src else None,
                             f"{len(trials)} trial{'s' if len(trials) != 1 else ''}")
            if cal is not None and not project.path(cal).is_file():
                row.warnings.append(f"{project.path(cal)} is missing")
            elif cal is not None:
                try:
                    from app.core.calib.calibration import Calibration
                    c_ = Calibration.load(project.path(cal))
                    row.rms_px, row.made = float(c_.rms_px), (c_.created or "")[:10] or None
                except Exception as err:  # noqa: BLE001 - a damaged file is a line in the table
                    row.warnings.append(str(err))
            out.append(row)
    return out


def add_session(project, name: str, n_cameras: int = 2):
    """A new, empty session (refused when the name is taken or not a plain name)."""
    from app.workbench.project import Session
    from app.workbench.project_errors import ProjectError
    from app.workbench.study_ops import check_name
    name = check_name("session", name)
    if name in project.sessions:
        raise ProjectError(f"session '{name}' is already in the study")
    ses = Session(name)
    ses.camera_slot(n_cameras - 1)
    project.sessions[name] = ses
    return ses


def set_session_date(project, session: str, date: str | None) -> None:
    """The session's recording date (ISO YYYY-MM-DD, None: unknown)."""
    import datetime as dt

    from app.workbench.project_errors import ProjectError
    if date is not None:
        try:
            date = dt.date.fromisoformat(date).isoformat()
        except ValueError:
            raise ProjectError(f"'{date}' is not a date (YYYY-MM-DD)") from None
    project.sessions[session].date = date


@dataclass
class WizardPrefill:
    """What the calibration wizard starts with for one camera of a session."""
    n_cameras: int = 2
    source: str | None = None          # calibration image or video (resolved path)
    frame: int = 0
    control_points: str | None = None
    guesses: str | None = None
    save_to: str | None = None
    video_size: tuple[int, int] | None = None     # the session's trial video of this camera
    date: str | None = None                       # the session's date
    note: str = ""


def wizard_prefill(project, session: str, camera: int) -> WizardPrefill:
    """The wizard's start for ``camera`` (0-based) of ``session``: the image or video frame it was
    calibrated from, else frame 0 of the session's first trial's video of that camera; the study's
    control points; a guesses CSV lying beside the image (:func:`guesses_near`); the save path
    ``<study>/calibration/<session>/camera<N>.json``."""
    from app.workbench.study_ops import video_facts
    ses = project.sessions.get(session)
    pre = WizardPrefill(n_cameras=_n_cameras(project, session), date=ses.date if ses else None)
    if ses is not None and camera < len(ses.sources) and ses.sources[camera]:
        pre.source = str(project.path(ses.sources[camera]))
        fr = ses.calibration_frames[camera] if camera < len(ses.calibration_frames) else None
        pre.frame = int(fr or 0)
    trial = next((t for t in project.trials if t.session == session and camera < len(t.videos)), None)
    if trial is not None:
        vid = trial.videos[camera].resolve(project.root)
        size = video_facts(vid).get("size")
        pre.video_size = tuple(size) if size else None
        if pre.source is None:
            found = calibration_source_near(vid.parent, camera)
            if found is not None:
                pre.source, pre.frame = str(found), 0
                pre.note = f"Calibration image found beside {trial.id}'s videos: {found.name}"
            else:
                pre.source, pre.frame = str(vid), 0
                pre.note = (f"Starting from frame 0 of {trial.id}'s camera {camera + 1} video; choose the "
                            "session's calibration image or the frame that shows the calibration frame.")
        if not project.control_points:
            cps = sorted(vid.parent.glob("control_points*.csv")) + sorted(vid.parent.glob("*control*.csv"))
            if cps:
                pre.control_points = str(cps[0])
    if project.control_points:
        pre.control_points = str(project.path(project.control_points))
    if pre.source is not None:
        folder = Path(pre.source).parent
        found = guesses_near(folder, camera)
        if found is not None:
            pre.guesses = str(found)
    if project.root is not None:
        pre.save_to = str(Path(project.root) / "calibration" / session / f"camera{camera + 1}.json")
    return pre


def trial_prefill(project, entry, camera: int) -> WizardPrefill:
    """The wizard's start for ``camera`` (0-based) of an open trial: its session's
    (:func:`wizard_prefill`), else a calibration image and control points found beside its videos."""
    if entry.session:
        return wizard_prefill(project, entry.session, camera)
    pre = WizardPrefill(n_cameras=len(entry.videos), date=project.recorded_date(entry))
    if camera < len(entry.videos):
        folder = entry.videos[camera].resolve(project.root).parent
        found = calibration_source_near(folder, camera) or calibration_source_near(folder.parent, camera)
        if found is not None:
            pre.source = str(found)
            pre.note = f"Calibration image found beside {entry.id}'s videos: {found.name}"
            guesses = guesses_near(found.parent, camera)
            pre.guesses = str(guesses) if guesses is not None else None
        cps = sorted(folder.glob("control_points*.csv"))
        pre.control_points = str(project.path(project.control_points)) if project.control_points else \
            (str(cps[0]) if cps else None)
    return pre


IMAGE_SUFFIXES = (".png", ".tif", ".tiff", ".jpg", ".jpeg", ".bmp")


def calibration_source_near(folder, camera: int) -> Path | None:
    """A calibration image (else video) in ``folder`` named for ``camera`` (0-based):
    ``calib*`` with the camera's tag (``calib_cam2.png``, ``calibration_camera2.avi``)."""
    try:
        files = sorted(q for q in Path(folder).iterdir() if q.is_file() and "calib" in q.name.lower())
    except OSError:
        return None
    mine = [q for q in files if camera_tag(q.name) == camera]
    for group in ([q for q in mine if q.suffix.lower() in IMAGE_SUFFIXES],
                  [q for q in mine if q.suffix.lower() in VIDEO_SUFFIXES]):
        if group:
            return group[0]
    return None


def record_session_calibration(project, session: str, camera: int, path, image_size, source=None, frame=None,
                               control_points=None) -> None:
    """A calibration saved from the wizard becomes ``camera`` (0-based) of ``session``'s: its path, the image
    size, what it was made from; the session's date, when unknown, is the source's file date; the
    control points, when the study has none, become the study's.  Every trial of the session follows."""
    import datetime as dt

    from app.workbench.project import Session
    ses = project.sessions.setdefault(session, Session(session))
    ses.camera_slot(camera)
    ses.calibrations[camera] = project.store_path(path)
    ses.image_sizes[camera] = [int(image_size[0]), int(image_size[1])] if image_size else None
    ses.sources[camera] = project.store_path(source) if source else None
    is_video = source is not None and Path(source).suffix.lower() in VIDEO_SUFFIXES
    ses.calibration_frames[camera] = int(frame or 0) if is_video else None
    if ses.date is None and source and Path(source).exists():
        ses.date = dt.date.fromtimestamp(Path(source).stat().st_mtime).isoformat()
    if control_points and not project.control_points:
        project.control_points = project.store_path(control_points)
    for t in project.trials:
        if t.session == session:
            project.refresh_state(t)


# --------------------------------------------------------------------------- the camera offset
def read_sync(project, entry) -> dict:
    """The trial's sync.json ({} when not processed or unreadable)."""
    import json
    res = project.path(entry.results) if entry.results else None
    f = res / "sync.json" if res is not None else None
    if f is None or not f.is_file():
        return {}
    try:
        d = json.loads(f.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return d if isinstance(d, dict) else {}


def evidence_lines(ev: dict, best=None, verification: dict | None = None, warning: str | None = None) -> list[str]:
    """The evidence of an automatic offset in a few lines: offset, score, verdict, runner-up, margin,
    reasons; what the tracks said; the warning."""
    def num(x):
        return "—" if x is None else f"{float(x):.3f}"
    out = []
    if ev:
        verdict = ev.get("verdict") or "?"
        out.append(f"offset <b>{best if best is not None else '?'}</b> frames · correlation {num(ev.get('score'))} · "
                   f"confidence: <b>{verdict}</b>")
        ru = ev.get("runner_up") or {}
        if ru.get("lag") is not None:
            out.append(f"runner-up: offset {ru['lag']} at {num(ru.get('score'))} (margin {num(ev.get('margin'))})")
        out += [f"· {r}" for r in ev.get("reasons") or []]
    if verification and not any(verification.get("reason", "\0") in r for r in (ev or {}).get("reasons") or []):
        out.append(f"checked by the tracks: {verification.get('verdict', '?')}"
                   + (f" - {verification['reason']}" if verification.get("reason") else ""))
    if warning:
        out.append(f"⚠ {warning}")
    if not out:
        out.append("the offset was set by hand: no evidence")
    return out


def evidence_curve(ev: dict) -> tuple[list[int], list[float]]:
    """(lags, scores) of the correlation curve in the evidence (empty when absent); None scores dropped."""
    rng, scores = ev.get("lag_range") or [], ev.get("scores") or []
    if len(rng) != 2 or not scores:
        return [], []
    lags = list(range(int(rng[0]), int(rng[1]) + 1))
    pairs = [(lag, float(s)) for lag, s in zip(lags, scores) if s is not None]
    return [p[0] for p in pairs], [p[1] for p in pairs]


def set_offset(project, entry, offset: int | None) -> None:
    """``None``: the offset is found automatically when processed; else camera 2's offset set by hand."""
    if offset is None:
        entry.offset_mode = "auto"
    else:
        entry.offset_mode = "manual"
        offs = list(entry.offsets) + [0] * (2 - len(entry.offsets))
        offs[0], offs[1] = 0, int(offset)
        entry.offsets = offs
    project.refresh_state(entry)


__all__ = ["pair_videos", "Pairing", "camera_tag", "videos_in", "is_video", "TrialView", "session_rows",
           "wizard_prefill", "trial_prefill", "record_session_calibration", "read_sync", "evidence_lines", "set_offset",
           "trial_view", "calibration_summary", "VIDEO_SUFFIXES"]
