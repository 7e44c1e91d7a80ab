"""The calibration wizard's control-point table: typed cells, units, assigned markers.

:class:`ControlPointModel` is a ``QAbstractTableModel`` over
:class:`~app.core.calib_check.ControlRow` rows.  Every change - a typed
cell, the units, an assigned marker, rows imported, added or removed - goes
through :class:`~app.workbench.commands.ChangeCalibrationPoint` on the undo
stack it is given, so it can be undone.  After each change the set is
checked (:func:`~app.core.calib_check.check_control_set`): cells with an
error are red, questioned cells yellow, and the tooltip says why.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QAbstractTableModel, QModelIndex, Qt, Signal
from PySide6.QtGui import QBrush, QColor, QUndoStack

from app.core.calib_check import COORDS, ControlRow, ControlSetCheck, check_control_set
from app.core.errors import ArmcapError
from app.core.io.tables import UNIT_TO_MM, read_control_points, read_table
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

    def import_csv(self, path) -> None:
        """Rows from a ``name,X,Y,Z`` (or ``X_mm``...) file; header units set the units combo.

        The file is read with the engine's reader first, so a bad file (comma
        decimal, missing value, implausible size) is refused with its message
        and nothing changes.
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


__all__ = ["ControlPointModel", "ImageView", "COLUMNS"]
