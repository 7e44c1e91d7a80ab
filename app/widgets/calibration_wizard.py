"""Calibration wizard for one camera (SPEC §2): image -> markers -> control points -> assignment -> solve -> save.

Pages:

1. **Source** - the camera, and its calibration image: a still (PNG/TIFF/JPEG)
   or one frame of a video (:func:`app.core.video.source.open_video`).
2. **Markers** - threshold with a live preview of what counts as marker, size
   (min/max area, px) and roundness gates, and the background the threshold
   is measured from (the global grey level, or the local background for
   grey, unevenly lit scenes); detected markers drawn with their centroids.
3. **Control points** - names and X, Y, Z typed in or imported from CSV, with
   the units (required) and the frame size; cells are checked as typed.
4. **Assignment** - select a row, click its marker; or import approximate
   positions (``name,u_px,v_px``) matched one-to-one to the detections; when
   the current detection leaves a guess without a marker, the settings
   suggested from the guesses are tried (as ``armcap calibrate --image``
   does) and shown on page 2, else the reason names the setting to change.
5. **Solve** - DLT-11 or with distortion terms; Solve stays disabled, with
   the reason shown, until the set is valid.  Residuals, RMS, leave-one-out
   with the worst point highlighted, reprojected points over the image,
   camera position and orientation (text and a top view), warnings.
6. **Save** - the Calibration JSON (image size and date recorded).

The units given for a control-point file whose header names none are
remembered by the file's content (SHA-256): every wizard of the run, and
with a study open the study's record (``control_point_units``), so the
next camera calibrated from the same file is not asked again; a changed
file is asked again.

Pages 1-2 live in :mod:`app.widgets.calibration_image`, pages 3-4 in
:mod:`app.widgets.control_points` (with the table model), pages 5-6 in
:mod:`app.widgets.calibration_result`.

The numbers are the engine's: detection by :func:`app.core.detect.blobs.detect`
with the same settings as ``armcap calibrate --image`` by default, the
solve by :func:`app.core.calib.calibration.calibrate` on the same arrays - so the
wizard and the CLI agree exactly for the same input.  Every table edit is an
undoable :class:`~app.workbench.commands.ChangeCalibrationPoint` on the undo
stack given (or the wizard's own).  Dialogs only ask for file names; every
action has a method that runs headless (``load_still``, ``set_threshold``,
``import_control_points``, ``import_guesses``, ``assign``, ``solve``,
``save``).
"""
from __future__ import annotations

from pathlib import Path
from typing import ClassVar

import numpy as np
from PySide6.QtCore import Signal
from PySide6.QtGui import QUndoStack
from PySide6.QtWidgets import QWizard

from app.core.calib.calibration import Calibration, calibrate
from app.core.detect.blobs import detect
from app.core.detect.control_points import auto_threshold, load_grey, match_guesses
from app.core.detect.settings import Detections, DetectSettings
from app.core.errors import ArmcapError
from app.core.files.tables import UNIT_TO_MM, read_pixels
from app.widgets.calibration_image import SourcePage, ThresholdPage
from app.widgets.calibration_result import SavePage, SolvePage
from app.widgets.control_points import BAD_STYLE, OK_STYLE, AssignPage, ControlPointModel, PointsPage

#: Detection defaults of ``armcap calibrate --image`` (calib_image.find_control_markers).
CLI_MAX_AREA = 20000.0
#: The study record's key for the units given for control-point files: {stored path: {"units", "sha256"}}.
UNITS_RECORD_KEY = "control_point_units"


def file_sha256(path) -> str:
    """The SHA-256 of a (small) file's bytes, hex."""
    import hashlib
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


# --------------------------------------------------------------------------- the wizard
class QtCalibrationWizard(QWizard):
    """One camera's calibration, step by step.

    Signals: ``calibrationSolved(Calibration)``, ``calibrationSaved(Calibration, str path)``,
    ``calibrationAccepted(Calibration)`` (Finish) - the project receives the
    result from these (or from ``on_save(cal)``, called at Finish).
    ``stack``: the QUndoStack for control-point edits (the wizard's own if None).
    ``trial_video_size`` / ``trial_date``: when the calibration is made for
    a given trial, the save page warns about another image size or day.
    ``folder``: where file dialogs start (default: the host window's study folder).  In a
    workbench window with a trial open (``from_host``), the wizard starts prefilled from the
    trial: its session's calibration image, else one found beside its videos, the study's
    control points and guesses (:meth:`prefill_from_trial`; another camera chosen: its image).
    """

    calibrationSolved = Signal(object)
    calibrationSaved = Signal(object, str)
    calibrationAccepted = Signal(object)

    #: Units given in this run for control-point files without units in their header, by SHA-256.
    units_given: ClassVar[dict[str, str]] = {}

    PAGES = ("source", "markers", "points", "assign", "solve", "save")

    def __init__(self, cameras=("camera 1", "camera 2"), stack: QUndoStack | None = None, on_save=None,
                 trial_video_size=None, trial_date=None, folder=None, from_host: bool = True, parent=None):
        super().__init__(parent)
        self.setWindowTitle("Calibration wizard")
        self.setWizardStyle(QWizard.WizardStyle.ClassicStyle)
        self.setOption(QWizard.WizardOption.NoBackButtonOnStartPage, True)
        self.setOption(QWizard.WizardOption.HaveFinishButtonOnEarlyPages, False)
        self.cameras = list(cameras)
        self.stack = stack if stack is not None else QUndoStack(self)
        self.on_save = on_save
        self.trial_video_size, self.trial_date = trial_video_size, trial_date
        self.folder = None if folder is None else Path(folder)      # where file dialogs start (the project)
        self.image: np.ndarray | None = None
        self.image_source = ""
        self.detect_settings = DetectSettings(max_area=CLI_MAX_AREA)
        self.suggestion = ""            # the explanation when import_guesses applied suggested settings
        self.detections: Detections | None = None
        self.calibration: Calibration | None = None
        self.saved_path: str | None = None
        self.control_points_path: str | None = None
        self.control_points_sha256: str | None = None   # of a control-point file whose header names no units
        self.units_remembered: tuple[str, str] | None = None   # (units, file name) applied from an earlier answer
        self._solved_inputs = None
        self.points = ControlPointModel(self.stack, self)
        self.points.checked.connect(lambda _c: self.remember_units())
        self.source_page, self.threshold_page = SourcePage(self), ThresholdPage(self)
        self.points_page, self.assign_page = PointsPage(self), AssignPage(self)
        self.solve_page, self.save_page = SolvePage(self), SavePage(self)
        for p in (self.source_page, self.threshold_page, self.points_page, self.assign_page, self.solve_page,
                  self.save_page):
            self.addPage(p)
        self.addActions([self.stack.createUndoAction(self), self.stack.createRedoAction(self)])
        for a, keys in zip(self.actions(), ("Ctrl+Z", "Ctrl+Shift+Z")):
            a.setShortcut(keys)
        self.resize(1100, 760)
        self._prefilled: str | None = None              # the image source the last prefill chose
        host = getattr(parent, "state", None)
        if host is not None and getattr(host, "project", None) is not None:
            if self.folder is None and host.project.root is not None:
                self.folder = Path(host.project.root)
            if from_host and getattr(host, "trial", None) is not None:
                self.prefill_from_trial(host.project, host.trial.entry, 0)
                self.source_page.camera.currentTextChanged.connect(
                    lambda t: self._camera_changed(host.project, host.trial,
                                                   self.cameras.index(t) if t in self.cameras else -1))
                if host.trial.entry.session:
                    self.calibrationSaved.connect(
                        lambda cal, path, pr=host.project, e=host.trial.entry: self._to_session(pr, e, cal, path))

    def start_dir(self, current: str = "") -> str:
        """Where a file dialog starts: the folder of ``current`` when it has one, else the project folder."""
        if current and Path(current).parent.is_dir() and str(Path(current).parent) not in ("", "."):
            return str(Path(current) if Path(current).is_dir() else Path(current).parent)
        return str(self.folder) if self.folder is not None else ""

    def prefill(self, camera: str | None = None, source=None, frame: int = 0, control_points=None,
                guesses=None, save_to=None) -> list[str]:
        """Fill the wizard from a study: the camera, its calibration image (a still, or ``frame`` of a video),
        the control points and approximate positions (CSV paths) and where to save.  Each part that
        cannot be used is skipped and its reason returned (shown on the page it belongs to)."""
        problems: list[str] = []
        if camera:
            self.set_camera(camera)
        if source:
            src = Path(source)
            try:
                if src.suffix.lower() in (".png", ".tif", ".tiff", ".jpg", ".jpeg", ".bmp", ".pgm"):
                    self.load_still(src)
                else:
                    self.load_video_frame(src, int(frame or 0))
            except (ArmcapError, OSError) as err:
                problems.append(str(err))
                self.source_page.path.setText(str(src))
                self.source_page.info.setText(str(err))
                self.source_page.info.setStyleSheet(BAD_STYLE)
        if control_points and not self.import_control_points(control_points):
            problems.append(self.points_page.status.text())
        if guesses and self.image is not None and self.points.rows and not self.import_guesses(guesses):
            problems.append(self.assign_page.status.text())
        if save_to:
            self.save_page.path.setText(str(save_to))
        return problems

    def prefill_from_trial(self, project, entry, camera: int) -> list[str]:
        """Prefill for ``camera`` (0-based) of an open trial (its session's calibration image, else one
        found beside its videos; the study's control points and guesses); returns the problems."""
        from app.workbench.study_view import trial_prefill
        try:
            pre = trial_prefill(project, entry, camera)
        except Exception as err:  # noqa: BLE001 - a prefill must never stop the wizard
            return [f"nothing prefilled: {err}"]
        problems = self.prefill(None, pre.source, pre.frame, None if self.points.rows else pre.control_points,
                                pre.guesses, pre.save_to)
        self._prefilled = pre.source
        if pre.note and self.image is not None:
            self.source_page.info.setText(f"{pre.note}\n{self.source_page.info.text()}")
        return problems

    def _to_session(self, project, entry, cal, path: str) -> None:
        """A calibration saved for a trial of a session becomes the session's for that camera (its trials
        use their session's calibrations); the host's browser and unsaved flag follow."""
        from app.workbench.study_view import record_session_calibration
        name = self.camera_name
        if name not in self.cameras or project is None:
            return
        sp = self.source_page
        record_session_calibration(project, entry.session, self.cameras.index(name), path, cal.image_size,
                                   source=sp.path.text().strip() or None,
                                   frame=sp.frame.value() if sp.video.isChecked() else None,
                                   control_points=self.control_points_path)
        host = self.parent()
        if hasattr(host, "state"):
            host.state.mark_dirty()
            if getattr(host, "browser", None) is not None:
                host.browser.refresh()
            host.statusBar().showMessage(f"session {entry.session}, {name}: calibrated with {Path(path).name} "
                                         "(used by every trial of the session)", 15000)

    def _camera_changed(self, project, trial, index: int) -> None:
        """Another camera chosen: its prefilled image, unless the operator chose one himself."""
        if trial is None or index < 0 or self.source_page.path.text().strip() != (self._prefilled or ""):
            return
        self.prefill_from_trial(project, trial.entry, index)

    # ------------------------------------------------------------ 1. image
    @property
    def camera_name(self) -> str:
        return self.source_page.camera.currentText().strip()

    def set_camera(self, name: str) -> None:
        self.source_page.camera.setCurrentText(name)

    def set_image(self, img, source: str = "image") -> None:
        """Use grey ``img (H, W)`` uint8 as the calibration image; the threshold starts at Otsu's."""
        img = np.asarray(img)
        if img.ndim != 2 or img.dtype != np.uint8:
            raise ArmcapError(f"the calibration image must be grey 8-bit (H, W), got {img.dtype} {img.shape}")
        self.image, self.image_source = img, source
        self.source_page.show_image()
        self.set_detect_settings(threshold=auto_threshold(img))

    def load_still(self, path) -> None:
        self.set_image(load_grey(path), str(path))
        self.source_page.still.setChecked(True)
        self.source_page.path.setText(str(path))

    def load_video_frame(self, path, frame: int = 0) -> None:
        from app.core.video.source import open_video
        with open_video(path) as src:
            n = len(src)
            if not 0 <= frame < n:
                raise ArmcapError(f"{path}: frame {frame} is outside 0..{n - 1}")
            img = np.array(src.frame(frame))
        sp = self.source_page
        sp.video.setChecked(True)
        sp.frame.blockSignals(True)
        sp.frame.setRange(0, n - 1)
        sp.frame.setValue(frame)
        sp.frame.blockSignals(False)
        sp.path.setText(str(path))
        self.set_image(img, f"{path} frame {frame}")

    # ------------------------------------------------------------ 2. markers
    def set_threshold(self, t: int) -> None:
        self.set_detect_settings(threshold=int(t))

    def set_detect_settings(self, **changes) -> None:
        d = self.detect_settings.to_dict()
        d.update(changes)
        try:
            s = DetectSettings.from_dict(d)
        except ArmcapError as err:
            self.threshold_page.count.setText(str(err))
            return
        self.detect_settings = s
        self.detections = detect(self.image, s) if self.image is not None else None
        self.points.set_detections(self.detections.as_uv() if self.detections is not None else None)
        self.threshold_page.show_detections()

    # ------------------------------------------------------------ 3. control points
    def import_control_points(self, path) -> bool:
        """Rows from a control-point CSV; a header without units takes the units given for the same
        file before (:meth:`remembered_units`) unless units are chosen already."""
        try:
            header_units = self.points.import_csv(path)
            digest = None if header_units else file_sha256(path)
        except (ArmcapError, OSError) as err:
            self.points_page.status.setText(str(err))
            self.points_page.status.setStyleSheet(BAD_STYLE)
            return False
        self.control_points_path = str(path)           # a study keeps it as its control points
        self.control_points_sha256 = digest
        self.units_remembered = None
        if digest is not None and self.points.units is None:
            units = self.remembered_units(digest)
            if units is not None:
                self.units_remembered = (units, Path(path).name)
                self.points.set_units(units)
        self.remember_units()
        return True

    def _study(self):
        """The host window's study (None without one)."""
        return getattr(getattr(self.parent(), "state", None), "project", None)

    def remembered_units(self, digest: str) -> str | None:
        """The units given before for the control-point file of SHA-256 ``digest``: the study's
        record, else this run's answers; None when never given."""
        study = self._study()
        record = study.extra.get(UNITS_RECORD_KEY) if study is not None else None
        for v in (record or {}).values() if isinstance(record, dict) else ():
            if isinstance(v, dict) and v.get("sha256") == digest and v.get("units") in UNIT_TO_MM:
                return str(v["units"])
        return self.units_given.get(digest)

    def remember_units(self) -> None:
        """Keep the units of the current control-point file (one whose header names none) for the next
        wizard: in this run's answers and, with a study open, in its record."""
        units, digest, path = self.points.units, self.control_points_sha256, self.control_points_path
        if units is None or digest is None or path is None:
            return
        self.units_given[digest] = units
        study = self._study()
        if study is not None:
            record = study.extra.get(UNITS_RECORD_KEY)
            if not isinstance(record, dict):
                record = study.extra[UNITS_RECORD_KEY] = {}
            record[study.store_path(path)] = {"units": units, "sha256": digest}

    # ------------------------------------------------------------ 4. assignment
    def assign(self, row: int, det_index: int | None) -> None:
        """Row ``row`` <- detection ``det_index`` (None = unassign)."""
        self.points.assign(row, None if det_index is None else self.detections.as_uv()[det_index])

    def assign_at(self, row: int, u: float, v: float, radius_px: float = 25.0) -> bool:
        from app.core.ident.labels import snap
        uv = self.detections.as_uv() if self.detections is not None else np.zeros((0, 2))
        j, p = snap((u, v), uv, radius_px)
        if j is None:
            self.assign_page.status.setText("no detected marker there (click on a circle)")
            self.assign_page.status.setStyleSheet(BAD_STYLE)
            return False
        self.points.assign(row, p)
        return True

    def import_guesses(self, path) -> bool:
        """Assign every named point to the detection nearest its guessed pixel (one-to-one, gated)."""
        self.suggestion = ""
        try:
            names, guess = read_pixels(path)
            rows = self.points.rows
            have = [r.name.strip() for r in rows]
            unknown = [n for n in names if n not in have]
            if unknown:
                raise ArmcapError(f"{path}: point(s) {', '.join(unknown)} are not in the control-point table")
            uv = self._match_or_suggest(names, guess, str(path))
        except ArmcapError as err:
            self.assign_page.status.setText(str(err))
            self.assign_page.status.setStyleSheet(BAD_STYLE)
            return False
        self.stack.beginMacro(f"Assign {len(names)} points from {Path(path).name}")
        try:
            for n, p in zip(names, uv):
                self.points.assign(have.index(n), p)
        finally:
            self.stack.endMacro()
        if self.suggestion:
            self.assign_page.status.setText("detection settings suggested from the guesses (see page 2): "
                                            + self.suggestion.splitlines()[-1])
            self.assign_page.status.setStyleSheet(OK_STYLE)
        return True

    def _match_or_suggest(self, names, guess, source: str):
        """Detections matched to the guesses; when some guess has none, the settings
        suggested from the guesses (applied when they take every guess), else
        an error naming the cause and the setting to change."""
        from app.core.detect.suggest import advice_for_points, settings_as_options, suggest_detection
        s = self.detect_settings
        found = self.detections.as_uv() if self.detections is not None else np.zeros((0, 2))
        try:
            return match_guesses(names, guess, found, source=source,
                                 advise=lambda idx: advice_for_points(self.image, [names[i] for i in idx],
                                                                      guess[idx], s, 25.0))
        except ArmcapError as err:
            if self.image is None:
                raise
            sug, why = suggest_detection(self.image, guess, base=s)
            try:
                uv = match_guesses(names, guess, detect(self.image, sug).as_uv(), source=source)
            except ArmcapError:
                raise ArmcapError(f"{err}; suggested from the guesses: {settings_as_options(sug)}") from None
            self.set_detect_settings(**{k: getattr(sug, k) for k in ("threshold", "min_area", "max_area",
                                                                     "min_roundness", "background", "background_px")})
            self.suggestion = why
            return uv

    # ------------------------------------------------------------ 5. solve
    def _inputs(self):
        c = self.points.check
        model, terms = self.solve_page.solver()
        return (tuple(c.names), c.xyz_mm.tobytes(), c.uv.tobytes(), model, terms,
                None if self.image is None else self.image.shape)

    @property
    def calibration_current(self) -> bool:
        return self.calibration is not None and self._solved_inputs == self._inputs()

    def solve(self) -> Calibration | None:
        """Solve with the model chosen on the solve page; None (reason shown) when the set is not valid."""
        sp = self.solve_page
        sp.update_state()
        if not sp.solve_button.isEnabled():
            return None
        c = self.points.check
        model, terms = sp.solver()
        try:
            cal = calibrate(c.names, c.xyz_mm, c.uv, model=model, terms=terms,
                            image_size=(self.image.shape[1], self.image.shape[0]), units="mm",
                            camera_name=self.camera_name)
        except ArmcapError as err:
            sp.reason.setText(f"Cannot solve: {err}")
            sp.reason.setVisible(True)
            return None
        self.calibration, self._solved_inputs = cal, self._inputs()
        sp.show_result(cal)
        self.calibrationSolved.emit(cal)
        return cal

    # ------------------------------------------------------------ 6. save
    def save(self, path) -> Path:
        if self.calibration is None or not self.calibration_current:
            raise ArmcapError("solve the calibration first (the inputs changed since the last solve)")
        self.calibration.camera_name = self.camera_name or self.calibration.camera_name
        path = Path(path)
        self.calibration.save(path)
        self.saved_path = str(path)
        self.save_page.info.setText(f"written: {path}")
        self.save_page.info.setStyleSheet(OK_STYLE)
        self.calibrationSaved.emit(self.calibration, str(path))
        return path

    def accept(self) -> None:
        if self.calibration is not None:
            p = self.save_page.path.text().strip()
            if p and self.saved_path != p:
                self.save(p)
            if self.on_save is not None:
                self.on_save(self.calibration)
            self.calibrationAccepted.emit(self.calibration)
        super().accept()

    def show_page(self, name: str) -> None:
        """Go to page ``name`` (one of PAGES) - for a host restoring a session, and for tests."""
        target = self.PAGES.index(name)
        if self.currentId() < 0:
            self.restart()
        while self.currentId() < target and self.currentPage().isComplete():
            self.next()
        while self.currentId() > target:
            self.back()


__all__ = ["QtCalibrationWizard", "ControlPointModel"]
