"""Hook the editing tools into a main window with one call: :func:`install_edit_tools`.

Adds an "Undo history" dock (a QUndoView of the window's undo stack, tabbed
with the window's first left dock when there is one; toggled from the View
menu) and a "Calibration wizard…" action (in the Process menu, or a new
Calibration menu).  The wizard keeps its own undo stack: its control-point
edits refer to the wizard's table, which is gone once the wizard closes.
Menus are found by their text, so the host only makes the call.
"""
from __future__ import annotations

from PySide6.QtCore import Qt
from PySide6.QtGui import QAction, QUndoStack
from PySide6.QtWidgets import QDockWidget, QMainWindow, QMenu

from app.widgets.qt_undo_history import QtUndoHistoryDock


def _menu(window: QMainWindow, *titles: str) -> QMenu | None:
    want = {t.replace("&", "").lower() for t in titles}
    for a in window.menuBar().actions():
        m = a.menu()
        if m is not None and a.text().replace("&", "").lower() in want:
            return m
    return None


def install_edit_tools(window: QMainWindow, stack: QUndoStack) -> tuple[QtUndoHistoryDock, QAction]:
    """Add the undo-history dock and the calibration-wizard action to ``window``; returns both."""
    dock = QtUndoHistoryDock(stack, window)
    left = [d for d in window.findChildren(QDockWidget)
            if d is not dock and window.dockWidgetArea(d) == Qt.DockWidgetArea.LeftDockWidgetArea]
    window.addDockWidget(Qt.DockWidgetArea.LeftDockWidgetArea, dock)
    if left:
        window.tabifyDockWidget(left[0], dock)
        left[0].raise_()
    view = _menu(window, "View")
    if view is not None:
        view.addAction(dock.toggleViewAction())

    act = QAction("Calibration wizard…", window)
    act.setObjectName("action_calibration_wizard")
    act.setToolTip("calibrate one camera from an image of the calibration frame")
    act.triggered.connect(lambda _=False: open_calibration_wizard(window))
    menu = _menu(window, "Process") or window.menuBar().addMenu("&Calibration")
    menu.addSeparator()
    menu.addAction(act)
    window.undo_history_dock = dock
    window.calibration_wizard_action = act
    return dock, act


def open_calibration_wizard(window: QMainWindow):
    """Show a (non-modal) calibration wizard; a saved calibration is reported in the status bar."""
    from app.widgets.qt_calibration_wizard import QtCalibrationWizard
    wiz = QtCalibrationWizard(parent=window)
    wiz.setWindowFlag(Qt.WindowType.Window, True)
    wiz.setAttribute(Qt.WidgetAttribute.WA_DeleteOnClose, True)
    wiz.calibrationSaved.connect(
        lambda cal, path: window.statusBar().showMessage(
            f"calibration of {cal.camera_name or 'the camera'} saved: {path} (RMS {cal.rms_px:.3f} px)", 10000))
    window.calibration_wizard = wiz
    wiz.show()
    return wiz


__all__ = ["install_edit_tools", "open_calibration_wizard"]
