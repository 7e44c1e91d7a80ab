"""The Capture dock: two live previews with their blobs, Record / Stop (R / Space), elapsed time,
frame counters, dropped frames and the live checks, recording into the open study.

The cameras are opened by the engine (:mod:`app.core.capture`); the take is recorded and added to the
study by :class:`app.workbench.capture_session.CaptureTake`, as ``armcap capture`` does.  The preview
reads each camera's newest frame a few times a second (:data:`PREVIEW_MS`), so it never slows the
writers; the checks run on those frames.
"""
from __future__ import annotations

import time

import numpy as np
from PySide6.QtCore import QEvent, QPointF, Qt, QTimer
from PySide6.QtGui import QAction, QColor, QImage, QKeySequence, QPainter, QPen, QPixmap
from PySide6.QtWidgets import (QComboBox, QDockWidget, QGridLayout, QHBoxLayout, QLabel, QLineEdit,
                               QProgressBar, QPushButton, QSizePolicy, QSpinBox, QVBoxLayout, QWidget)

from app.core.capture.checks import MOTION_HIGH, LiveChecker, disk_line
from app.core.capture.recorder import free_bytes
from app.core.errors import ArmcapError

#: preview refresh (ms): the checks and the images, not the recording's rate
PREVIEW_MS = 150


class Preview(QLabel):
    """One camera's newest frame, scaled to fit, with its blobs circled."""

    def __init__(self, camera: int):
        super().__init__(f"camera {camera}: no camera")
        self.camera = camera
        self.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.setMinimumSize(320, 240)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
        self.setStyleSheet("background:#111; color:#bbb")

    def show_frame(self, image: np.ndarray, uv: np.ndarray, ok: bool) -> None:
        h, w = image.shape[:2]
        img = np.ascontiguousarray(image)
        q = QImage(img.data, w, h, w, QImage.Format.Format_Grayscale8).convertToFormat(QImage.Format.Format_RGB32)
        p = QPainter(q)
        p.setPen(QPen(QColor("#3c3" if ok else "#f80"), max(1.0, w / 400)))
        r = max(4.0, w / 80)
        for u, v in uv:
            p.drawEllipse(QPointF(float(u), float(v)), r, r)
        p.end()
        self.setPixmap(QPixmap.fromImage(q).scaled(self.size(), Qt.AspectRatioMode.KeepAspectRatio,
                                                   Qt.TransformationMode.SmoothTransformation))


class CapturePanel(QWidget):
    """The capture controls and previews; ``sources`` are open camera sources (set with :meth:`set_sources`)."""

    def __init__(self, window):
        super().__init__()
        self.window = window
        self.sources = []
        self.checkers: list[LiveChecker] = []
        self.take = None
        self.result = None
        self.messages: list[str] = []
        self.previews = [Preview(1), Preview(2)]
        self.counts = [QLabel(""), QLabel("")]
        self.checks = [QLabel(""), QLabel("")]
        grid = QGridLayout()
        for c in range(2):
            grid.addWidget(self.previews[c], 0, c)
            grid.addWidget(self.counts[c], 1, c)
            self.checks[c].setWordWrap(True)
            grid.addWidget(self.checks[c], 2, c)
        self.subject = QComboBox(editable=True)
        self.task = QComboBox(editable=True)
        self.trial = QLineEdit()
        self.trial.setPlaceholderText("next")
        self.trial.setMaximumWidth(60)
        self.session = QLineEdit()
        self.session.setPlaceholderText("session")
        self.session.setMaximumWidth(100)
        self.codec = QComboBox()
        self.codec.addItems(["ffv1", "mjpg"])
        self.threshold = QSpinBox()
        self.threshold.setRange(1, 255)
        self.threshold.setValue(128)
        self.threshold.setPrefix("threshold ")
        self.threshold.valueChanged.connect(self._threshold_changed)
        self.record_button = QPushButton("● Record (R)")
        self.stop_button = QPushButton("■ Stop (Space)")
        self.stop_button.setEnabled(False)
        self.record_button.clicked.connect(self.record)
        self.stop_button.clicked.connect(self.stop)
        self.still_button = QPushButton("◉ Still → calibration images")
        self.still_button.setToolTip("One frame of each camera as the session's calibration images "
                                     "(as armcap capture --still); the task 'standard' records the "
                                     "standard-position take")
        self.still_button.clicked.connect(self.still)
        self.session.editingFinished.connect(self._session_changed)
        self.elapsed = QLabel("00:00.0")
        self.elapsed.setStyleSheet("font-size:16pt; font-family:monospace")
        self.motion = QProgressBar()
        self.motion.setRange(0, 100)
        self.motion.setFormat("motion %p%")
        self.motion.setMaximumWidth(160)
        self.disk = QLabel("")
        self.status = QLabel("")
        self.status.setWordWrap(True)
        row = QHBoxLayout()
        for wdg in (QLabel("subject"), self.subject, QLabel("task"), self.task, QLabel("trial"), self.trial,
                    self.session, self.codec, self.threshold):
            row.addWidget(wdg)
        row.addStretch(1)
        row2 = QHBoxLayout()
        for wdg in (self.record_button, self.stop_button, self.still_button, self.elapsed, self.motion, self.disk):
            row2.addWidget(wdg)
        row2.addStretch(1)
        lay = QVBoxLayout(self)
        lay.addLayout(row)
        lay.addLayout(grid, 1)
        lay.addLayout(row2)
        lay.addWidget(self.status)
        self.subject.currentTextChanged.connect(lambda _t: self._propose_trial())
        self.task.currentTextChanged.connect(lambda _t: self._propose_trial())
        self.setFocusPolicy(Qt.FocusPolicy.StrongFocus)
        self.timer = QTimer(self)
        self.timer.setInterval(PREVIEW_MS)
        self.timer.timeout.connect(self.refresh)
        self.fill_study()

    def event(self, ev):
        """R and Space belong to the dock while it has the focus (Space is Play in the window)."""
        if ev.type() == QEvent.Type.ShortcutOverride and ev.key() in (Qt.Key.Key_R, Qt.Key.Key_Space) \
                and not ev.modifiers():
            ev.accept()
            return True
        return super().event(ev)

    def keyPressEvent(self, ev):  # noqa: N802 - Qt name
        """R records, Space stops (also when the window's shortcuts do not reach the dock)."""
        if ev.key() == Qt.Key.Key_R and not ev.modifiers():
            self.record()
        elif ev.key() == Qt.Key.Key_Space and not ev.modifiers():
            self.stop()
        else:
            super().keyPressEvent(ev)

    # ------------------------------------------------------------------ study
    def project(self):
        return self.window.state.project if self.window is not None else None

    def fill_study(self) -> None:
        p = self.project()
        tasks = (list(p.tasks) + ([] if "standard" in p.tasks else ["standard"])) if p else []
        for box, items in ((self.subject, p.subjects if p else []), (self.task, tasks)):
            keep = box.currentText()
            box.clear()
            box.addItems(list(items))
            if keep:
                box.setCurrentText(keep)
        self._propose_trial()

    def _propose_trial(self) -> None:
        from app.workbench.study_ops import next_trial_number
        p = self.project()
        s, t = self.subject.currentText().strip(), self.task.currentText().strip()
        if p is not None and s and t:
            self.trial.setPlaceholderText(f"next: {next_trial_number(p, s, t)}")

    # ------------------------------------------------------------------ cameras
    def set_sources(self, sources, expected: int = 7) -> None:
        """Show these open sources (started here for the preview)."""
        self.close_sources()
        self.sources = list(sources)
        self.expected = int(expected)
        self._session_changed()
        for s in self.sources:
            s.start()
        self.timer.start()
        self.refresh()

    def close_sources(self) -> None:
        if self.take is not None and self.take.recorder is not None and self.result is None:
            self.stop()
        for s in self.sources:
            s.stop()
        self.sources = []
        self.timer.stop()

    def _session_changed(self) -> None:
        """The checks follow the session: its calibrations' reference markers (the camera was bumped)."""
        from app.workbench.capture_session import session_checkers
        self.checkers = session_checkers(self.project(), self.session.text().strip() or None, len(self.sources),
                                         getattr(self, "expected", 7))
        self._threshold_changed(self.threshold.value())

    def _threshold_changed(self, value: int) -> None:
        for ch in self.checkers:
            ch.set_threshold(value)

    def refresh(self) -> None:
        rec = self.take.recorder if self.take is not None and self.result is None else None
        level = 0.0
        for c, s in enumerate(self.sources[:2]):
            f = s.latest
            info = s.info
            if f is None:
                continue
            chk = self.checkers[c].check(f.image)
            level = max(level, chk.motion)
            self.previews[c].show_frame(f.image, chk.uv, chk.count_ok and chk.reference_ok)
            line = f"camera {c + 1}: {info.width}×{info.height} at {info.fps:g} frames/s"
            if rec is not None:
                st = rec.cameras[c].stats
                line += f" · {st.frames} frames · {st.n_camera_dropped} dropped by the camera"
                if st.armcap_dropped:
                    line += f" · {st.armcap_dropped} by armcap"
            self.counts[c].setText(line)
            ok = chk.count_ok and chk.reference_ok
            self.checks[c].setText(("✓ " if ok else "⚠ ") + " · ".join(chk.lines))
            self.checks[c].setStyleSheet("" if ok else "color:#c60")
        self.motion.setValue(int(round(100 * level)))
        self.motion.setStyleSheet("QProgressBar::chunk{background:%s}" % ("#c33" if level >= MOTION_HIGH else "#3a3"))
        p = self.project()
        folder = p.root if p is not None and p.root is not None else None
        if folder is not None:
            self.disk.setText(disk_line(free_bytes(folder), rec.write_rate() if rec else 0.0)[0])
        if rec is not None:
            t = rec.elapsed_s
            self.elapsed.setText(f"{int(t // 60):02d}:{t % 60:04.1f}")
            if rec.error or rec.sources_ended():
                self.stop()

    # ------------------------------------------------------------------ recording
    def record(self) -> None:
        from app.workbench.capture_session import CaptureTake
        if self.take is not None and self.result is None:
            return
        p = self.project()
        try:
            if p is None or p.root is None:
                raise ArmcapError("open or make a study first (File ▸ New study)")
            if len(self.sources) < 2:
                raise ArmcapError("two cameras are needed: File ▸ Capture: simulate cameras from videos…, or cameras")
            self.take = CaptureTake(p, self.subject.currentText(), self.task.currentText(),
                                    session=self.session.text().strip() or None,
                                    trial=self.trial.text().strip() or None, codec=self.codec.currentText(),
                                    add_missing_subject=True, add_missing_task=False)
            self.result = None
            self.take.start(self.sources)
        except ArmcapError as err:
            self.take = None
            self.say(str(err))
            return
        self.record_button.setEnabled(False)
        self.stop_button.setEnabled(True)
        self.say(f"recording {self.take.trial_id} into {self.take.folder}")

    def stop(self) -> None:
        if self.take is None or self.result is not None or self.take.recorder is None:
            return
        rec = self.take.recorder
        reason = "the cameras stopped giving frames" if rec.sources_ended() and not rec.error else "stopped by the operator"
        try:
            self.result = self.take.finish(reason, process=True)
            lines = self.result.lines()
            if self.result.error:
                lines.insert(0, f"⚠ {self.result.error}")
            self.say("\n".join(lines))
            if self.window is not None:
                self.window.state.set_project(self.take.project)
        except ArmcapError as err:
            self.say(str(err))
            self.result = False
        self.record_button.setEnabled(True)
        self.stop_button.setEnabled(False)
        self.fill_study()

    def still(self) -> list:
        """One frame of each camera into the session's calibration images (``armcap capture --still``)."""
        from app.workbench.capture_session import capture_stills
        p = self.project()
        notes: list[str] = []
        try:
            if p is None or p.root is None:
                raise ArmcapError("open or make a study first (File ▸ New study)")
            if len(self.sources) < 2:
                raise ArmcapError("two cameras are needed: File ▸ Capture: simulate cameras from videos…, or cameras")
            session = self.session.text().strip()
            if not session:
                raise ArmcapError("give the session (the calibration images belong to a session, e.g. day1)")
            paths = capture_stills(p, session, self.sources, notes=notes)
            p.save()
        except ArmcapError as err:
            self.say(str(err))
            return []
        self.say("\n".join([f"camera {c + 1}: calibration image {path}" for c, path in enumerate(paths)] + notes
                           + ["calibrate them in Study ▸ Sessions and calibrations ▸ Calibrate…"]))
        if self.window is not None:
            self.window.state.set_project(p)
        self._session_changed()
        return paths

    def say(self, text: str) -> None:
        self.messages.append(text)
        self.status.setText(text)


class CaptureDock(QDockWidget):
    def __init__(self, window):
        super().__init__("Capture", window)
        self.setObjectName("captureDock")
        self.panel = CapturePanel(window)
        self.setWidget(self.panel)


def install_capture(window) -> CaptureDock:
    """The Capture dock (hidden until asked for) and its File-menu entries."""
    dock = CaptureDock(window)
    window.addDockWidget(Qt.DockWidgetArea.BottomDockWidgetArea, dock)
    dock.hide()
    window.capture_dock = dock
    if hasattr(window, "state"):
        window.state.projectChanged.connect(lambda _p: dock.panel.fill_study())
    menu = next((a.menu() for a in window.menuBar().actions() if a.text().replace("&", "") == "File"), None)
    act = QAction("&Capture…", window)
    act.setObjectName("action_capture")
    act.setShortcut(QKeySequence("Ctrl+Shift+R"))
    act.triggered.connect(lambda: (dock.show(), dock.raise_()))
    sim = QAction("Capture: simulate cameras from videos…", window)
    sim.triggered.connect(lambda: _simulate_dialog(window, dock))
    if menu is not None:
        first = menu.actions()[2] if len(menu.actions()) > 2 else None
        menu.insertAction(first, act)
        menu.insertAction(first, sim)
    window.capture_action = act
    return dock


def _simulate_dialog(window, dock) -> None:
    from PySide6.QtWidgets import QFileDialog, QMessageBox

    from app.core.capture.simulated import SimulatedCamera
    files, _ = QFileDialog.getOpenFileNames(window, "Two videos to play as the cameras", "",
                                            "Videos (*.avi *.mkv *.mp4 *.mov)")
    if len(files) < 2:
        return
    try:
        sources = [SimulatedCamera(f, loop=True) for f in files[:2]]
        for s in sources:
            s.open()
    except ArmcapError as err:
        QMessageBox.warning(window, "Capture", str(err))
        return
    dock.show()
    dock.panel.set_sources(sources)


def show_capture(window, sources, subject: str | None = None, task: str | None = None, expected: int = 7,
                 session: str | None = None):
    """Open the Capture dock on ``sources`` (the window's ``armcap capture --window``)."""
    dock = getattr(window, "capture_dock", None) or install_capture(window)
    dock.show()
    dock.raise_()
    p = dock.panel
    if subject:
        p.subject.setCurrentText(subject)
    if task:
        p.task.setCurrentText(task)
    if session:
        p.session.setText(session)
    p.set_sources(sources, expected)
    return dock


def wait_for_previews(app, dock, seconds: float = 2.0) -> None:
    """Run the event loop ``seconds`` so that the previews show live frames (for a screenshot)."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        app.processEvents()
        time.sleep(0.02)
    dock.panel.refresh()
    app.processEvents()
