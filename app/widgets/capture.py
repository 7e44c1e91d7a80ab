"""The Capture dock: two live previews with their blobs, Record / Stop (R / Space), elapsed time,
frame counters, dropped frames and the live checks, recording into the open study.

The cameras are opened by the engine (:mod:`app.core.capture`); the take is recorded and added to the
study by :class:`app.workbench.capture_session.CaptureTake`, as ``armcap capture`` does.  The preview
reads each camera's newest frame a few times a second (:data:`PREVIEW_MS`), so it never slows the
writers; the checks run on those frames.

The writer processes of the next take are started as soon as the previews start and again right after
each take (:func:`app.core.capture.recorder.start_writers`), so Record starts recording at once.
"⊕ Reference marker" lets the operator click the room's fixed marker in each preview: it is found near
the click in the session's calibration image of that camera and stored in that calibration
(:func:`app.workbench.capture_session.set_reference_markers`, as ``armcap capture --reference-marker``);
the checks then compare its place in every frame (the camera was bumped).
"""
from __future__ import annotations

import time

import numpy as np
from PySide6.QtCore import QEvent, QPointF, Qt, QTimer, Signal
from PySide6.QtGui import QAction, QColor, QImage, QKeySequence, QPainter, QPen, QPixmap
from PySide6.QtWidgets import (QComboBox, QDockWidget, QGridLayout, QHBoxLayout, QLabel, QLineEdit,
                               QProgressBar, QPushButton, QSizePolicy, QSpinBox, QVBoxLayout, QWidget)

from app.core.capture.checks import MOTION_HIGH, LiveChecker, disk_line
from app.core.capture.recorder import free_bytes, start_writers
from app.core.errors import ArmcapError

#: preview refresh (ms): the checks and the images, not the recording's rate
PREVIEW_MS = 150


class Preview(QLabel):
    """One camera's newest frame, scaled to fit, with its blobs circled and crosses at ``marks``;
    a left click on the image is ``clicked(camera, u, v)`` in the camera's pixels."""

    clicked = Signal(int, float, float)

    def __init__(self, camera: int):
        super().__init__(f"camera {camera}: no camera")
        self.camera = camera
        self.image_size: tuple[int, int] | None = None
        self.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.setMinimumSize(320, 240)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
        self.setStyleSheet("background:#111; color:#bbb")

    def show_frame(self, image: np.ndarray, uv: np.ndarray, ok: bool, marks=()) -> None:
        """``marks``: ``(u, v, colour)`` crosses (the reference marker's place, the operator's click)."""
        h, w = image.shape[:2]
        img = np.ascontiguousarray(image)
        q = QImage(img.data, w, h, w, QImage.Format.Format_Grayscale8).convertToFormat(QImage.Format.Format_RGB32)
        p = QPainter(q)
        p.setPen(QPen(QColor("#3c3" if ok else "#f80"), max(1.0, w / 400)))
        r = max(4.0, w / 80)
        for u, v in uv:
            p.drawEllipse(QPointF(float(u), float(v)), r, r)
        for u, v, colour in marks:
            p.setPen(QPen(QColor(colour), max(1.0, w / 320)))
            p.drawLine(QPointF(u - 2 * r, v), QPointF(u + 2 * r, v))
            p.drawLine(QPointF(u, v - 2 * r), QPointF(u, v + 2 * r))
        p.end()
        self.image_size = (w, h)
        self.setPixmap(QPixmap.fromImage(q).scaled(self.contentsRect().size(), Qt.AspectRatioMode.KeepAspectRatio,
                                                   Qt.TransformationMode.SmoothTransformation))

    def image_point(self, pos) -> tuple[float, float] | None:
        """The camera pixel (u, v) under widget point ``pos`` (the image is centred, scaled to fit), or
        None off the image."""
        pm = self.pixmap()
        if self.image_size is None or pm is None or pm.isNull():
            return None
        r = self.contentsRect()
        x0 = r.x() + (r.width() - pm.width()) / 2
        y0 = r.y() + (r.height() - pm.height()) / 2
        w, h = self.image_size
        u = (pos.x() - x0) * w / pm.width()
        v = (pos.y() - y0) * h / pm.height()
        return (u, v) if 0 <= u < w and 0 <= v < h else None

    def widget_point(self, u: float, v: float) -> QPointF:
        """Where camera pixel (u, v) is shown in the widget (the inverse of :meth:`image_point`)."""
        pm, r = self.pixmap(), self.contentsRect()
        w, h = self.image_size
        return QPointF(r.x() + (r.width() - pm.width()) / 2 + u * pm.width() / w,
                       r.y() + (r.height() - pm.height()) / 2 + v * pm.height() / h)

    def mousePressEvent(self, ev):  # noqa: N802 - Qt name
        at = self.image_point(ev.position()) if ev.button() == Qt.MouseButton.LeftButton else None
        if at is not None:
            self.clicked.emit(self.camera, float(at[0]), float(at[1]))
            ev.accept()
            return
        super().mousePressEvent(ev)


class CapturePanel(QWidget):
    """The capture controls and previews; ``sources`` are open camera sources (set with :meth:`set_sources`)."""

    def __init__(self, window):
        super().__init__()
        self.window = window
        self.sources = []
        self.checkers: list[LiveChecker] = []
        self.take = None
        self.result = None
        self.writers = []                   # the next take's writer processes, started ahead
        self.reference_clicks: list = [None, None]
        self.messages: list[str] = []
        self.previews = [Preview(1), Preview(2)]
        for pv in self.previews:
            pv.clicked.connect(self._preview_clicked)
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
        self.reference_button = QPushButton("⊕ Reference marker")
        self.reference_button.setCheckable(True)
        self.reference_button.setToolTip("Click the room's fixed marker in each camera's preview: it is found near "
                                         "the click in the session's calibration image and stored in the session's "
                                         "calibration (as armcap capture --reference-marker); the checks then say "
                                         "when a camera was bumped")
        self.reference_button.toggled.connect(self._reference_mode)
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
        for wdg in (self.record_button, self.stop_button, self.still_button, self.reference_button, self.elapsed,
                    self.motion, self.disk):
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
        self.start_writers()
        self.timer.start()
        self.refresh()

    def start_writers(self) -> None:
        """The next take's writer processes, started now (they take a second or two to start)."""
        self.end_writers()
        if len(self.sources) < 2:
            return
        try:
            self.writers = start_writers(self.sources)
        except ArmcapError as err:            # Record starts them itself (and says the same)
            self.say(str(err))

    def end_writers(self) -> None:
        for w in self.writers:
            w.finish()
        self.writers = []

    def close_sources(self) -> None:
        if self.take is not None and self.take.recorder is not None and self.result is None:
            self.stop()
        self.end_writers()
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

    # ------------------------------------------------------------------ the reference marker
    def _reference_mode(self, on: bool) -> None:
        self.reference_clicks = [None] * len(self.previews)
        if not on:
            return
        if not self.session.text().strip():
            self.say("give the session first: the reference marker is stored with the session's calibrations")
            self.reference_button.setChecked(False)
            return
        self.say("click the reference marker (fixed in the room) in camera 1's preview, then in camera 2's")

    def _preview_clicked(self, camera: int, u: float, v: float) -> None:
        if not self.reference_button.isChecked():
            return
        self.reference_clicks[camera - 1] = (u, v)
        missing = [c + 1 for c, uv in enumerate(self.reference_clicks) if uv is None]
        if missing:
            self.say(f"camera {camera}: clicked at ({u:.0f}, {v:.0f}); now the reference marker in camera "
                     f"{missing[0]}'s preview")
            self.refresh()
            return
        self.set_reference(list(self.reference_clicks))

    def set_reference(self, near) -> list[str]:
        """Store the reference marker found near ``near[c]`` (camera pixels) in each camera's calibration
        of the session (the engine's :func:`~app.workbench.capture_session.set_reference_markers`)."""
        from app.workbench.capture_session import set_reference_markers
        p = self.project()
        try:
            if p is None or p.root is None:
                raise ArmcapError("open or make a study first (File ▸ New study)")
            lines = set_reference_markers(p, self.session.text().strip(), near)
        except ArmcapError as err:
            self.reference_clicks = [None] * len(self.previews)
            self.say(f"{err} — click again in camera 1's preview")
            return []
        self.reference_button.setChecked(False)
        self._session_changed()
        self.say("\n".join(lines))
        self.refresh()
        return lines

    def _threshold_changed(self, value: int) -> None:
        for ch in self.checkers:
            ch.set_threshold(value)

    def refresh(self) -> None:
        rec = self.take.recorder if self.take is not None and self.result is None else None
        for w in self.writers:
            w.idle()                        # (its ring's name removed once it holds the ring)
        level = 0.0
        for c, s in enumerate(self.sources[:2]):
            f = s.latest
            info = s.info
            if f is None:
                continue
            chk = self.checkers[c].check(f.image)
            level = max(level, chk.motion)
            marks = []
            if self.checkers[c].reference_uv is not None:
                marks.append((*self.checkers[c].reference_uv, "#3cf"))
            if c < len(self.reference_clicks) and self.reference_clicks[c] is not None:
                marks.append((*self.reference_clicks[c], "#ff3"))
            self.previews[c].show_frame(f.image, chk.uv, chk.count_ok and chk.reference_ok, marks)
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
            writers, self.writers = self.writers, []       # the recorder owns them now
            self.take.start(self.sources, writers=writers)
        except ArmcapError as err:
            self.take = None
            self.say(str(err))
            if not self.writers:                            # given to a recorder that failed: the next ones
                self.start_writers()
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
        self.start_writers()                   # the next take's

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
