"""The workbench's Detection dock: what counts as a marker, per camera, shown live.

Per camera of the open trial: the grey threshold, the blob size limits in
pixels (min / max area) and the background (global threshold, or local:
above a top-hat of the marker's size - for grey, lit scenes).  Every change
goes at once to that camera's view (the "Detected blobs" overlay is on while
the dock is shown, so the blobs of the frame shown follow the settings) and to the trial's
project entry (``detect_settings``: what Process uses; the project is marked
changed).  The number of blobs found in the frame shown is given beside.
Install with :func:`install_detection_panel`.
"""
from __future__ import annotations

from dataclasses import replace

from PySide6.QtCore import Qt, QTimer
from PySide6.QtWidgets import (
    QComboBox,
    QDockWidget,
    QDoubleSpinBox,
    QFormLayout,
    QGroupBox,
    QLabel,
    QSpinBox,
    QVBoxLayout,
    QWidget,
)

from app.core.detect.settings import BACKGROUNDS


class CameraDetection(QGroupBox):
    """The detection settings of one camera."""

    def __init__(self, camera: int, on_change, parent=None):
        super().__init__(f"camera {camera + 1}", parent)
        self.camera = camera
        self._on_change = on_change
        self._quiet = False
        form = QFormLayout(self)
        self.threshold = QSpinBox()
        self.threshold.setRange(1, 255)
        self.threshold.setToolTip("grey level a marker pixel reaches (local background: levels above it)")
        self.min_area = QDoubleSpinBox()
        self.min_area.setRange(0.0, 100000.0)
        self.min_area.setDecimals(0)
        self.min_area.setSuffix(" px")
        self.min_area.setToolTip("smaller blobs are noise (the thesis: 20 px); lower it for 2-8 px markers")
        self.max_area = QDoubleSpinBox()
        self.max_area.setRange(1.0, 1000000.0)
        self.max_area.setDecimals(0)
        self.max_area.setSuffix(" px")
        self.max_area.setToolTip("larger blobs are not markers (a window, a lamp, a white line)")
        self.background = QComboBox()
        self.background.addItems(list(BACKGROUNDS))
        self.background.setToolTip("global: one threshold for the frame; local: above the local background "
                                   "(a top-hat of the marker's size), for grey, lit scenes")
        self.found = QLabel("—")
        form.addRow("threshold", self.threshold)
        form.addRow("min area", self.min_area)
        form.addRow("max area", self.max_area)
        form.addRow("background", self.background)
        form.addRow("blobs in this frame", self.found)
        for w in (self.threshold, self.min_area, self.max_area):
            w.valueChanged.connect(self._changed)
        self.background.currentTextChanged.connect(self._changed)
        self.settings = None

    def show_settings(self, settings) -> None:
        self._quiet = True
        self.settings = settings
        self.threshold.setValue(int(settings.threshold))
        self.min_area.setValue(float(settings.min_area))
        self.max_area.setValue(float(settings.max_area))
        self.background.setCurrentText(settings.background)
        self._quiet = False

    def _changed(self, *_):
        if self._quiet or self.settings is None:
            return
        lo, hi = float(self.min_area.value()), float(self.max_area.value())
        if hi < lo:                                   # keep the pair valid while typing
            hi = lo
        self.settings = replace(self.settings, threshold=int(self.threshold.value()), min_area=lo, max_area=hi,
                                background=self.background.currentText())
        self._on_change(self.camera, self.settings)


class DetectionPanel(QWidget):
    def __init__(self, window, parent=None):
        super().__init__(parent)
        self.window = window
        self.boxes: list[CameraDetection] = []
        self.lay = QVBoxLayout(self)
        self.note = QLabel("Open a trial to see its detection settings.")
        self.note.setWordWrap(True)
        self.lay.addWidget(self.note)
        self.lay.addStretch(1)
        self._count = QTimer(self)
        self._count.setInterval(300)
        self._count.timeout.connect(self._update_counts)
        self._count.start()
        window.state.trialChanged.connect(self.set_trial)

    def set_trial(self, trial) -> None:
        from app.workbench.label_session import trial_detect_settings

        for b in self.boxes:
            b.setParent(None)
            b.deleteLater()
        self.boxes = []
        if trial is None:
            self.note.setText("Open a trial to see its detection settings.")
            return
        self.note.setText("Changes apply at once to the view (blobs overlay) and to this trial's processing.")
        for c, ds in enumerate(trial_detect_settings(trial)):
            box = CameraDetection(c, self._apply, self)
            box.show_settings(ds)
            self.lay.insertWidget(self.lay.count() - 1, box)
            self.boxes.append(box)

    def _apply(self, camera: int, settings) -> None:
        w = self.window
        trial = w.state.trial
        if trial is None:
            return
        if camera < len(w.views):
            w.views[camera].set_detect_settings(settings)
            if not w.views[camera].overlays.get("blobs"):
                w.set_overlay("blobs", True)
            v = w.views[camera]
            if v.wanted is not None:
                v.show_frame(v.wanted, v._time, v._overlay)
        entry = trial.entry
        current = [b.settings.to_dict() for b in self.boxes]
        if entry.detect_settings != current:
            entry.detect_settings = current
            w.state.mark_dirty()

    def _update_counts(self) -> None:
        for b in self.boxes:
            if b.camera < len(self.window.views):
                blobs = getattr(self.window.views[b.camera], "blobs", None)
                b.found.setText("—" if blobs is None else str(len(blobs)))


def install_detection_panel(window) -> QDockWidget:
    """A "Detection" dock on the right (View menu toggles it), hidden until asked for."""
    dock = QDockWidget("Detection", window)
    dock.setObjectName("detection_dock")
    dock.setWidget(DetectionPanel(window, dock))
    window.addDockWidget(Qt.DockWidgetArea.RightDockWidgetArea, dock)
    dock.hide()
    # shown: the blobs overlay comes on, so the views show what the settings take for a marker
    dock.visibilityChanged.connect(lambda on: on and window.set_overlay("blobs", True))
    for a in window.menuBar().actions():
        if a.menu() is not None and a.text().replace("&", "").lower() == "view":
            a.menu().addAction(dock.toggleViewAction())
            break
    window.detection_dock = dock
    return dock
