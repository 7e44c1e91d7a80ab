"""The calibration wizard's control points: the table model, and the pages that fill it.

:class:`ControlPointModel` is a ``QAbstractTableModel`` over
:class:`~app.core.calib.checks.ControlRow` rows.  Every change - a typed
cell, the units, an assigned marker, rows imported, added or removed - goes
through :class:`~app.workbench.commands.ChangeCalibrationPoint` on the undo
stack it is given, so it can be undone.  After each change the set is
checked (:func:`~app.core.calib.checks.check_control_set`): cells with an
error are red, questioned cells yellow, and the tooltip says why.

:class:`PointsPage` (type or import the points) and :class:`AssignPage`
(which detected marker is which point) are pages of
:class:`~app.widgets.calibration_wizard.QtCalibrationWizard`; they call
its methods (``import_control_points``, ``assign_at``, ``import_guesses``).
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QAbstractTableModel, QModelIndex, Qt, Signal
from PySide6.QtGui import QBrush, QColor, QUndoStack
from PySide6.QtWidgets import (
    QAbstractItemView,
    QComboBox,
    QDoubleSpinBox,
    QFileDialog,
    QFormLayout,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QPushButton,
    QSplitter,
    QTableView,
    QVBoxLayout,
    QWidget,
    QWizard,
    QWizardPage,
)

from app.core.calib.checks import COORDS, ControlRow, ControlSetCheck, check_control_set
from app.core.detect.settings import Detections
from app.core.errors import ArmcapError
from app.core.files.tables import UNIT_TO_MM, read_control_points, read_table
from app.workbench.commands import ChangeCalibrationPoint

COLUMNS = ("name", "X", "Y", "Z", "uv")
ERROR_BG = QColor("#f4b6b6")
WARNING_BG = QColor("#f7e3a1")
UNASSIGNED_BG = QColor("#e6e6e6")


def _copy_rows(rows) -> list[ControlRow]:
    return [replace(r) for r in rows]


class ControlPointModel(QAbstractTableModel):
    """Control points being typed in; ``checked`` is emitted after every change with the new check."""

    checked = Signal(object)          # ControlSetCheck

    def __init__(self, stack: QUndoStack, parent=None):
        super().__init__(parent)
        self.stack = stack
        self.rows: list[ControlRow] = []
        self.units: str | None = None
        self.frame_size_mm: float = 1000.0
        self.detections: np.ndarray | None = None
        self.model, self.terms = "dlt11", ()
        self.check: ControlSetCheck = ControlSetCheck()
        self.recheck()

    # ------------------------------------------------------------ the command interface
    def point_value(self, row: int, field: str):
        if row < 0:
            if field == "rows":
                return _copy_rows(self.rows)
            return getattr(self, {"units": "units", "frame_size": "frame_size_mm"}[field])
        return getattr(self.rows[row], field)

    def set_point_value(self, row: int, field: str, value) -> None:
        if row < 0:
            if field == "rows":
                self.beginResetModel()
                self.rows = _copy_rows(value)
                self.endResetModel()
            elif field == "units":
                self.units = value
                self.headerDataChanged.emit(Qt.Orientation.Horizontal, 0, len(COLUMNS) - 1)
            elif field == "frame_size":
                self.frame_size_mm = float(value)
        else:
            setattr(self.rows[row], field, value)
        self.recheck()

    # ------------------------------------------------------------ edits (each one undoable)
    def edit(self, row: int, field: str, value, text: str | None = None) -> None:
        if row >= 0 and field in COORDS + ("name",):
            value = str(value)
            who = self.rows[row].name or f"row {row + 1}"
            text = text or f"Control point {who}: {field} = '{value}'"
        self.stack.push(ChangeCalibrationPoint(self, row, field, value, text))

    def set_units(self, units: str | None) -> None:
        if units not in (None, *UNIT_TO_MM):
            raise ArmcapError(f"unknown units '{units}' (use mm, cm or m)")
        self.edit(-1, "units", units, f"Control point units: {units or 'not chosen'}")

    def set_frame_size_mm(self, size_mm: float) -> None:
        self.edit(-1, "frame_size", float(size_mm), f"Calibration frame size: {size_mm:g} mm")

    def replace_rows(self, rows, text: str = "Replace control points") -> None:
        self.edit(-1, "rows", _copy_rows(rows), text)

    def add_row(self) -> None:
        self.replace_rows(self.rows + [ControlRow(name=f"P{len(self.rows) + 1}")], "Add a control point")

    def remove_rows(self, indices) -> None:
        drop = set(int(i) for i in indices)
        if drop:
            self.replace_rows([r for i, r in enumerate(self.rows) if i not in drop],
                              f"Remove {len(drop)} control point{'s' if len(drop) > 1 else ''}")

    def assign(self, row: int, uv) -> None:
        """Row ``row``'s marker is the blob whose centroid is ``uv`` (None = unassign)."""
        value = None if uv is None else (float(uv[0]), float(uv[1]))
        who = self.rows[row].name or f"row {row + 1}"
        self.edit(row, "uv", value, f"Assign {who} to the marker at ({value[0]:.1f}, {value[1]:.1f})"
                  if value else f"Unassign {who}")

    def import_csv(self, path) -> str | None:
        """Rows from a ``name,X,Y,Z`` (or ``X_mm``...) file; header units set the units combo.

        The file is read with the engine's reader first, so a bad file (comma
        decimal, missing value, implausible size) is refused with its message
        and nothing changes.  Returns the units the header names (None: the
        header names none, the operator gives them).
        """
        t = read_table(path, what="control-point")
        head = [h.strip().lower() for h in t.header]
        hu = {h.split("_", 1)[1] for h in head[1:4] if "_" in h}
        header_units = hu.pop() if len(hu) == 1 else None
        read_control_points(path, None if header_units else self.units)       # raises on a bad file
        rows = [ControlRow(c[0], c[1], c[2], c[3]) for c in t.rows]
        self.stack.beginMacro(f"Import control points from {path}")
        try:
            self.replace_rows(rows, f"Import {len(rows)} control points")
            if header_units and header_units != self.units:
                self.set_units(header_units)
        finally:
            self.stack.endMacro()
        return header_units

    # ------------------------------------------------------------ checking
    def set_detections(self, uv) -> None:
        self.detections = None if uv is None else np.asarray(uv, float).reshape(-1, 2)
        self.recheck()

    def set_solver(self, model: str, terms) -> None:
        self.model, self.terms = model, tuple(terms)
        self.recheck()

    def frame_size_in_units(self) -> float:
        return self.frame_size_mm / UNIT_TO_MM.get(self.units or "mm", 1.0)

    def recheck(self) -> None:
        self.check = check_control_set(self.rows, self.units, self.frame_size_in_units(), self.detections,
                                       self.model, self.terms)
        if self.rows:
            self.dataChanged.emit(self.index(0, 0), self.index(len(self.rows) - 1, len(COLUMNS) - 1))
        self.checked.emit(self.check)

    # ------------------------------------------------------------ QAbstractTableModel
    def rowCount(self, parent=QModelIndex()) -> int:
        return 0 if parent.isValid() else len(self.rows)

    def columnCount(self, parent=QModelIndex()) -> int:
        return 0 if parent.isValid() else len(COLUMNS)

    def headerData(self, section, orientation, role=Qt.ItemDataRole.DisplayRole):
        if role != Qt.ItemDataRole.DisplayRole:
            return None
        if orientation == Qt.Orientation.Vertical:
            return str(section + 1)
        c = COLUMNS[section]
        if c in COORDS:
            return f"{c} ({self.units or '?'})"
        return "marker (u, v px)" if c == "uv" else "name"

    def flags(self, index):
        f = Qt.ItemFlag.ItemIsEnabled | Qt.ItemFlag.ItemIsSelectable
        if COLUMNS[index.column()] != "uv":
            f |= Qt.ItemFlag.ItemIsEditable
        return f

    def data(self, index, role=Qt.ItemDataRole.DisplayRole):
        if not index.isValid():
            return None
        r, c = index.row(), COLUMNS[index.column()]
        row = self.rows[r]
        issue = self.check.cell(r, c)
        if role in (Qt.ItemDataRole.DisplayRole, Qt.ItemDataRole.EditRole):
            if c == "uv":
                return "—" if row.uv is None else f"{row.uv[0]:.2f}, {row.uv[1]:.2f}"
            return getattr(row, c)
        if role == Qt.ItemDataRole.BackgroundRole:
            if issue is not None:
                return QBrush(ERROR_BG if issue.level == "error" else WARNING_BG)
            if c == "uv" and row.uv is None:
                return QBrush(UNASSIGNED_BG)
        if role == Qt.ItemDataRole.ToolTipRole and issue is not None:
            return issue.message
        return None

    def setData(self, index, value, role=Qt.ItemDataRole.EditRole) -> bool:
        if role != Qt.ItemDataRole.EditRole or not index.isValid():
            return False
        c = COLUMNS[index.column()]
        if c == "uv":
            return False
        if str(value) != getattr(self.rows[index.row()], c):
            self.edit(index.row(), c, str(value))
        return True


class ImageView(pg.GraphicsLayoutWidget):
    """A grey image in a y-down, aspect-locked ViewBox; pixel centres at integer (u, v)."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self.viewbox = self.addViewBox()
        self.viewbox.setAspectLocked(True)
        self.viewbox.invertY(True)
        self.viewbox.setMenuEnabled(False)
        self.image = pg.ImageItem(axisOrder="row-major")
        self.image.setPos(-0.5, -0.5)
        self.viewbox.addItem(self.image)

    def set_image(self, img) -> None:
        if img is None:
            self.image.clear()
            return
        self.image.setImage(np.asarray(img), autoLevels=False, levels=(0, 255))
        self.viewbox.autoRange(padding=0.01, items=[self.image])


OK_STYLE, BAD_STYLE, WARN_STYLE = "color: #1a7f37;", "color: #b42318; font-weight: bold;", "color: #9a6700;"


def make_label(text="", name=None, style=None) -> QLabel:
    w = QLabel(text)
    w.setWordWrap(True)
    w.setTextInteractionFlags(Qt.TextInteractionFlag.TextSelectableByMouse)
    if name:
        w.setObjectName(name)
    if style:
        w.setStyleSheet(style)
    return w


def detection_items(view: ImageView):
    """Blob outlines (data-sized circles) and centroid crosses added to ``view``."""
    blobs = pg.ScatterPlotItem(pxMode=False, pen=pg.mkPen("#42d4f4", width=1.5), brush=None, symbol="o")
    cents = pg.ScatterPlotItem(pxMode=True, symbol="+", size=9, pen=pg.mkPen("#ffe119", width=1.2))
    for z, it in ((3, blobs), (4, cents)):
        it.setZValue(z)
        view.viewbox.addItem(it)
    return blobs, cents


def show_detections(blobs, cents, det: Detections | None) -> None:
    if det is None or not len(det):
        blobs.setData([])
        cents.setData([])
        return
    uv = det.as_uv()
    d = 2 * np.sqrt(np.maximum(det.area, 1) / np.pi) + 4
    blobs.setData(pos=uv, size=d, brush=pg.mkBrush(0, 0, 0, 0))
    cents.setData(pos=uv)


# --------------------------------------------------------------------------- page 3
FRAME_SIZE_HELP = ("The calibration frame's largest extent (about its longest edge or diagonal).  It is only "
                   "used to question a coordinate far outside it - a typing or unit error such as cm typed as "
                   "mm; the solve does not use it.")


class PointsPage(QWizardPage):
    UNIT_CHOICES = ("choose units…", "mm", "cm", "m")

    def __init__(self, wiz: QWizard):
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
        self.frame_size.setDecimals(1)
        self.frame_size.setToolTip(FRAME_SIZE_HELP)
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
        self.status = make_label(name="pointsStatus")
        form = QFormLayout()
        row = QHBoxLayout()
        row.addWidget(self.units)
        size_label = QLabel("largest size of the calibration frame")
        size_label.setToolTip(FRAME_SIZE_HELP)
        row.addWidget(size_label)
        row.addWidget(self.frame_size)
        note = QLabel("(only checks that the coordinates are plausible; not used in the solve)")
        note.setStyleSheet("color: #666;")
        note.setToolTip(FRAME_SIZE_HELP)
        row.addWidget(note)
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
        path, _ = QFileDialog.getOpenFileName(self, "Control points", self.wiz.start_dir(), "CSV (*.csv *.txt)")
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
        given = self.wiz.units_remembered
        if given is not None and m.units == given[0] and style != BAD_STYLE:
            text += f"  Units {given[0]}, as given before for {given[1]}."
        self.status.setText(text)
        self.status.setStyleSheet(style)


# --------------------------------------------------------------------------- page 4
class AssignPage(QWizardPage):
    def __init__(self, wiz: QWizard):
        super().__init__()
        self.wiz = wiz
        m = wiz.points
        self.setTitle("Which marker is which control point")
        self.setSubTitle("Select a row, then click its marker in the image - or import approximate positions "
                         "(name,u_px,v_px) and accept the suggested assignment.")
        self.view = ImageView()
        self.blobs, self.cents = detection_items(self.view)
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
        self.table.horizontalHeader().setSectionResizeMode(4, QHeaderView.ResizeMode.ResizeToContents)
        self.table.setWordWrap(False)
        self.table.selectionModel().currentRowChanged.connect(lambda *_: self._draw())
        buttons = QHBoxLayout()
        for text, slot in (("Import guesses…", self._import), ("Unassign", self._unassign),
                           ("Undo", wiz.stack.undo), ("Redo", wiz.stack.redo)):
            b = QPushButton(text)
            b.clicked.connect(slot)
            buttons.addWidget(b)
        self.status = make_label(name="assignStatus")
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
        path, _ = QFileDialog.getOpenFileName(self, "Approximate positions", self.wiz.start_dir(), "CSV (*.csv *.txt)")
        if path:
            self.wiz.import_guesses(path)

    def _draw(self) -> None:
        w, m = self.wiz, self.wiz.points
        show_detections(self.blobs, self.cents, w.detections)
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


__all__ = ["ControlPointModel", "ImageView", "PointsPage", "AssignPage", "COLUMNS", "make_label",
           "detection_items", "show_detections", "OK_STYLE", "BAD_STYLE", "WARN_STYLE"]
