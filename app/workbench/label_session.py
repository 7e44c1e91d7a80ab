"""The labels of one trial being edited in the workbench (SPEC §5).

:class:`TrialLabels` adapts a loaded trial to the label commands of
:mod:`app.workbench.commands`:

* its per-camera 2-D tracks (:class:`~app.workbench.trial_data.Tracks`, own
  frames) become the :class:`~app.core.ident.labels.LabelState` of a
  :class:`~app.workbench.commands.LabelStore` (one per camera, with the trial's
  tracking settings from trial.json); a trial that was never tracked gets
  empty labels over its sampling grid (from the sync frame, else the start
  mark, else the first frame every camera has), for the guided first labelling
  of the two seed samples;
* detections for snapping and re-tracking: per camera and own frame, with
  the trial's detection settings (trial.json / the project entry), cached -
  from the frame loader's blobs of the frame shown, or detected here
  (:meth:`ensure_detections`, on any thread: the cache is filled on the GUI
  thread by :meth:`add_detections`);
* after every change the trial's 3-D points and angles are recomputed
  (:func:`app.core.pipeline.edited_trial.recompute`) into its
  :class:`~app.workbench.trial_data.Results`, and ``recomputed`` is emitted;
* :meth:`save` writes the edited tracks, points3d.csv (with ``filled``),
  angles and summary back to the trial folder - or, for a trial labelled from
  scratch, its seeds CSV (then the trial can be processed).

Hidden marks (:attr:`LabelState.hidden`) are saved as status ``hidden`` in
the track files and come back as hidden marks when the trial is reopened.
"""
from __future__ import annotations

import json
import logging
from dataclasses import replace
from pathlib import Path

import numpy as np
from PySide6.QtCore import QObject, Signal

from app.core.detect.blobs import detect
from app.core.detect.settings import DetectSettings
from app.core.errors import ArmcapError
from app.core.ident import labels as L
from app.core.ident.track_types import PointStatus, TrackResult, TrackSettings
from app.core.pipeline import edited_trial as E
from app.core.sync.timeline import own_frames
from app.workbench.commands import LabelStore
from app.workbench.trial_data import LoadedTrial, Tracks

log = logging.getLogger(__name__)
_EMPTY = np.zeros((0, 2))
SEEDS_FOLDER = "labels"


def tracks_m(tracks) -> int | None:
    """The marker count of the first camera's track that has one."""
    return next((t.n_markers for t in tracks if t is not None), None)


class SessionStore(LabelStore):
    """A LabelStore whose detections come from the session's per-frame cache."""

    def __init__(self, states, session: "TrialLabels", parent=None):
        super().__init__(states, None, parent)
        self._session = session

    def detections(self, camera: int) -> list:
        return self._session.sample_detections(camera)


def _meta(folder: Path | None) -> dict:
    if folder is None or not (folder / "trial.json").is_file():
        return {}
    try:
        return json.loads((folder / "trial.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as err:
        log.warning("cannot read %s: %s", folder / "trial.json", err)
        return {}


def _detect_settings(raw) -> DetectSettings:
    if not raw:
        return DetectSettings()
    try:
        return DetectSettings.from_dict(dict(raw))
    except ArmcapError as err:
        log.warning("detection settings ignored (%s); using the defaults", err)
        return DetectSettings()


def read_seed_labels(path) -> dict[int, dict[int, dict[int, tuple[float, float]]]]:
    """A seeds CSV, possibly incomplete: ``{camera (0-based): {own frame: {marker (0-based): (u, v)}}}``."""
    from app.core.files.tables import parse_float, parse_int, read_table
    t = read_table(path, ["camera", "frame", "marker", "u_px", "v_px"], what="seeds")
    out: dict = {}
    for cells, no in zip(t.rows, t.row_numbers):
        c, f, m = (parse_int(cells[k], path, no, n) for k, n in enumerate(("camera", "frame", "marker")))
        out.setdefault(c - 1, {}).setdefault(f, {})[m - 1] = (parse_float(cells[3], path, no, "u_px"),
                                                             parse_float(cells[4], path, no, "v_px"))
    return out


def trial_detect_settings(trial: LoadedTrial) -> list[DetectSettings]:
    """Per camera the detection settings a trial was tracked with (the project entry's, else its
    trial.json's, else the defaults)."""
    raw = trial.entry.detect_settings
    if not raw and trial.results is not None:
        raw = _meta(trial.project.path(trial.entry.results)).get("detect_settings")
    raw = raw or []
    return [_detect_settings(raw[c] if c < len(raw) else None) for c in range(trial.timeline.n_cameras)]


def new_trial_grid(trial: LoadedTrial, first: int | None = None) -> list[np.ndarray]:
    """Per camera the own frames of a never-tracked trial's samples, every ``every`` camera-1 frames.

    From ``first`` (else the sync frame, else the start mark) when one is set: the
    cameras' frames there.  Otherwise each camera from its own first frames (on
    camera 1's sampling phase): the operator labels the first two frames of each
    video, as the cameras need not start together (SPEC §5)."""
    tl, entry = trial.timeline, trial.entry
    every = max(1, int(entry.every or 1))
    spans = [tl.span(c) for c in range(tl.n_cameras)]
    lo = max([0] + [a for a, _ in spans])
    hi = min(b + 1 for _, b in spans)                                  # exclusive, camera-1 frames
    f0 = next((int(f) for f in (first, entry.sync_frame, entry.marks.get("start"))
               if f is not None and lo <= f < hi - every), None)
    out = []
    for c, n in enumerate(tl.n_frames):
        if f0 is not None:
            f1 = np.arange(f0, tl.n_frames[0], every)
        else:
            a, b = spans[c]
            f1 = np.arange(a + (-a) % every, b + 1, every)             # camera-1 frames on the phase of frame 0
        own = own_frames(f1, tl.ratio(c), tl.offsets[c], n)
        out.append(own[own >= 0])
    return out


class TrialLabels(QObject):
    """``recomputed()`` after the trial's 3-D points and angles followed the labels;
    ``message(str)`` for a note the window shows (no 3-D without calibrations ...)."""

    recomputed = Signal()
    message = Signal(str)

    def __init__(self, trial: LoadedTrial, parent=None):
        super().__init__(parent)
        self.trial = trial
        self.trial_id = trial.id
        self.project, self.entry = trial.project, trial.entry
        self.folder = self.project.path(self.entry.results) if trial.results is not None else None
        self.n_cameras = trial.timeline.n_cameras
        self._read_record()
        self.detect_settings = trial_detect_settings(trial)
        self.track_settings = self._track_settings()
        self._dets: dict[int, dict[int, np.ndarray]] = {c: {} for c in range(self.n_cameras)}
        self.last: E.Recomputed | None = None
        self.accepted_proposals: list = []       # its proposals (app.workbench.auto_labels.Proposal) accepted
        self.from_scratch = trial.results is None or not any(t is not None for t in trial.results.tracks)
        states = {}
        if not self.from_scratch:
            for c, t in enumerate(trial.results.tracks):
                if t is not None:
                    tr = self._track_result(t)
                    hidden = tr.status == PointStatus.HIDDEN         # saved hidden marks
                    tr.status[hidden] = PointStatus.MISSING
                    states[c] = L.LabelState.of(tr, hidden)
        else:
            seeds = self._old_seeds()
            first = min(seeds[0]) if seeds.get(0) else None
            for c, frames in enumerate(new_trial_grid(trial, first)):
                if trial.sources[c] is not None and len(frames):
                    st = L.empty_labels(frames, settings=self.track_settings)
                    for f, marks in seeds.get(c, {}).items():
                        i = st.sample_of(f)
                        for m, uv in marks.items():
                            if i is not None and i < L.SEED_SAMPLES and 0 <= m < st.n_markers:
                                st = L.place_marker(st, i, m, uv)
                    states[c] = st
        self.store = SessionStore(states, self, self)
        self.saved = {c: s.copy() for c, s in states.items()}
        self._base = self._arrays()          # the results of the saved labels (as read: undo restores them exactly)
        self.store.changed.connect(self._changed)

    def _read_record(self) -> None:
        """The trial folder's trial.json and the pairing its tracks were processed with: the folder's
        own record of offsets and ratios (the project entry's may be older, e.g. an automatic offset
        found by the last Process), else the timeline's."""
        self.meta = _meta(self.folder)
        tl = self.trial.timeline
        self.offsets = list(tl.offsets)
        self.ratios = [tl.ratio(c) for c in range(self.n_cameras)]
        self._saved_record: E.Recomputed | None = None
        self._stale: np.ndarray | None = None
        if self.meta.get("offsets") is not None:
            spec = E.trial_spec_of(self.meta, self.n_cameras)
            if spec.offsets != self.offsets or [spec.ratio(c) for c in range(self.n_cameras)] != self.ratios:
                log.warning("%s: the trial folder was processed with offsets %s, ratios %s (the project says %s, "
                            "%s); its labels are paired as processed", self.trial_id, spec.offsets,
                            [spec.ratio(c) for c in range(self.n_cameras)], self.offsets, self.ratios)
            self.offsets = list(spec.offsets)
            self.ratios = [spec.ratio(c) for c in range(self.n_cameras)]

    def _old_seeds(self) -> dict:
        path = self.project.path(self.entry.seeds)
        if path is None or not path.is_file():
            return {}
        try:
            return read_seed_labels(path)
        except ArmcapError as err:
            log.warning("seeds of %s not used: %s", self.trial_id, err)
            return {}

    def _track_settings(self) -> TrackSettings:
        d = self.meta.get("track_settings") or self.project.settings.get("track_settings")
        if d:
            try:
                return TrackSettings.from_dict(dict(d))
            except ArmcapError as err:
                log.warning("tracking settings ignored (%s)", err)
        from app.core.pipeline.runner import track_settings
        return track_settings("assign", self.entry.every)

    def _track_result(self, t: Tracks) -> TrackResult:
        F, M = t.status.shape
        return TrackResult(t.uv.copy(), t.status.astype(np.int8), np.asarray(t.confidence, float).copy(),
                           np.full((F, M, 2), np.nan), np.full((F, M), -1, np.int64),
                           np.asarray(t.frames, np.int64).copy(), self.track_settings)

    # ------------------------------------------------------------------ the store
    @property
    def cameras(self) -> list[int]:
        return self.store.cameras

    def labels(self, camera: int) -> L.LabelState:
        return self.store.labels(camera)

    @property
    def modified(self) -> bool:
        """The labels differ from the ones last loaded or saved."""
        return any(not self.store.labels(c).equals(self.saved[c]) for c in self.cameras)

    def attach(self, trial: LoadedTrial) -> None:
        """The same trial opened again: its results take the session's labels (unsaved edits survive)."""
        self.trial = trial
        if trial.results is not None:
            self.folder = self.project.path(self.entry.results)
            self._read_record()                  # processed again since: its own pairing
        if trial.results is not None and not self.from_scratch:
            for c in self.cameras:
                self._put_tracks(c)
            self.recompute()

    # ------------------------------------------------------------------ detections
    def sample_detections(self, camera: int) -> list:
        """``F`` detections ``(N_i, 2)`` px of camera ``camera``'s samples (empty where not detected yet)."""
        cache = self._dets.get(camera, {})
        return [cache.get(int(f), _EMPTY) for f in self.store.labels(camera).track.frames]

    def has_detections(self, camera: int, own_frame: int) -> bool:
        return int(own_frame) in self._dets.get(camera, {})

    def add_detections(self, camera: int, found: dict) -> None:
        """Cache ``{own_frame: (N, 2) px}`` of ``camera`` (GUI thread)."""
        self._dets.setdefault(camera, {}).update({int(f): np.asarray(uv, float).reshape(-1, 2)
                                                  for f, uv in found.items()})

    def detect_image(self, camera: int, own_frame: int, image) -> np.ndarray:
        """The detections of one frame (cached): the trial's settings on ``image``."""
        cache = self._dets.setdefault(camera, {})
        f = int(own_frame)
        if f not in cache:
            cache[f] = detect(image, self.detect_settings[camera]).as_uv()
        return cache[f]

    def frame_detections(self, camera: int, own_frame: int) -> np.ndarray:
        """The detections of camera ``camera``'s own frame (cached; detected from its video here when not)."""
        f = int(own_frame)
        if f not in self._dets.get(camera, {}):
            self.add_detections(camera, self.detect_frames(camera, [f]))
        return self._dets[camera][f]

    def frames_to_detect(self, camera: int, start: int, stop: int) -> list[int]:
        """Own frames of samples ``start..stop-1`` with no detections cached."""
        frames = self.store.labels(camera).track.frames[max(0, start):stop]
        cache = self._dets.get(camera, {})
        return [int(f) for f in frames if int(f) not in cache]

    def retrack_range(self, camera: int, i: int, direction: int) -> tuple[int, int]:
        """The samples a re-track from sample ``i`` reads detections of."""
        F = self.store.labels(camera).n_samples
        return (i, F) if direction > 0 else (0, i + 1)

    def detect_frames(self, camera: int, frames, progress=None, should_stop=None) -> dict:
        """Decode and detect own ``frames`` of ``camera`` with its own video source (any thread);
        returns ``{frame: (N, 2)}`` - pass it to :meth:`add_detections` on the GUI thread."""
        from app.core.video.source import open_video
        out = {}
        src = open_video(self.trial.videos[camera])
        try:
            for k, f in enumerate(frames):
                if should_stop is not None and should_stop():
                    break
                out[int(f)] = detect(src.frame(int(f)), self.detect_settings[camera]).as_uv()
                if progress is not None:
                    progress(k + 1, len(frames))
        finally:
            src.close()
        return out

    def ensure_detections(self, camera: int, start: int = 0, stop: int | None = None) -> None:
        """Detect (here, now) every sample of ``start..stop-1`` not cached yet."""
        n = self.store.labels(camera).n_samples
        todo = self.frames_to_detect(camera, start, n if stop is None else stop)
        if todo:
            self.add_detections(camera, self.detect_frames(camera, todo))

    # ------------------------------------------------------------------ 3-D and angles
    def _put_tracks(self, camera: int) -> None:
        res = self.trial.results
        if res is None:
            return
        tr = self.store.labels(camera).track
        while len(res.tracks) <= camera:
            res.tracks.append(None)
        res.tracks[camera] = Tracks(tr.frames.copy(), tr.uv.copy(), tr.status.copy(), int(self.offsets[camera]),
                                    tr.confidence.copy(), ratio=self.ratios[camera])

    def _changed(self, camera: int) -> None:
        if self.trial.results is not None and not self.from_scratch:
            self._put_tracks(camera)
            self.recompute()
        else:
            self.recomputed.emit()

    def _arrays(self):
        res = self.trial.results
        if res is None:
            return None
        return tuple(a.copy() for a in (res.xyz, res.residual, res.angles, res.filled))

    def recompute(self) -> E.Recomputed | None:
        """The trial's 3-D points and angles from the current labels (None without every calibration).
        Labels equal to the saved ones give back the saved results as they were read."""
        res = self.trial.results
        if res is None or self.from_scratch:
            return None
        if self._base is not None and not self.modified:
            res.set_arrays(res.frames, *(a.copy() for a in self._base))
            self.last = None
            self.recomputed.emit()
            return None
        cals = self.trial.calibrations
        if len(cals) < self.n_cameras or any(c is None for c in cals[:self.n_cameras]):
            self.message.emit("no 3-D points: a camera of this trial has no calibration")
            self.last = None
            self.recomputed.emit()
            return None
        tracks = [self.store.labels(c).track if c in self.cameras else None for c in range(self.n_cameras)]
        spec = E.trial_spec_of(self.meta, self.n_cameras, tracks_m(tracks), res.columns)
        spec = replace(spec, m_ratio=float(self.meta.get("m_ratio") or res.m_ratio),
                       convention=str(self.meta.get("convention") or res.convention))
        out = E.recompute(res.frames, tracks, self.offsets, cals[:self.n_cameras], spec.m_ratio, spec.convention,
                          spec.standard_offset_deg, ratios=self.ratios, spec=spec)
        saved = self.saved_record()
        if saved is not None:                  # the points the edit did not touch stay as saved, exactly
            before = [self.saved[c].track if c in self.saved else None for c in range(self.n_cameras)]
            changed = E.changed_points(res.frames, before, tracks, self.offsets, self.ratios)
            if self._stale is None:            # saved points that are not those of the saved tracks
                base = E.recompute(res.frames, before, self.offsets, cals[:self.n_cameras], spec.m_ratio,
                                   spec.convention, spec.standard_offset_deg, ratios=self.ratios, spec=spec)
                self._stale = E.stale_points(saved, base)
            out = E.merge_edit(saved, out, changed | self._stale, spec)
        res.set_arrays(res.frames, out.rec.xyz, out.rec.residual_px, out.angles.values, out.filled)
        self.last = out
        self.recomputed.emit()
        return out

    def saved_record(self) -> E.Recomputed | None:
        """The trial's files as saved (the base an edit is merged into), read once; None when they
        cannot be read or do not match the samples shown."""
        if self._saved_record is None and self.folder is not None and self.trial.results is not None:
            try:
                rec = E.read_saved(self.folder, self.n_cameras)
            except (ArmcapError, OSError, ValueError) as err:
                log.warning("%s: saved results not read (%s); the edit recomputes every point", self.trial_id, err)
                return None
            if rec.rec.xyz.shape[:2] == self.trial.results.xyz.shape[:2]:
                self._saved_record = rec
        return self._saved_record

    # ------------------------------------------------------------------ saving
    def save(self, root: Path | None = None) -> list[Path]:
        """Write the labels (see the module doc); returns the files or folders written (none if unchanged)."""
        if not self.modified:
            return []
        if self.from_scratch:
            written = [self._save_seeds(root)]
        else:
            written = [self._save_folder()]
        self.saved = {c: self.store.labels(c).copy() for c in self.cameras}
        self._base = self._arrays()
        if self.last is not None:
            self._saved_record = self.last         # what was just written: the base of the next edit
            self._stale = np.zeros(self.last.rec.xyz.shape[:2], bool)
        self.project.refresh_state(self.entry)
        return written

    def _save_folder(self) -> Path:
        res = self.trial.results
        tracks = [self._to_write(c) if c in self.cameras else None for c in range(self.n_cameras)]
        st = np.concatenate([t.status.ravel() for t in tracks if t is not None])
        points = self._edited_points(tracks)
        note = {"edited_points": sum(len(v) for v in points.values()),
                "filled_points": int(np.sum(st == PointStatus.FILLED)),
                "hidden_points": int(np.sum(st == PointStatus.HIDDEN)),
                "points": points}
        out = self.last if self.last is not None else self.recompute()
        vids = [str(v) for v in self.trial.videos]
        if out is None:                                   # no calibration: the 2-D tracks only
            from app.core.formats.results import write_tracks
            for c, t in enumerate(tracks):
                if t is not None:
                    write_tracks(self.folder / f"camera{c + 1}_tracks.csv", c + 1, t.frames, t.uv, t.status,
                                 t.confidence, vids[c], offset=int(self.offsets[c]), ratio=float(self.ratios[c]))
            return self.folder
        path = E.write_edited_trial(self.folder, res.frames, res.fps, tracks, out, self.meta, vids, note)
        self.meta = _meta(self.folder)
        log.info("edited labels of %s written to %s (%s)", self.trial_id, path, note)
        return path

    def _edited_points(self, tracks) -> dict[str, list[list[int]]]:
        """Per camera (``"camera1"``, ...) the ``[own frame, marker]`` (marker from 1) of every point the
        operator changed since the trial was processed - placed, moved, deleted, hidden, swapped or
        re-tracked (gap fills are counted as ``filled_points``): the points of earlier saves (trial.json
        ``edited.points``) and those that differ from the labels last saved."""
        old = ((self.meta.get("edited") or {}).get("points") or {}) if isinstance(self.meta.get("edited"), dict) \
            else {}
        out = {}
        for c, t in enumerate(tracks):
            key = f"camera{c + 1}"
            pts = {(int(f), int(m)) for f, m in old.get(key, [])}
            prev = self.saved.get(c)
            if t is not None and prev is not None:
                p = prev.track.copy()
                p.status[prev.hidden & ~np.isfinite(p.uv).all(axis=2)] = PointStatus.HIDDEN
                rows = {int(f): i for i, f in enumerate(p.frames)}
                for i, f in enumerate(t.frames):
                    k = rows.get(int(f))
                    for m in range(t.n_markers):
                        if t.status[i, m] == PointStatus.FILLED:
                            continue
                        same = k is not None and p.status[k, m] == t.status[i, m] and \
                            np.array_equal(p.uv[k, m], t.uv[i, m], equal_nan=True)
                        if not same:
                            pts.add((int(f), m + 1))
            if pts:
                out[key] = [list(x) for x in sorted(pts)]
        return out

    def _to_write(self, camera: int) -> TrackResult:
        """Camera's track as it is written: its hidden marks with status ``hidden``."""
        st = self.store.labels(camera)
        tr = st.track.copy()
        tr.status[st.hidden & ~np.isfinite(tr.uv).all(axis=2)] = PointStatus.HIDDEN
        return tr

    def seeds(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per camera ``(frames (2,), uv (2, M, 2))`` of the first two samples."""
        out = []
        for c in range(self.n_cameras):
            if c not in self.cameras:
                out.append((np.zeros(0, np.int64), np.zeros((0, 7, 2))))
                continue
            tr = self.store.labels(c).track
            out.append((tr.frames[:L.SEED_SAMPLES], tr.uv[:L.SEED_SAMPLES]))
        return out

    def seeds_path(self, root: Path | None = None) -> Path:
        if self.entry.seeds:
            return self.project.path(self.entry.seeds)
        base = Path(root) if root is not None else (self.project.root or Path.cwd())
        return base / SEEDS_FOLDER / Path(*self.trial_id.split("/")) / "seeds.csv"

    def _save_seeds(self, root: Path | None) -> Path:
        path = self.seeds_path(root)
        path.parent.mkdir(parents=True, exist_ok=True)
        E.write_seeds(path, self.seeds())
        self._write_auto_record(path.parent)
        self.entry.seeds = self.project.store_path(path)
        log.info("seeds of %s written to %s", self.trial_id, path)
        return path

    def auto_record(self) -> dict | None:
        """The record of the automatic identification last accepted into the seeds, with the markers the
        operator labelled instead per camera; None when no seed label is the identification's."""
        from app.workbench.auto_labels import auto_points
        if not self.accepted_proposals:
            return None
        p = self.accepted_proposals[-1]
        operator, any_auto = {}, False
        for c in self.cameras:
            st = self.store.labels(c)
            auto = auto_points(st, p, c)[:L.SEED_SAMPLES]
            labelled = np.isfinite(st.track.uv[:L.SEED_SAMPLES]).all(axis=2)
            any_auto |= bool(auto.any())
            operator[c] = [m for m in range(st.n_markers) if (labelled[:, m] & ~auto[:, m]).any()]
        return p.record(operator) if any_auto else None

    def _write_auto_record(self, folder: Path) -> None:
        """Beside the seeds, the record of the automatic identification accepted into them (their labels
        are ``auto``; :mod:`app.workbench.auto_labels`), or no record when the operator labelled them."""
        from app.core.files.atomic import atomic_write_text
        from app.workbench.auto_labels import RECORD
        rec, record = folder / RECORD, self.auto_record()
        if record is not None:
            atomic_write_text(rec, json.dumps(record, indent=1) + "\n")
        elif rec.is_file():
            rec.unlink()

    def seeds_complete(self) -> bool:
        return all(L.next_to_label(self.store.labels(c)) is None for c in self.cameras) and bool(self.cameras)


__all__ = ["TrialLabels", "SessionStore", "new_trial_grid", "trial_detect_settings", "read_seed_labels"]
