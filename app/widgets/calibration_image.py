"""The calibration wizard's first pages: the camera and its calibration image, and the control markers found in it.

Pages 1-2 of :class:`~app.widgets.calibration_wizard.QtCalibrationWizard`
(see its docstring): :class:`SourcePage` (a still or a video frame; a hint,
not an empty preview, until an image is chosen) and :class:`ThresholdPage`
(threshold with a live preview, size and roundness gates, the background;
the marker count coloured by how it matches the control points,
:func:`count_verdict`).  They call the wizard's headless methods.
"""
from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Qt
from PySide6.QtWidgets import (
    QButtonGroup,
    QComboBox,
    QDoubleSpinBox,
    QFileDialog,
    QFormLayout,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QPushButton,
    QRadioButton,
    QSpinBox,
    QVBoxLayout,
    QWizard,
    QWizardPage,
)
from superqt import QLabeledSlider

from app.core.detect.control_points import auto_threshold
from app.core.detect.settings import BACKGROUNDS, contrast_image
from app.core.errors import ArmcapError
from app.widgets.control_points import (
    BAD_STYLE,
    OK_STYLE,
    WARN_STYLE,
    ImageView,
    detection_items,
    make_label,
    show_detections,
)


# --------------------------------------------------------------------------- page 1
class SourcePage(QWizardPage):
    def __init__(self, wiz: QWizard):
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
        self.info = make_label(name="sourceInfo")
        self.view = ImageView()
        self.view.setVisible(False)                       # no black box before there is an image
        self.hint = make_label("No image yet.  Choose a still of the calibration frame, or a video of it and "
                               "the frame to use; it is shown here once loaded.", name="sourceHint",
                               style="color: #666; padding: 24px;")
        self.hint.setAlignment(Qt.AlignmentFlag.AlignCenter)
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
        from app.widgets.calibration_import import import_button
        form.addRow("or", import_button(self))          # a camera calibrated by another system
        lay = QVBoxLayout(self)
        lay.addLayout(form)
        lay.addWidget(self.hint, 1)
        lay.addWidget(self.view, 1)
        lay.addWidget(self.info)

    def _browse(self) -> None:
        filt = "Images (*.png *.tif *.tiff *.jpg *.jpeg)" if self.still.isChecked() else \
            "Videos (*.avi *.mp4 *.mov *.mkv);;All files (*)"
        path, _ = QFileDialog.getOpenFileName(self, "Calibration image", self.wiz.start_dir(self.path.text()), filt)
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
        self.view.setVisible(w.image is not None)
        self.hint.setVisible(w.image is None)
        if w.image is not None:
            self.info.setText(f"{w.image_source}: {w.image.shape[1]} × {w.image.shape[0]} px")
            self.info.setStyleSheet(OK_STYLE)
        self.completeChanged.emit()

    def isComplete(self) -> bool:
        return self.wiz.image is not None


# --------------------------------------------------------------------------- page 2
class ThresholdPage(QWizardPage):
    def __init__(self, wiz: QWizard):
        super().__init__()
        self.wiz = wiz
        self.setTitle("Find the control markers")
        self.setSubTitle("Red: pixels counted as marker.  Circles: the markers found, crosses: their centroids.")
        self.view = ImageView()
        self.mask_item = pg.ImageItem(axisOrder="row-major")
        self.mask_item.setPos(-0.5, -0.5)
        self.mask_item.setZValue(2)
        self.view.viewbox.addItem(self.mask_item)
        self.blobs, self.cents = detection_items(self.view)
        self.threshold = QLabeledSlider(Qt.Orientation.Horizontal)
        self.threshold.setRange(0, 255)
        auto = QPushButton("Auto")
        auto.setToolTip("Otsu's threshold of this image (with the local background: of its grey levels above it)")
        auto.clicked.connect(lambda: self.wiz.set_threshold(
            auto_threshold(contrast_image(self.wiz.image, self.wiz.detect_settings)))
            if self.wiz.image is not None else None)
        self.min_area, self.max_area, self.roundness = QDoubleSpinBox(), QDoubleSpinBox(), QDoubleSpinBox()
        for sb, hi, dec in ((self.min_area, 1e6, 0), (self.max_area, 1e7, 0), (self.roundness, 1.0, 2)):
            sb.setRange(0, hi)
            sb.setDecimals(dec)
        self.min_area.setSuffix(" px")
        self.max_area.setSuffix(" px")
        self.roundness.setSingleStep(0.05)
        self.background = QComboBox()
        self.background.addItems(list(BACKGROUNDS))
        self.background.setToolTip("global: the threshold is a grey level; local: it is how far a pixel is "
                                   "above its local background (for grey, unevenly lit scenes)")
        self.background_px = QSpinBox()
        self.background_px.setRange(0, 1001)
        self.background_px.setSpecialValueText("auto")
        self.background_px.setSuffix(" px")
        self.background_px.setToolTip("side of the square that counts as background (auto: from max area)")
        self.threshold_label = QLabel()
        self.count = make_label(name="markerCount")
        wiz.points.checked.connect(lambda _c: self.update_count())
        self._sync_controls()
        for w in (self.threshold,):
            w.valueChanged.connect(self._changed)
        for w in (self.min_area, self.max_area, self.roundness, self.background_px):
            w.valueChanged.connect(self._changed)
        self.background.currentTextChanged.connect(self._changed)
        form = QFormLayout()
        row = QHBoxLayout()
        row.addWidget(self.threshold, 1)
        row.addWidget(auto)
        form.addRow(self.threshold_label, row)
        row = QHBoxLayout()
        row.addWidget(self.background)
        row.addWidget(QLabel("background square"))
        row.addWidget(self.background_px)
        row.addStretch(1)
        form.addRow("background", row)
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
                     (self.roundness, s.min_roundness), (self.background_px, s.background_px)):
            w.blockSignals(True)
            w.setValue(v)
            w.blockSignals(False)
        self.background.blockSignals(True)
        self.background.setCurrentText(s.background)
        self.background.blockSignals(False)
        self.background_px.setEnabled(s.background == "local")
        self.threshold_label.setText("threshold (above local background ≥)" if s.background == "local"
                                     else "threshold (grey ≥)")

    def _changed(self, *_):
        self.wiz.set_detect_settings(threshold=int(self.threshold.value()), min_area=self.min_area.value(),
                                     max_area=self.max_area.value(), min_roundness=self.roundness.value(),
                                     background=self.background.currentText(),
                                     background_px=int(self.background_px.value()))

    def show_detections(self) -> None:
        w = self.wiz
        self._sync_controls()
        self.view.set_image(w.image)
        if w.image is None:
            return
        rgba = np.zeros(w.image.shape + (4,), np.uint8)
        on = contrast_image(w.image, w.detect_settings) >= w.detect_settings.threshold
        rgba[on] = (255, 60, 60, 110)
        self.mask_item.setImage(rgba, autoLevels=False, levels=(0, 255))
        show_detections(self.blobs, self.cents, w.detections)
        self.update_count()
        self.completeChanged.emit()

    def update_count(self) -> None:
        """The marker count, coloured by how it compares with the control points."""
        w = self.wiz
        if w.image is None:
            return
        n = len(w.detections) if w.detections is not None else 0
        rej = ", ".join(f"{v} {k}" for k, v in sorted((w.detections.rejected if w.detections is not None else {}).items()) if v)
        text, style = count_verdict(n, len(w.points.rows))
        self.count.setText(text + (f" (rejected: {rej})" if rej else ""))
        self.count.setStyleSheet(style)

    def isComplete(self) -> bool:
        return self.wiz.detections is not None and len(self.wiz.detections) > 0


def count_verdict(n: int, n_points: int) -> tuple[str, str]:
    """The marker count line and its style: green only when it matches the control points
    (``n_points``, 0 = not known yet), amber for extra blobs, red for too few (< 6 cannot solve)."""
    found = f"{n} marker{'s' if n != 1 else ''} found"
    if n_points <= 0:
        return (f"{found}; the control points (next page) say how many there should be",
                OK_STYLE if n >= 6 else BAD_STYLE)
    if n == n_points:
        return f"{found}, one for each of the {n_points} control points", OK_STYLE
    if n > n_points:
        return (f"{found} for {n_points} control points: {n - n_points} extra (raise the threshold or the "
                "minimum size, or leave them unassigned)", WARN_STYLE)
    return (f"{found} for {n_points} control points: {n_points - n} missing (lower the threshold or the "
            "minimum size)", BAD_STYLE)


__all__ = ["SourcePage", "ThresholdPage", "count_verdict"]
