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

from app.widgets.undo_history import QtUndoHistoryDock


def find_menu(window: QMainWindow, *titles: str) -> QMenu | None:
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
    view = find_menu(window, "View")
    if view is not None:
        view.addAction(dock.toggleViewAction())

    act = QAction("Calibration wizard…", window)
    act.setObjectName("action_calibration_wizard")
    act.setToolTip("calibrate one camera from an image of the calibration frame")
    act.triggered.connect(lambda _=False: open_calibration_wizard(window))
    menu = find_menu(window, "Process") or window.menuBar().addMenu("&Calibration")
    menu.addSeparator()
    menu.addAction(act)
    window.undo_history_dock = dock
    window.calibration_wizard_action = act
    return dock, act


def open_calibration_wizard(window: QMainWindow):
    """Show a (non-modal) calibration wizard; a saved calibration is reported in the status bar.

    In a workbench window with a trial open (``window.state.trial``) the wizard
    knows the trial's cameras, video size and recording date (its save page
    warns about another size or day), and the saved calibration becomes the
    chosen camera's calibration of that trial - an undoable
    :class:`~app.workbench.commands.SetTrialCalibration` on the window's undo
    stack, so the trial's state turns "calibrated" and the project is unsaved.
    """
    from app.widgets.calibration_wizard import QtCalibrationWizard
    state = getattr(window, "state", None)
    trial = getattr(state, "trial", None)
    kw = {}
    sizes = []
    if trial is not None:
        sizes = [(s.width, s.height) if s is not None else None for s in trial.sources]
        kw = dict(cameras=list(trial.timeline.labels), trial_video_size=sizes[0] if sizes else None,
                  trial_date=trial.project.recorded_date(trial.entry))
    wiz = QtCalibrationWizard(parent=window, **kw)
    wiz.setWindowFlag(Qt.WindowType.Window, True)
    wiz.setAttribute(Qt.WidgetAttribute.WA_DeleteOnClose, True)
    if sizes:
        wiz.source_page.camera.currentIndexChanged.connect(
            lambda i: setattr(wiz, "trial_video_size", sizes[i] if 0 <= i < len(sizes) else None))
    wiz.calibrationSaved.connect(lambda cal, path: calibration_saved(window, wiz, cal, path))
    window.calibration_wizard = wiz
    wiz.show()
    return wiz


def calibration_saved(window, wiz, cal, path: str) -> None:
    """Report a saved calibration; in a workbench with a trial open, store it as that trial's
    calibration of the wizard's camera and warn when it does not fit the trial."""
    sb = window.statusBar()
    sb.showMessage(f"calibration of {cal.camera_name or 'the camera'} saved: {path} (RMS {cal.rms_px:.3f} px)", 10000)
    state = getattr(window, "state", None)
    trial = getattr(state, "trial", None)
    if trial is None:
        return
    name = wiz.camera_name
    cams = list(wiz.cameras)
    if name not in cams:
        sb.showMessage(f"calibration saved to {path}; '{name}' is not a camera of {trial.id}, so the trial "
                       "keeps its calibrations", 15000)
        return
    from app.core.calib.checks import calibration_warnings_for_trial
    from app.core.errors import ArmcapError
    from app.workbench.commands import SetTrialCalibration
    c = cams.index(name)
    project, entry = trial.project, trial.entry
    try:
        cmd = SetTrialCalibration(project, entry, c, project.store_path(path),
                                  on_change=lambda e, cam: _calibration_changed(window, e, cam))
    except ArmcapError as err:
        sb.showMessage(str(err), 15000)
        return
    state.undo.push(cmd)
    src = trial.sources[c] if c < len(trial.sources) else None
    warn = calibration_warnings_for_trial(cal, (src.width, src.height) if src is not None else None,
                                          project.recorded_date(entry))
    if warn:
        import logging
        logging.getLogger(__name__).warning("trial %s camera %d: %s", entry.id, c + 1, "; ".join(warn))
        sb.showMessage(f"⚠ {entry.id} camera {c + 1}: " + "; ".join(warn), 30000)
    else:
        sb.showMessage(f"{entry.id}: camera {c + 1} calibrated with {path}; process the trial to use it", 10000)


def _calibration_changed(window, entry, camera: int) -> None:
    """A trial's calibration changed (or the change was undone): the open trial and the browser follow."""
    from app.core.calib.calibration import Calibration
    from app.core.errors import ArmcapError
    state = window.state
    trial = state.trial
    if trial is not None and trial.entry is entry:
        p = trial.project.path(entry.calibrations[camera]) if camera < len(entry.calibrations) else None
        try:
            cal = Calibration.load(p) if p is not None else None
        except ArmcapError as err:
            window.statusBar().showMessage(f"camera {camera + 1}: {err}", 15000)
            cal = None
        while len(trial.calibrations) <= camera:
            trial.calibrations.append(None)
        trial.calibrations[camera] = cal
        state.notify_results()                        # the reprojection overlay uses it
    browser = getattr(window, "browser", None)
    if browser is not None:
        browser.update_trial(entry.id)


__all__ = ["install_edit_tools", "open_calibration_wizard", "calibration_saved"]
