"""Calibration wizard for one camera (SPEC §2): image -> markers -> control points -> assignment -> solve -> save.

Pages:

1. **Source** - the camera, and its calibration image: a still (PNG/TIFF/JPEG)
   or one frame of a video (:func:`app.core.video.open_video`).
2. **Markers** - threshold with a live preview of what counts as marker, size
   and roundness gates; detected markers drawn with their centroids.
3. **Control points** - names and X, Y, Z typed in or imported from CSV, with
   the units (required) and the frame size; cells are checked as typed.
4. **Assignment** - select a row, click its marker; or import approximate
   positions (``name,u_px,v_px``) matched one-to-one to the detections.
5. **Solve** - DLT-11 or with distortion terms; Solve stays disabled, with
   the reason shown, until the set is valid.  Residuals, RMS, leave-one-out
   with the worst point highlighted, reprojected points over the image,
   camera position and orientation (text and a top view), warnings.
6. **Save** - the Calibration JSON (image size and date recorded).

The numbers are the engine's: detection by :func:`app.core.detect.detect`
with the same settings as ``armcap calibrate --image`` by default, the
solve by :func:`app.core.calibration.calibrate` on the same arrays - so the
wizard and the CLI agree exactly for the same input.  Every table edit is an
undoable :class:`~app.workbench.commands.ChangeCalibrationPoint` on the undo
stack given (or the wizard's own).  Dialogs only ask for file names; every
action has a method that runs headless (``load_still``, ``set_threshold``,
``import_control_points``, ``import_guesses``, ``assign``, ``solve``,
``save``).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QColor, QUndoStack
from PySide6.QtWidgets import (QAbstractItemView, QButtonGroup, QCheckBox, QComboBox, QDoubleSpinBox,
                               QFileDialog, QFormLayout, QGridLayout, QHBoxLayout, QHeaderView, QLabel,
                               QLineEdit, QPushButton, QRadioButton, QSpinBox, QSplitter, QTableView,
                               QTableWidget, QTableWidgetItem, QVBoxLayout, QWidget, QWizard, QWizardPage)
from superqt import QLabeledSlider

from app.core.calib_check import calibration_warnings_for_trial
from app.core.calib_image import auto_threshold, load_grey, match_guesses
from app.core.calibration import Calibration, calibrate
from app.core.detect import DetectSettings, Detections, detect
from app.core.distortion import ALL_TERMS
from app.core.errors import ArmcapError
from app.core.io.tables import UNIT_TO_MM, read_pixels
from app.widgets.qt_control_points import ControlPointModel, ImageView

#: Detection defaults of ``armcap calibrate --image`` (calib_image.find_control_markers).
CLI_MAX_AREA = 20000.0
OK_STYLE, BAD_STYLE, WARN_STYLE = "color: #1a7f37;", "color: #b42318; font-weight: bold;", "color: #9a6700;"


def _label(text="", name=None, style=None) -> QLabel:
    w = QLabel(text)
    w.setWordWrap(True)
    w.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
    if name:
        w.setObjectName(name)
    if style:
        w.setStyleSheet(style)
    return w


def _detection_items(view: ImageView):
    """Blob outlines (data-sized circles) and centroid crosses added to ``view``."""
    blobs = pg.ScatterPlotItem(pxMode=False, pen=pg.mkPen("#42d4f4", width=1.5), brush=None, symbol="o")
    cents = pg.ScatterPlotItem(pxMode=True, symbol="+", size=9, pen=pg.mkPen("#ffe119", width=1.2))
    for z, it in ((3, blobs), (4, cents)):
        it.setZValue(z)
        view.viewbox.addItem(it)
    return blobs, cents


def _show_detections(blobs, cents, det: Detections | None) -> None:
    if det is None or not len(det):
        blobs.setData([])
        cents.setData([])
        return
    uv = det.as_uv()
    d = 2 * np.sqrt(np.maximum(det.area, 1) / np.pi) + 4
    blobs.setData(pos=uv, size=d, brush=pg.mkBrush(0, 0, 0, 0))
    cents.setData(pos=uv)


# --------------------------------------------------------------------------- page 1
class SourcePage(QWizardPage):
    def __init__(self, wiz: "QtCalibrationWizard"):
        super().__init__()
        self.wiz = wiz
        self.setTitle("Camera and calibration image")
        self.setSubTitle("Choose the camera and an image of the calibration frame: a still or a frame of a video.")
        self.camera = QComboBox(editable=True)
        self.camera.addItems(list(wiz.cameras))
        self.still = QRadioButton("still image (PNG, TIFF, JPEG)")
        self.video = QRadioButton("a frame of a video")
        self.still.setChecked(True)
        grp = QButtonGroup(self)
        grp.addButton(self.still)
        grp.addButton(self.video)
        self.path = QLineEdit()
        self.path.setPlaceholderText("calibration image or video")
        browse = QPushButton("Browse…")
        browse.clicked.connect(self._browse)
        self.path.editingFinished.connect(self._load)
        self.frame = QSpinBox()
        self.frame.setRange(0, 0)
        self.frame.setEnabled(False)
        self.frame.valueChanged.connect(self._load)
        self.video.toggled.connect(self.frame.setEnabled)
        self.info = _label(name="sourceInfo")
        self.view = ImageView()
        form = QFormLayout()
        form.addRow("camera", self.camera)
        row = QHBoxLayout()
        row.addWidget(self.still)
        row.addWidget(self.video)
        form.addRow("source", row)
        row = QHBoxLayout()
        row.addWidget(self.path, 1)
        row.addWidget(browse)
        form.addRow("file", row)
        form.addRow("video frame", self.frame)
        lay = QVBoxLayout(self)
        lay.addLayout(form)
        lay.addWidget(self.view, 1)
        lay.addWidget(self.info)

    def _browse(self) -> None:
        filt = "Images (*.png *.tif *.tiff *.jpg *.jpeg)" if self.still.isChecked() else "Videos (*.*)"
        path, _ = QFileDialog.getOpenFileName(self, "Calibration image", "", filt)
        if path:
            self.path.setText(path)
            self._load()

    def _load(self) -> None:
        p = self.path.text().strip()
        if not p:
            return
        try:
            if self.video.isChecked():
                self.wiz.load_video_frame(p, self.frame.value())
            else:
                self.wiz.load_still(p)
        except ArmcapError as err:
            self.info.setText(str(err))
            self.info.setStyleSheet(BAD_STYLE)

    def show_image(self) -> None:
        w = self.wiz
        self.view.set_image(w.image)
        if w.image is not None:
            self.info.setText(f"{w.image_source}: {w.image.shape[1]} × {w.image.shape[0]} px")
            self.info.setStyleSheet(OK_STYLE)
        self.completeChanged.emit()

    def isComplete(self) -> bool:
        return self.wiz.image is not None


# --------------------------------------------------------------------------- page 2
class ThresholdPage(QWizardPage):
    def __init__(self, wiz: "QtCalibrationWizard"):
        super().__init__()
        self.wiz = wiz
        self.setTitle("Find the control markers")
        self.setSubTitle("Red: pixels counted as marker.  Circles: the markers found, crosses: their centroids.")
        self.view = ImageView()
        self.mask_item = pg.ImageItem(axisOrder="row-major")
        self.mask_item.setPos(-0.5, -0.5)
        self.mask_item.setZValue(2)
        self.view.viewbox.addItem(self.mask_item)
        self.blobs, self.cents = _detection_items(self.view)
        self.threshold = QLabeledSlider(Qt.Orientation.Horizontal)
        self.threshold.setRange(0, 255)
        auto = QPushButton("Auto")
        auto.setToolTip("Otsu's threshold of this image")
        auto.clicked.connect(lambda: self.wiz.set_threshold(auto_threshold(self.wiz.image))
                             if self.wiz.image is not None else None)
        self.min_area, self.max_area, self.roundness = QDoubleSpinBox(), QDoubleSpinBox(), QDoubleSpinBox()
        for sb, hi, dec in ((self.min_area, 1e6, 0), (self.max_area, 1e7, 0), (self.roundness, 1.0, 2)):
            sb.setRange(0, hi)
            sb.setDecimals(dec)
        self.min_area.setSuffix(" px")
        self.max_area.setSuffix(" px")
        self.roundness.setSingleStep(0.05)
        self.count = _label(name="markerCount")
        self._sync_controls()
        for w in (self.threshold,):
            w.valueChanged.connect(self._changed)
        for w in (self.min_area, self.max_area, self.roundness):
            w.valueChanged.connect(self._changed)
        form = QFormLayout()
        row = QHBoxLayout()
        row.addWidget(self.threshold, 1)
        row.addWidget(auto)
        form.addRow("threshold (grey ≥)", row)
        row = QHBoxLayout()
        row.addWidget(QLabel("min"))
        row.addWidget(self.min_area)
        row.addWidget(QLabel("max"))
        row.addWidget(self.max_area)
        row.addWidget(QLabel("roundness ≥"))
        row.addWidget(self.roundness)
        form.addRow("marker size", row)
        lay = QVBoxLayout(self)
        lay.addWidget(self.view, 1)
        lay.addLayout(form)
        lay.addWidget(self.count)

    def _sync_controls(self) -> None:
        s = self.wiz.detect_settings
        for w, v in ((self.threshold, s.threshold), (self.min_area, s.min_area), (self.max_area, s.max_area),
                     (self.roundness, s.min_roundness)):
            w.blockSignals(True)
            w.setValue(v)
            w.blockSignals(False)

    def _changed(self, *_):
        self.wiz.set_detect_settings(threshold=int(self.threshold.value()), min_area=self.min_area.value(),
                                     max_area=self.max_area.value(), min_roundness=self.roundness.value())

    def show_detections(self) -> None:
        w = self.wiz
        self._sync_controls()
        self.view.set_image(w.image)
        if w.image is None:
            return
        rgba = np.zeros(w.image.shape + (4,), np.uint8)
        on = w.image >= w.detect_settings.threshold
        rgba[on] = (255, 60, 60, 110)
        self.mask_item.setImage(rgba, autoLevels=False, levels=(0, 255))
        _show_detections(self.blobs, self.cents, w.detections)
        n = len(w.detections) if w.detections is not None else 0
        rej = ", ".join(f"{v} {k}" for k, v in sorted((w.detections.rejected if w.detections is not None else {}).items()) if v)
        self.count.setText(f"{n} marker{'s' if n != 1 else ''} found" + (f" (rejected: {rej})" if rej else ""))
        self.count.setStyleSheet(OK_STYLE if n >= 6 else BAD_STYLE)
        self.completeChanged.emit()

    def isComplete(self) -> bool:
        return self.wiz.detections is not None and len(self.wiz.detections) > 0


# --------------------------------------------------------------------------- page 3
class PointsPage(QWizardPage):
    UNIT_CHOICES = ("choose units…", "mm", "cm", "m")

    def __init__(self, wiz: "QtCalibrationWizard"):
        super().__init__()
        self.wiz = wiz
        m = wiz.points
        self.setTitle("Control points")
        self.setSubTitle("The measured 3-D position of every control marker.  Decimal point, not comma; "
                         "an empty cell is missing, not 0.  Red: invalid, yellow: questioned (hover for why).")
        self.units = QComboBox()
        self.units.addItems(list(self.UNIT_CHOICES))
        self.units.currentIndexChanged.connect(self._units_chosen)
        self.frame_size = QDoubleSpinBox()
        self.frame_size.setRange(0.001, 1e6)
        self.frame_size.setDecimals(3)
        self.frame_size.editingFinished.connect(
            lambda: m.set_frame_size_mm(self.frame_size.value() * UNIT_TO_MM.get(m.units or "mm", 1.0)))
        self.table = QTableView()
        self.table.setModel(m)
        self.table.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeMode.Stretch)
        self.table.setColumnHidden(4, True)
        buttons = QHBoxLayout()
        for text, slot in (("Import CSV…", self._import), ("Add row", m.add_row),
                           ("Remove row", lambda: m.remove_rows({i.row() for i in
                                                                 self.table.selectionModel().selectedIndexes()}))):
            b = QPushButton(text)
            b.clicked.connect(slot)
            buttons.addWidget(b)
        buttons.addStretch(1)
        for act, text in ((wiz.stack.undo, "Undo"), (wiz.stack.redo, "Redo")):
            b = QPushButton(text)
            b.clicked.connect(act)
            buttons.addWidget(b)
        self.status = _label(name="pointsStatus")
        form = QFormLayout()
        row = QHBoxLayout()
        row.addWidget(self.units)
        row.addWidget(QLabel("calibration frame size"))
        row.addWidget(self.frame_size)
        row.addStretch(1)
        form.addRow("units of X, Y, Z", row)
        lay = QVBoxLayout(self)
        lay.addLayout(form)
        lay.addWidget(self.table, 1)
        lay.addLayout(buttons)
        lay.addWidget(self.status)
        m.checked.connect(self._on_check)
        self._on_check(m.check)

    def _units_chosen(self, i: int) -> None:
        units = self.UNIT_CHOICES[i] if i > 0 else None
        if units != self.wiz.points.units:
            self.wiz.points.set_units(units)

    def _import(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Control points", "", "CSV (*.csv *.txt)")
        if path:
            self.wiz.import_control_points(path)

    def _on_check(self, check) -> None:
        m = self.wiz.points
        self.units.blockSignals(True)
        self.units.setCurrentIndex(self.UNIT_CHOICES.index(m.units) if m.units else 0)
        self.units.blockSignals(False)
        self.frame_size.blockSignals(True)
        self.frame_size.setValue(m.frame_size_in_units())
        self.frame_size.setSuffix(f" {m.units or 'mm'}")
        self.frame_size.blockSignals(False)
        cell_errors = [i for i in check.issues if i.level == "error" and i.field != "uv"]
        warns = [i for i in check.issues if i.level == "warning"]
        if m.units is None:
            text, style = "Choose the units of X, Y, Z.", BAD_STYLE
        elif cell_errors:
            e = cell_errors[0]
            name = m.rows[e.row].name or f"row {e.row + 1}"
            more = f" ({len(cell_errors) - 1} more invalid cells)" if len(cell_errors) > 1 else ""
            text, style = f"{name}, {e.field}: {e.message}{more}", BAD_STYLE
        elif not m.rows:
            text, style = "Type the control points or import a CSV (name,X,Y,Z or X_mm,…).", BAD_STYLE
        elif warns:
            w = warns[0]
            text, style = f"{len(m.rows)} points; check {m.rows[w.row].name}: {w.message}", WARN_STYLE
        else:
            text, style = f"{len(m.rows)} points, every coordinate valid.", OK_STYLE
        self.status.setText(text)
        self.status.setStyleSheet(style)


# --------------------------------------------------------------------------- page 4
class AssignPage(QWizardPage):
    def __init__(self, wiz: "QtCalibrationWizard"):
        super().__init__()
        self.wiz = wiz
        m = wiz.points
        self.setTitle("Which marker is which control point")
        self.setSubTitle("Select a row, then click its marker in the image - or import approximate positions "
                         "(name,u_px,v_px) and accept the suggested assignment.")
        self.view = ImageView()
        self.blobs, self.cents = _detection_items(self.view)
        self.names = []
        self.sel = pg.ScatterPlotItem(pxMode=True, symbol="o", size=26, pen=pg.mkPen("#f032e6", width=3),
                                      brush=None)
        self.sel.setZValue(6)
        self.view.viewbox.addItem(self.sel)
        self.view.scene().sigMouseClicked.connect(self._scene_click)
        self.table = QTableView()
        self.table.setModel(m)
        self.table.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        self.table.setSelectionMode(QAbstractItemView.SelectionMode.SingleSelection)
        self.table.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeMode.Stretch)
        self.table.selectionModel().currentRowChanged.connect(lambda *_: self._draw())
        buttons = QHBoxLayout()
        for text, slot in (("Import guesses…", self._import), ("Unassign", self._unassign),
                           ("Undo", wiz.stack.undo), ("Redo", wiz.stack.redo)):
            b = QPushButton(text)
            b.clicked.connect(slot)
            buttons.addWidget(b)
        self.status = _label(name="assignStatus")
        right = QWidget()
        rl = QVBoxLayout(right)
        rl.setContentsMargins(0, 0, 0, 0)
        rl.addWidget(self.table, 1)
        rl.addLayout(buttons)
        split = QSplitter()
        split.addWidget(self.view)
        split.addWidget(right)
        split.setSizes([600, 420])
        lay = QVBoxLayout(self)
        lay.addWidget(split, 1)
        lay.addWidget(self.status)
        m.checked.connect(lambda _c: self._draw())

    def current_row(self) -> int | None:
        r = self.table.currentIndex().row()
        return r if 0 <= r < len(self.wiz.points.rows) else None

    def select_row(self, r: int) -> None:
        self.table.selectRow(r)

    def _scene_click(self, ev) -> None:
        if ev.button() != Qt.MouseButton.LeftButton:
            return
        p = self.view.viewbox.mapSceneToView(ev.scenePos())
        self.click(p.x(), p.y())

    def click(self, u: float, v: float) -> None:
        """Assign the selected row to the blob nearest ``(u, v)``; then select the next unassigned row."""
        r = self.current_row()
        if r is None:
            self.status.setText("select a control point (a row) first")
            return
        if not self.wiz.assign_at(r, u, v):
            return
        rows = self.wiz.points.rows
        nxt = next((i for i in list(range(r + 1, len(rows))) + list(range(r)) if rows[i].uv is None), None)
        if nxt is not None:
            self.select_row(nxt)

    def _unassign(self) -> None:
        r = self.current_row()
        if r is not None and self.wiz.points.rows[r].uv is not None:
            self.wiz.points.assign(r, None)

    def _import(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Approximate positions", "", "CSV (*.csv *.txt)")
        if path:
            self.wiz.import_guesses(path)

    def _draw(self) -> None:
        w, m = self.wiz, self.wiz.points
        _show_detections(self.blobs, self.cents, w.detections)
        for t in self.names:
            self.view.viewbox.removeItem(t)
        self.names = []
        dup = {j for g in m.check.duplicates for j in g}
        for i, r in enumerate(m.rows):
            if r.uv is None:
                continue
            t = pg.TextItem(r.name or f"row {i + 1}", color="#ff6b6b" if i in dup else "#ffffff", anchor=(0, 1.2))
            t.setPos(*r.uv)
            t.setZValue(7)
            self.view.viewbox.addItem(t)
            self.names.append(t)
        r = self.current_row()
        if r is not None and m.rows[r].uv is not None:
            self.sel.setData(pos=[m.rows[r].uv])
        else:
            self.sel.setData([])
        c = m.check
        line = c.status_line() if m.rows else "no control points yet (previous page)"
        lost = [i for i in c.issues if i.field == "uv" and "no longer" in i.message]
        if lost:
            line += f"; {len(lost)} assigned marker(s) no longer detected"
        self.status.setText(line)
        self.status.setStyleSheet(OK_STYLE if (m.rows and not c.unassigned and not c.duplicates and not lost)
                                  else BAD_STYLE)

    def initializePage(self) -> None:
        self.view.set_image(self.wiz.image)
        self._draw()
        if self.current_row() is None and self.wiz.points.rows:
            rows = self.wiz.points.rows
            self.select_row(next((i for i, r in enumerate(rows) if r.uv is None), 0))


# --------------------------------------------------------------------------- page 5
class SolvePage(QWizardPage):
    HEAD = ("point", "du px", "dv px", "residual px", "left-out px", "RMS without px")

    def __init__(self, wiz: "QtCalibrationWizard"):
        super().__init__()
        self.wiz = wiz
        self.setTitle("Solve the camera")
        self.model = QComboBox()
        self.model.addItems(["DLT-11 (no lens distortion)", "DLT-11 + lens distortion"])
        self.terms = {t: QCheckBox(t) for t in ALL_TERMS}
        for t, cb in self.terms.items():
            cb.setChecked(t in ("k1", "k2"))
            cb.toggled.connect(self._solver_changed)
        self.model.currentIndexChanged.connect(self._solver_changed)
        self.solve_button = QPushButton("Solve")
        self.solve_button.setObjectName("solveButton")
        self.solve_button.clicked.connect(lambda: self.wiz.solve())
        self.reason = _label(name="solveReason", style=BAD_STYLE)
        self.summary = _label(name="solveSummary")
        self.table = QTableWidget(0, len(self.HEAD))
        self.table.setHorizontalHeaderLabels(list(self.HEAD))
        self.table.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeMode.Stretch)
        self.table.verticalHeader().setVisible(False)
        self.table.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        self.pose = _label(name="solvePose")
        self.warnings = _label(name="solveWarnings", style=WARN_STYLE)
        self.view = ImageView()
        self.obs = pg.ScatterPlotItem(pxMode=True, symbol="o", size=14, pen=pg.mkPen("#42d4f4", width=2),
                                      brush=None)
        self.proj = pg.ScatterPlotItem(pxMode=True, symbol="x", size=10, pen=pg.mkPen("#ff4040", width=2))
        self.worst = pg.ScatterPlotItem(pxMode=True, symbol="o", size=26, pen=pg.mkPen("#ffe119", width=3),
                                        brush=None)
        self.vectors = pg.PlotCurveItem(pen=pg.mkPen("#ff4040", width=1.5), connect="pairs")
        for z, it in ((3, self.obs), (4, self.proj), (5, self.worst), (4, self.vectors)):
            it.setZValue(z)
            self.view.viewbox.addItem(it)
        self.top = pg.PlotWidget()
        self.top.setAspectLocked(True)
        self.top.setTitle("top view (X right, Y up)")
        self.top.setLabel("bottom", "X")
        self.top.setLabel("left", "Y")
        self.top.setMinimumWidth(200)
        ctl = QHBoxLayout()
        ctl.addWidget(QLabel("model"))
        ctl.addWidget(self.model)
        for cb in self.terms.values():
            ctl.addWidget(cb)
        ctl.addStretch(1)
        ctl.addWidget(self.solve_button)
        grid = QGridLayout()
        grid.addWidget(self.view, 0, 0, 2, 1)
        grid.addWidget(self.table, 0, 1)
        grid.addWidget(self.top, 1, 1)
        grid.setColumnStretch(0, 3)
        grid.setColumnStretch(1, 2)
        lay = QVBoxLayout(self)
        lay.addLayout(ctl)
        lay.addWidget(self.reason)
        lay.addLayout(grid, 1)
        lay.addWidget(self.summary)
        lay.addWidget(self.pose)
        lay.addWidget(self.warnings)
        wiz.points.checked.connect(lambda _c: self.update_state())
        self._solver_changed()

    def solver(self) -> tuple[str, tuple[str, ...]]:
        if self.model.currentIndex() == 0:
            return "dlt11", ()
        return "distortion", tuple(t for t, cb in self.terms.items() if cb.isChecked())

    def _solver_changed(self, *_):
        model, terms = self.solver()
        for cb in self.terms.values():
            cb.setEnabled(model == "distortion")
        self.wiz.points.set_solver(model, terms)

    def update_state(self) -> None:
        c = self.wiz.points.check
        reason = c.reason
        model, terms = self.solver()
        if not reason and model == "distortion" and not terms:
            reason = "choose at least one distortion term (or the DLT-11 model)"
        if not reason and self.wiz.image is None:
            reason = "no calibration image"
        self.solve_button.setEnabled(not reason)
        self.reason.setText(f"Cannot solve yet: {reason}" if reason else "")
        self.reason.setVisible(bool(reason))
        if self.wiz.calibration is not None and not self.wiz.calibration_current:
            self.summary.setText("The inputs changed since the last solve: solve again.")
            self.summary.setStyleSheet(WARN_STYLE)
        self.completeChanged.emit()

    def initializePage(self) -> None:
        self.view.set_image(self.wiz.image)
        self.update_state()

    def isComplete(self) -> bool:
        return self.wiz.calibration is not None and self.wiz.calibration_current

    def show_result(self, cal: Calibration) -> None:
        self.view.set_image(self.wiz.image)
        n = len(cal.point_names)
        res = cal.residual_px
        loo = cal.loo
        worst = None
        if loo is not None and np.isfinite(loo.residual_px).any():
            worst = int(np.nanargmax(loo.residual_px))
        self.table.setRowCount(n)
        for i, name in enumerate(cal.point_names):
            du, dv = cal.residuals_uv[i]
            vals = [name, f"{du:.3f}", f"{dv:.3f}", f"{res[i]:.3f}",
                    f"{loo.residual_px[i]:.3f}" if loo is not None else "—",
                    f"{loo.rms_without_px[i]:.3f}" if loo is not None else "—"]
            for k, v in enumerate(vals):
                it = QTableWidgetItem(v)
                if k:
                    it.setTextAlignment(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
                if i == worst:
                    it.setBackground(QColor("#f7e3a1"))
                    f = it.font()
                    f.setBold(True)
                    it.setFont(f)
                self.table.setItem(i, k, it)
        proj = cal.project(cal.xyz)
        self.obs.setData(pos=cal.uv)
        self.proj.setData(pos=proj)
        self.worst.setData(pos=cal.uv[[worst]] if worst is not None else [])
        gain = 10.0
        seg = np.empty((2 * n, 2))
        seg[0::2] = cal.uv
        seg[1::2] = cal.uv + gain * (proj - cal.uv)
        self.vectors.setData(seg[:, 0], seg[:, 1])
        lo = ""
        if loo is not None:
            if loo.reason:
                lo = f"; leave-one-out: {loo.reason}"
            elif worst is not None:
                lo = (f"; leave-one-out: mean {np.nanmean(loo.residual_px):.3f} px, worst "
                      f"'{cal.point_names[worst]}' {loo.residual_px[worst]:.3f} px (highlighted)")
        self.summary.setText(f"{cal.model_label}: RMS reprojection error {cal.rms_px:.4f} px over {n} points, "
                             f"condition {cal.condition:.3g}{lo}.  Residual vectors drawn ×{gain:g}.")
        self.summary.setStyleSheet("")
        p = cal.pose
        az = np.degrees(np.arctan2(p.rotation[2][1], p.rotation[2][0]))
        el = np.degrees(np.arcsin(np.clip(p.rotation[2][2], -1, 1)))
        self.pose.setText(
            "Camera at X {:.1f}, Y {:.1f}, Z {:.1f} {u}; looking along ({:.3f}, {:.3f}, {:.3f}) - azimuth "
            "{:.1f}°, elevation {:.1f}°; principal distance {:.1f} px, principal point ({:.1f}, {:.1f}) px."
            .format(*p.position, *p.rotation[2], az, el, p.principal_distance_px[0], *p.principal_point_px,
                    u=cal.units))
        self.warnings.setText("\n".join(f"⚠ {w}" for w in cal.warnings))
        self._draw_top(cal)
        self.update_state()

    def _draw_top(self, cal: Calibration) -> None:
        self.top.clear()
        xyz, p = cal.xyz, cal.pose
        self.top.plot(xyz[:, 0], xyz[:, 1], pen=None, symbol="o", symbolSize=7, symbolBrush="#42d4f4")
        for name, q in zip(cal.point_names, xyz):
            t = pg.TextItem(name, color="#aaaaaa", anchor=(0, 1))
            t.setPos(q[0], q[1])
            self.top.addItem(t)
        c = p.position
        axis = p.rotation[2][:2]
        reach = float(np.hypot(*(xyz[:, :2].mean(axis=0) - c[:2])))
        tip = c[:2] + axis / max(np.hypot(*axis), 1e-12) * reach * 0.6
        self.top.plot([c[0], tip[0]], [c[1], tip[1]], pen=pg.mkPen("#ffe119", width=2))
        self.top.plot([c[0]], [c[1]], pen=None, symbol="s", symbolSize=12, symbolBrush="#ffe119")
        t = pg.TextItem(cal.camera_name or "camera", color="#ffe119", anchor=(0.5, -0.3))
        t.setPos(c[0], c[1])
        self.top.addItem(t)


# --------------------------------------------------------------------------- page 6
class SavePage(QWizardPage):
    def __init__(self, wiz: "QtCalibrationWizard"):
        super().__init__()
        self.wiz = wiz
        self.setTitle("Save the calibration")
        self.setSubTitle("A calibration JSON: the model, L1..L11, every point and residual, the image size "
                         "and the date it was made.")
        self.path = QLineEdit()
        self.path.setPlaceholderText("calibration JSON (optional when the project keeps it)")
        browse = QPushButton("Browse…")
        browse.clicked.connect(self._browse)
        save = QPushButton("Save")
        save.clicked.connect(self._save)
        self.info = _label(name="saveInfo")
        self.trial = _label(name="trialWarnings", style=WARN_STYLE)
        row = QHBoxLayout()
        row.addWidget(self.path, 1)
        row.addWidget(browse)
        row.addWidget(save)
        lay = QVBoxLayout(self)
        lay.addLayout(row)
        lay.addWidget(self.info)
        lay.addWidget(self.trial)
        lay.addStretch(1)

    def _browse(self) -> None:
        path, _ = QFileDialog.getSaveFileName(self, "Save calibration", self.path.text(), "JSON (*.json)")
        if path:
            self.path.setText(path)

    def _save(self) -> None:
        p = self.path.text().strip()
        if not p:
            self.info.setText("give a file name")
            return
        try:
            self.wiz.save(p)
        except (ArmcapError, OSError) as err:
            self.info.setText(str(err))
            self.info.setStyleSheet(BAD_STYLE)

    def initializePage(self) -> None:
        cal = self.wiz.calibration
        if cal is None:
            return
        self.info.setText(f"{cal.camera_name}: {cal.model_label}, RMS {cal.rms_px:.4f} px, image "
                          f"{cal.image_size[0]}×{cal.image_size[1]} px, made {cal.created}")
        self.info.setStyleSheet("")
        w = calibration_warnings_for_trial(cal, self.wiz.trial_video_size, self.wiz.trial_date) \
            if (self.wiz.trial_video_size or self.wiz.trial_date) else []
        self.trial.setText("\n".join(f"⚠ {x}" for x in w))


# --------------------------------------------------------------------------- the wizard
class QtCalibrationWizard(QWizard):
    """One camera's calibration, step by step.

    Signals: ``calibrationSolved(Calibration)``, ``calibrationSaved(Calibration, str path)``,
    ``calibrationAccepted(Calibration)`` (Finish) - the project receives the
    result from these (or from ``on_save(cal)``, called at Finish).
    ``stack``: the QUndoStack for control-point edits (the wizard's own if None).
    ``trial_video_size`` / ``trial_date``: when the calibration is made for
    a given trial, the save page warns about another image size or day.
    """

    calibrationSolved = Signal(object)
    calibrationSaved = Signal(object, str)
    calibrationAccepted = Signal(object)

    PAGES = ("source", "markers", "points", "assign", "solve", "save")

    def __init__(self, cameras=("camera 1", "camera 2"), stack: QUndoStack | None = None, on_save=None,
                 trial_video_size=None, trial_date=None, parent=None):
        super().__init__(parent)
        self.setWindowTitle("Calibration wizard")
        self.setWizardStyle(QWizard.WizardStyle.ClassicStyle)
        self.setOption(QWizard.WizardOption.NoBackButtonOnStartPage, True)
        self.setOption(QWizard.WizardOption.HaveFinishButtonOnEarlyPages, False)
        self.cameras = list(cameras)
        self.stack = stack if stack is not None else QUndoStack(self)
        self.on_save = on_save
        self.trial_video_size, self.trial_date = trial_video_size, trial_date
        self.image: np.ndarray | None = None
        self.image_source = ""
        self.detect_settings = DetectSettings(max_area=CLI_MAX_AREA)
        self.detections: Detections | None = None
        self.calibration: Calibration | None = None
        self.saved_path: str | None = None
        self._solved_inputs = None
        self.points = ControlPointModel(self.stack, self)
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
        from app.core.video import open_video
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
        try:
            self.points.import_csv(path)
        except ArmcapError as err:
            self.points_page.status.setText(str(err))
            self.points_page.status.setStyleSheet(BAD_STYLE)
            return False
        return True

    # ------------------------------------------------------------ 4. assignment
    def assign(self, row: int, det_index: int | None) -> None:
        """Row ``row`` <- detection ``det_index`` (None = unassign)."""
        self.points.assign(row, None if det_index is None else self.detections.as_uv()[det_index])

    def assign_at(self, row: int, u: float, v: float, radius_px: float = 25.0) -> bool:
        from app.core.labels import snap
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
        try:
            names, guess = read_pixels(path)
            rows = self.points.rows
            have = [r.name.strip() for r in rows]
            unknown = [n for n in names if n not in have]
            if unknown:
                raise ArmcapError(f"{path}: point(s) {', '.join(unknown)} are not in the control-point table")
            uv = match_guesses(names, guess, self.detections.as_uv() if self.detections is not None
                               else np.zeros((0, 2)), source=str(path))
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
        return True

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
