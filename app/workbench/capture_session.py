"""A take recorded straight into the study, Qt-free: the window and ``armcap capture`` call these.

:class:`CaptureTake` checks the subject and task against the study (:func:`check_subject_task`:
refused with an offer to add them), proposes the next trial number, records both cameras into
``<study>/recordings/<subject>/<task>/<trial>/`` (:class:`app.core.capture.recorder.Recorder`) and,
on :meth:`CaptureTake.finish`, writes ``take.json`` (the cameras as opened, frames, the frames each
camera dropped at their frame numbers, frames armcap dropped, why the recording stopped, the
offset), adds the trial with its videos and the session's calibrations
(:func:`app.workbench.study_ops.add_trial`) and processes it at once when it can be processed
(:func:`app.workbench.study_process.process_entry`).

The camera offset: first from the host time stamps (:func:`app.core.capture.timestamps.offset_from_timestamps`),
then from the hand jerk in the two videos (:func:`app.core.sync.offset.choose_offset`).  Both agree
(±1 frame): the jerk's offset is kept as the trial's offset.  The jerk is confident but says
otherwise (cameras whose frames reach the host with different delays): the trial's offset is found
from the videos when processed and checked there by the tracks.  No clear jerk: the time stamps' offset.

:func:`capture_stills` captures the calibration images the same way: one frame of each camera into
the session's calibration folder, calibrated at once when the operator's rough clicks are given.

The reference marker (a marker fixed in the room, in view of each camera) is found near the
operator's pixel in each camera's calibration image and stored in that camera's calibration of the
session (:func:`set_reference_markers`); the live checks of every take of the session then compare
its place with it (:func:`session_checkers`: the camera was bumped).
"""
from __future__ import annotations

import datetime as _dt
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from app.core.calib.calibration import Calibration
from app.core.capture.camera_source import CameraSource
from app.core.capture.checks import LiveChecker, locate_reference
from app.core.capture.errors import CaptureError
from app.core.capture.recorder import Recorder
from app.core.capture.timestamps import offset_from_timestamps, read_timestamps
from app.core.detect.settings import DetectSettings
from app.core.errors import ArmcapError
from app.core.files.atomic import atomic_write_text
from app.workbench.project import Project, Session, TrialEntry
from app.workbench.project_errors import ProjectError
from app.workbench.study_ops import add_subject, add_trial, calibrate_session, can_process, check_name, next_trial_number
from app.workbench.study_process import process_entry

#: the time stamps' and the hand jerk's offsets agree when this many frames apart or fewer
OFFSET_AGREEMENT = 1


def check_subject_task(project: Project, subject: str, task: str, *, add_missing_subject: bool = False,
                       add_missing_task: bool = False) -> tuple[str, str]:
    """The subject and task as stored; one that the study does not have is refused, offering to add
    it (``add_missing_*`` adds it instead)."""
    subject = check_name("subject", subject)
    task = check_name("task", task)
    if subject not in project.subjects:
        if not add_missing_subject:
            have = ", ".join(project.subjects) or "none yet"
            raise ProjectError(f"subject '{subject}' is not in the study (subjects: {have}); "
                               "add it with --add-subject (in the window: + Subject) or choose another")
        add_subject(project, subject)
    if task not in project.tasks and task != "standard":
        if not add_missing_task:
            raise ProjectError(f"task '{task}' is not one of the study's tasks ({', '.join(project.tasks)}); "
                               "add it with --add-task or choose another")
        project.tasks.append(task)
    return subject, task


def check_distinct(names: list[str], keys: list[str]) -> None:
    """The same camera (or video) named twice is refused, naming it."""
    seen: dict[str, str] = {}
    for n, k in zip(names, keys):
        if k in seen:
            raise CaptureError(f"camera {n}: named twice (as '{seen[k]}' and '{n}'); give each camera once")
        seen[k] = n


def take_folder(project: Project, subject: str, task: str, trial: str) -> Path:
    return project.root / "recordings" / subject / task / trial


@dataclass
class OffsetChoice:
    """The offset the trial gets: ``offsets`` (None: found from the videos when processed), the
    time stamps' offset, the hand jerk's (with its verdict) and the line that says which was used."""
    offsets: list[int] | None
    from_timestamps: int | None
    from_motion: int | None
    motion_verdict: str
    line: str
    evidence: dict = field(default_factory=dict)


def choose_take_offset(videos, timestamps, fps) -> OffsetChoice:
    """The camera offset of a recorded take (see the module's note)."""
    from app.core.sync.offset import choose_offset
    ts = [read_timestamps(p) for p in timestamps]
    k_ts = offset_from_timestamps(ts[0]["host_s"], ts[0]["pts"], fps[0], ts[1]["host_s"], ts[1]["pts"], fps[1])
    try:
        res = choose_offset(str(videos[0]), str(videos[1]), require="any")
        k_m, verdict, ev = int(res.offset), res.verdict, {"explain": res.explain(), "score": float(res.score)}
    except ArmcapError as err:
        k_m, verdict, ev = None, "none", {"reason": str(err)}
    if verdict == "confident" and k_ts is not None and abs(k_m - k_ts) <= OFFSET_AGREEMENT:
        return OffsetChoice([0, k_m], k_ts, k_m, verdict, f"camera offset {k_m}: from the time stamps ({k_ts}), "
                            "confirmed by the hand jerk", ev)
    if verdict == "confident":
        return OffsetChoice(None, k_ts, k_m, verdict, f"camera offset: the time stamps say {k_ts}, the hand jerk "
                            f"{k_m} (confident); found from the videos when processed and checked by the tracks", ev)
    k = 0 if k_ts is None else k_ts
    return OffsetChoice([0, k], k_ts, k_m, verdict, f"camera offset {k}: from the time stamps (the hand jerk "
                        f"does not settle it: {verdict}); check it in Study ▸ Camera offset", ev)


class CaptureTake:
    """One take of ``subject`` doing ``task`` into ``project`` (saved on :meth:`finish`)."""

    def __init__(self, project: Project, subject: str, task: str, *, standard: bool = False,
                 session: str | None = None, trial: str | None = None, codec: str = "ffv1", seeds=None,
                 add_missing_subject: bool = False, add_missing_task: bool = False):
        if project.root is None:
            raise ProjectError("the study has no folder yet: save it first")
        task = "standard" if standard else task
        self.project = project
        self.subject, self.task = check_subject_task(project, subject, task, add_missing_subject=add_missing_subject,
                                                     add_missing_task=add_missing_task)
        self.standard = standard or self.task == "standard"
        self.session = check_name("session", session) if session else None
        self.trial = check_name("trial", trial) if trial else next_trial_number(project, self.subject, self.task)
        if any(t.id == f"{self.subject}/{self.task}/{self.trial}" for t in project.trials):
            raise ProjectError(f"trial '{self.subject}/{self.task}/{self.trial}' is already in the study; "
                               "leave the trial number out for the next one")
        if seeds is not None and not Path(seeds).is_file():
            raise ProjectError(f"{seeds}: no such seeds file (camera,frame,marker,u_px,v_px)")
        self.seeds, self.codec = seeds, codec
        self.folder = take_folder(project, self.subject, self.task, self.trial)
        if self.folder.exists() and any(self.folder.iterdir()):
            raise ProjectError(f"{self.folder}: a recording is already there; move it away or give another --trial")
        self.recorder: Recorder | None = None
        self.sources: list[CameraSource] = []
        self.stop_reason = ""

    @property
    def trial_id(self) -> str:
        return f"{self.subject}/{self.task}/{self.trial}"

    def start(self, sources: list[CameraSource], open_file=open, writers=None) -> Recorder:
        """Start recording the (open) sources, with the writer processes ``writers`` started ahead for
        them when given (:func:`app.core.capture.recorder.start_writers`; the recorder owns them then)."""
        if len(sources) < 2:
            for w in writers or []:
                w.finish()
            raise CaptureError(f"{len(sources)} camera(s): a take needs two or more")
        self.sources = list(sources)
        self.recorder = Recorder(self.sources, self.folder, codec=self.codec, open_file=open_file, writers=writers)
        self.started = _dt.datetime.now().astimezone().isoformat(timespec="seconds")
        return self.recorder

    def wait(self, seconds: float | None = None, should_stop=None, tick=None, every_s: float = 1.0) -> str:
        """Record until ``seconds`` have passed, the sources end, a write fails or ``should_stop()``;
        ``tick(recorder)`` every ``every_s``.  Returns why it stopped."""
        rec = self.recorder
        next_tick = time.monotonic() + every_s
        while True:
            if rec.error:
                return "error"
            if seconds is not None and rec.elapsed_s >= seconds:
                return f"{seconds:g} s recorded"
            if rec.sources_ended():
                return "the cameras stopped giving frames"
            if should_stop is not None and should_stop():
                return "stopped by the operator"
            rec.stopped.wait(0.05)
            if tick is not None and time.monotonic() >= next_tick:
                tick(rec)
                next_tick += every_s

    def finish(self, reason: str = "stopped by the operator", process: bool = True, progress=None) -> "TakeResult":
        """Stop, write the files whole, add the trial to the study (saved) and process it when it can be."""
        rec = self.recorder
        rec.stop()
        self.stop_reason = f"error: {rec.error}" if rec.error else reason
        cams = [c for c in rec.cameras]
        if any(c.stats.frames == 0 for c in cams):
            empty = ", ".join(str(c.camera) for c in cams if c.stats.frames == 0)
            raise CaptureError(f"camera {empty}: no frame recorded ({self.stop_reason}); the trial is not added "
                               f"(files in {self.folder})")
        videos = [c.video_path for c in cams]
        choice = choose_take_offset(videos, [c.timestamps_path for c in cams], [s.info.fps for s in self.sources])
        take = {"kind": "armcap.take", "schema_version": 1, "trial": self.trial_id, "subject": self.subject,
                "task": self.task, "codec": self.codec, "started": self.started,
                "seconds": round(rec.elapsed_s, 3), "stopped": self.stop_reason,
                "cameras": [{**s.info.to_dict(), "video": c.video_path.name, "timestamps": c.timestamps_path.name,
                             "frames": c.stats.frames, "camera_dropped": c.stats.camera_dropped,
                             "camera_dropped_frames": c.stats.n_camera_dropped,
                             "armcap_dropped": c.stats.armcap_dropped,
                             "armcap_dropped_at": c.stats.armcap_dropped_at, "bytes": c.stats.bytes}
                            for s, c in zip(self.sources, cams)],
                "offset": {"used": choice.offsets, "from_timestamps": choice.from_timestamps,
                           "from_hand_jerk": choice.from_motion, "hand_jerk_verdict": choice.motion_verdict,
                           "line": choice.line, "evidence": choice.evidence},
                "units": {"seconds": "s", "offset": "camera-2 frame = camera-1 frame + offset"}}
        atomic_write_text(self.folder / "take.json", json.dumps(take, indent=1, default=float) + "\n")
        entry = add_trial(self.project, self.subject, self.task, videos, standard=self.standard,
                          session=self.session, trial=self.trial, seeds=self.seeds, offsets=choice.offsets)
        self.project.save()
        result = TakeResult(entry, take, choice, rec.error)
        if process and not rec.error and can_process(self.project, entry):
            _res, out = process_entry(self.project, entry, progress=progress)
            self.project.save()
            result.processed = out
        return result


@dataclass
class TakeResult:
    entry: TrialEntry
    take: dict
    offset: OffsetChoice
    error: str | None
    processed: Path | None = None

    def lines(self) -> list[str]:
        out = [f"recorded {self.entry.id}: {self.take['seconds']:.1f} s ({self.take['stopped']})"]
        for c, cam in enumerate(self.take["cameras"]):
            drops = "; ".join(f"{d['missing']} after frame {d['after_frame']}" for d in cam["camera_dropped"])
            out.append(f"  camera {c + 1}: {cam['video']}: {cam['frames']} frames, {cam['width']}x{cam['height']} at "
                       f"{cam['fps']:g} frames/s; dropped by the camera: {cam['camera_dropped_frames']}"
                       + (f" ({drops})" if drops else "") + f"; by armcap: {cam['armcap_dropped']}")
        out.append(f"  {self.offset.line}")
        return out


def capture_stills(project: Project, session: str, sources: list[CameraSource], guesses=None,
                   control_points=None, notes: list | None = None) -> list[Path]:
    """One frame of each (open, running) camera written to ``calibration/<session>/still_camera<N>.png``;
    with ``guesses`` (one rough-click CSV per camera) each is calibrated at once into the session
    (:func:`app.workbench.study_ops.calibrate_session`).  Without them, a still of a camera the session
    has no calibration of yet becomes the session's calibration image of that camera (the calibration
    wizard opens on it).  Returns the images written; the caller saves the study."""
    session = check_name("session", session)
    if guesses and len(guesses) != len(sources):
        raise CaptureError(f"{len(guesses)} --guess file(s) for {len(sources)} cameras; give one per camera")
    out_dir = project.root / "calibration" / session
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for c, s in enumerate(sources):
        deadline = time.monotonic() + 5.0
        while s.latest is None and time.monotonic() < deadline and not s.ended.is_set():
            time.sleep(0.01)
        if s.latest is None:
            raise CaptureError(f"camera {s.info.name}: gave no frame for the calibration image")
        p = out_dir / f"still_camera{c + 1}.png"
        if not cv2.imwrite(str(p), s.latest.image):
            raise CaptureError(f"{p}: cannot write the calibration image")
        paths.append(p)
    if guesses:
        for c, (img, g) in enumerate(zip(paths, guesses)):
            calibrate_session(project, session, c + 1, img, control_points, g, notes=notes)
        return paths
    ses = project.sessions.setdefault(session, Session(session))
    for c, p in enumerate(paths):
        ses.camera_slot(c)
        if ses.calibrations[c] is None:
            ses.sources[c] = project.store_path(p)
            ses.calibration_frames[c] = None
            img = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
            ses.image_sizes[c] = [int(img.shape[1]), int(img.shape[0])]
            if notes is not None:
                notes.append(f"camera {c + 1}: {p.name} is session {session}'s calibration image (not calibrated yet)")
        elif notes is not None:
            notes.append(f"camera {c + 1}: session {session} keeps its calibration; {p.name} is beside it "
                         "(calibrate from it to replace it)")
    if ses.date is None:
        ses.date = _dt.date.today().isoformat()
    return paths


# ---------------------------------------------------------------------------- the session's calibrations
def session_calibration_path(project: Project, session: str | None, camera: int) -> Path | None:
    """The calibration file of camera ``camera`` (1-based) in ``session``, or None."""
    ses = project.sessions.get(session) if session else None
    if ses is None or camera - 1 >= len(ses.calibrations) or ses.calibrations[camera - 1] is None:
        return None
    return project.path(ses.calibrations[camera - 1])


def session_image(project: Project, session: str | None, camera: int) -> tuple[np.ndarray | None, str]:
    """The session's calibration image of camera ``camera`` (grey; a calibration video's frame) and
    its name, or ``(None, "")`` when the session has none that can be read."""
    ses = project.sessions.get(session) if session else None
    if ses is None or camera - 1 >= len(ses.sources) or ses.sources[camera - 1] is None:
        return None, ""
    src = project.path(ses.sources[camera - 1])
    frame = ses.calibration_frames[camera - 1] if camera - 1 < len(ses.calibration_frames) else None
    if not src.is_file():
        return None, src.name
    if frame is None and src.suffix.lower() in (".png", ".tif", ".tiff", ".jpg", ".jpeg", ".bmp"):
        return cv2.imread(str(src), cv2.IMREAD_GRAYSCALE), src.name
    from app.core.video.source import open_video
    try:
        v = open_video(src)
        try:
            return np.asarray(v.frame(int(frame or 0))), f"{src.name} frame {int(frame or 0)}"
        finally:
            v.close()
    except ArmcapError:
        return None, src.name


def session_reference(project: Project, session: str | None, camera: int) -> tuple[float, float] | None:
    """The reference marker's place (px) stored in the session's calibration of ``camera``, or None."""
    path = session_calibration_path(project, session, camera)
    if path is None or not path.is_file():
        return None
    try:
        ref = Calibration.load(path).reference_marker
    except ArmcapError:
        return None                      # a damaged calibration is refused where it is used to measure
    return None if not ref else (float(ref["uv_px"][0]), float(ref["uv_px"][1]))


def set_reference_markers(project: Project, session: str, near, images=None) -> list[str]:
    """Camera ``c``'s reference marker found near the operator's pixel ``near[c - 1]`` ``(u, v)`` in
    ``images[c - 1]`` (default: the session's calibration image of that camera) and stored in the
    session's calibration of the camera; all cameras are checked before any file is changed.
    Returns a line per camera."""
    session = check_name("session", session)
    found = []
    for c, uv in enumerate(near, 1):
        path = session_calibration_path(project, session, c)
        if path is None or not path.is_file():
            raise CaptureError(f"camera {c}: session '{session}' has no calibration of this camera yet; calibrate "
                               "it first (--still --guess, or armcap study calibrate) and give --reference-marker then")
        if images:
            img, name = cv2.imread(str(images[c - 1]), cv2.IMREAD_GRAYSCALE), Path(images[c - 1]).name
        else:
            img, name = session_image(project, session, c)
        if img is None:
            raise CaptureError(f"camera {c}: no calibration image of session '{session}' to find the reference "
                               f"marker in{f' ({name} cannot be read)' if name else ''}; capture one with --still")
        settings = DetectSettings()
        at = locate_reference(img, uv, settings)
        if at is None:
            raise CaptureError(f"camera {c}: no marker within {settings.reference_radius:g} px of ({uv[0]:g}, "
                               f"{uv[1]:g}) in {name} ({img.shape[1]}x{img.shape[0]}); give the reference marker's "
                               "pixel position u,v in that image")
        found.append((c, path, name, uv, at))
    lines = []
    stamp = _dt.datetime.now().astimezone().isoformat(timespec="seconds")
    for c, path, name, uv, at in found:
        cal = Calibration.load(path)
        cal.reference_marker = {"uv_px": [round(at[0], 3), round(at[1], 3)], "image": name,
                                "near_px": [float(uv[0]), float(uv[1])], "set": stamp}
        cal.save(path)
        lines.append(f"camera {c}: reference marker at ({at[0]:.1f}, {at[1]:.1f}) px in {name}, stored in {path.name}")
    return lines


def session_checkers(project: Project | None, session: str | None, cameras: int, expected: int,
                     threshold: int | None = None) -> list[LiveChecker]:
    """The live checks of ``cameras`` cameras recording in ``session``: each compares its reference
    marker with the place stored in the session's calibration (the camera was bumped); without one
    the check says that a bump is not checked and how to have it checked."""
    out = []
    for c in range(1, cameras + 1):
        ref = session_reference(project, session, c) if project is not None else None
        why = None
        if ref is None:
            why = ("bump not checked (no session)" if not session else
                   f"bump not checked (no reference marker in session {session}'s calibration: "
                   "armcap capture --reference-marker)")
        out.append(LiveChecker(c, expected, DetectSettings(threshold=threshold) if threshold else None,
                               reference_uv=ref, no_reference=why))
    return out
