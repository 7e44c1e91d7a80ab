"""The one timeline: slider, VCR buttons, speeds, marks and per-camera counters.

Like the thesis's VCR replay, but both cameras hang on a single common frame
(the :class:`~app.workbench.state.WorkbenchState` cursor); each camera's own
frame comes from the trial's :class:`~app.core.sync.timeline.Timeline` and is shown
with its time code, or "no frame here".  Dragging the slider is throttled
(superqt ``qthrottled``): the cursor follows at most every ``THROTTLE_MS``,
always ending on the last position.

The info row under the slider (the common frame, each camera's own frame, the marks) is one
line where the scrubber is wide enough for all of it; narrower, the cameras' frames take a
second line.  Each label's tooltip carries its whole text, so nothing is lost where the
window is narrower still and a label is elided.
"""
from __future__ import annotations

from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtWidgets import QComboBox, QHBoxLayout, QSlider, QStyle, QToolButton, QVBoxLayout, QWidget
from superqt.utils import qthrottled

from app.widgets.fast_label import FastLabel
from app.widgets.time_axis import FollowsTimeAxis

THROTTLE_MS = 16
SPEEDS = [("1/10×", 0.1), ("1/5×", 0.2), ("1×", 1.0), ("2×", 2.0)]
INFO_SPACING = 18             # px between the info row's labels


class Scrubber(FollowsTimeAxis, QWidget):
    playingChanged = Signal(bool)

    def __init__(self, state, parent=None):
        super().__init__(parent)
        self.state = state
        self._timer = QTimer(self)
        self._timer.setTimerType(Qt.TimerType.PreciseTimer)
        self._timer.timeout.connect(self._tick)
        self._build()
        self._seek = qthrottled(self._seek_now, timeout=THROTTLE_MS, leading=True, parent=self)
        state.trialChanged.connect(self._trial_changed)
        state.frameChanged.connect(self._frame_changed)
        state.marksChanged.connect(self._update_labels)
        self._trial_changed(state.trial)

    # -- layout ---------------------------------------------------------------------
    def _button(self, text: str, tip: str, slot, icon=None) -> QToolButton:
        b = QToolButton(self)
        if icon is not None:
            b.setIcon(self.style().standardIcon(icon))
        else:
            b.setText(text)
        b.setToolTip(tip)
        b.setAutoRaise(True)
        b.setFocusPolicy(Qt.FocusPolicy.NoFocus)
        b.clicked.connect(slot)
        return b

    def _build(self) -> None:
        S = QStyle.StandardPixmap
        self.slider = QSlider(Qt.Orientation.Horizontal, self)
        self.slider.setFocusPolicy(Qt.FocusPolicy.NoFocus)   # the window's shortcuts own the keys
        self.slider.valueChanged.connect(self._slider_moved)
        self.b_start = self._button("|◀", "go to the first frame (Home)", self.go_first, S.SP_MediaSkipBackward)
        self.b_back_step = self._button("◀◀", "back one sampling step (Shift+←)", lambda: self.step_sampling(-1),
                                        S.SP_MediaSeekBackward)
        self.b_back = self._button("◀|", "back one frame (← or b)", lambda: self.step(-1))
        self.b_play = self._button("▶", "play / pause (Space)", self.toggle_play, S.SP_MediaPlay)
        self.b_fwd = self._button("|▶", "forward one frame (→ or f)", lambda: self.step(1))
        self.b_fwd_step = self._button("▶▶", "forward one sampling step (Shift+→)", lambda: self.step_sampling(1),
                                       S.SP_MediaSeekForward)
        self.b_end = self._button("▶|", "go to the last frame (End)", self.go_last, S.SP_MediaSkipForward)
        self.b_sync = self._button("sync", "jump to the sync frame (S)", self.jump_sync)
        self.b_mstart = self._button("⇤", "jump to the start mark", lambda: self.jump_mark("start"))
        self.b_mend = self._button("⇥", "jump to the end mark", lambda: self.jump_mark("end"))
        self.b_set_start = self._button("[", "set the start mark here ([)", lambda: self.set_mark("start"))
        self.b_set_end = self._button("]", "set the end mark here (])", lambda: self.set_mark("end"))
        self.speed = QComboBox(self)
        self.speed.setFocusPolicy(Qt.FocusPolicy.NoFocus)
        for text, v in SPEEDS:
            self.speed.addItem(text, v)
        self.speed.setCurrentIndex(2)
        self.speed.setToolTip("playback speed")
        self.speed.currentIndexChanged.connect(self._speed_changed)
        self.frame_label = FastLabel("—", "frame 00000 (t = +000.000 s from sync)", bold=True)
        self.cam_labels: list[FastLabel] = []
        self.marks_label = FastLabel("", "marks 00000 – 00000 · step 00")
        row = QHBoxLayout()
        row.setSpacing(2)
        for w in (self.b_start, self.b_back_step, self.b_back, self.b_play, self.b_fwd, self.b_fwd_step,
                  self.b_end):
            row.addWidget(w)
        row.addWidget(self.slider, 1)
        for w in (self.speed, self.b_sync, self.b_mstart, self.b_mend, self.b_set_start, self.b_set_end):
            row.addWidget(w)
        self.info = QHBoxLayout()                   # the frame, the cameras (when one line holds all), the marks
        self.info.setSpacing(INFO_SPACING)
        self.info.addWidget(self.frame_label)
        self.info.addStretch(1)
        self.info.addWidget(self.marks_label)
        self.info2 = QHBoxLayout()                  # the cameras' own frames, when one line is too narrow
        self.info2.setSpacing(INFO_SPACING)
        self.info2.addStretch(1)
        lay = QVBoxLayout(self)
        lay.setContentsMargins(4, 2, 4, 2)
        lay.setSpacing(1)
        lay.addLayout(row)
        lay.addLayout(self.info)
        lay.addLayout(self.info2)
        self.two_rows = False

    def one_row_width(self) -> int:
        """px the info row needs to show every label whole on one line."""
        labels = [self.frame_label, *self.cam_labels, self.marks_label]
        m = self.layout().contentsMargins()
        return sum(lab.sizeHint().width() for lab in labels) + INFO_SPACING * len(labels) + m.left() + m.right()

    def _set_templates(self) -> None:
        """Each label asks for the width of the widest text this trial can give it (its frame numbers'
        digits as zeros), so whether the info row is one line or two does not change while playing."""
        tl = self.state.timeline
        if tl is None:
            return
        axis = self._axis()
        self.frame_label.set_template(max((_zeros(axis.text(f)) for f in (tl.first, tl.last)), key=len))
        digits = "0" * len(str(max(abs(tl.first), abs(tl.last), *tl.n_frames)))   # common and own frames
        for c, lab in enumerate(self.cam_labels):
            lab.set_template(max(f"{tl.labels[c]}: own frame {digits}", f"{tl.labels[c]}: no frame here", key=len))
        self.marks_label.set_template(f"marks {digits} – {digits} · step {tl.every}")
        self._arrange_info()

    def _arrange_info(self) -> None:
        """The cameras' labels on the info row when it holds them all, else on a second row under it."""
        two = bool(self.cam_labels) and self.width() < self.one_row_width()
        if two == self.two_rows and all(self.info.indexOf(lab) >= 0 or self.info2.indexOf(lab) >= 0
                                        for lab in self.cam_labels):
            return
        self.two_rows = two
        for lab in self.cam_labels:
            self.info.removeWidget(lab)
            self.info2.removeWidget(lab)
        for c, lab in enumerate(self.cam_labels):
            if two:
                self.info2.insertWidget(c, lab)
            else:
                self.info.insertWidget(1 + c, lab)

    def resizeEvent(self, ev):  # noqa: N802 - Qt name
        super().resizeEvent(ev)
        if ev.size().width() != ev.oldSize().width():
            self._arrange_info()

    # -- model -> view ---------------------------------------------------------------------
    def _trial_changed(self, trial) -> None:
        self.pause()
        for lab in self.cam_labels:
            self.info.removeWidget(lab)
            self.info2.removeWidget(lab)
            lab.deleteLater()
        self.cam_labels = []
        tl = None if trial is None else trial.timeline
        self.setEnabled(tl is not None)
        if tl is None:
            self.frame_label.setText("no trial")
            self.marks_label.setText("marks – · no trial")       # no other trial's marks either
            self.frame_label.setToolTip("no trial open")
            self.marks_label.setToolTip("no trial open")
            self.slider.blockSignals(True)
            self.slider.setRange(0, 0)
            self.slider.blockSignals(False)
            return
        self.slider.blockSignals(True)
        self.slider.setRange(tl.first, tl.last)
        self.slider.setPageStep(max(tl.every, 10))
        self.slider.setValue(self.state.frame)
        self.slider.blockSignals(False)
        for _c in range(tl.n_cameras):
            self.cam_labels.append(FastLabel("", "camera 0: own frame 00000", parent=self))
        self._set_templates()
        self._speed_changed()
        self._update_labels()

    def _frame_changed(self, f: int) -> None:
        if self.slider.value() != f and not self.slider.isSliderDown():
            self.slider.blockSignals(True)
            self.slider.setValue(f)
            self.slider.blockSignals(False)
        self._update_labels()

    def _update_labels(self) -> None:
        tl = self.state.timeline
        if tl is None:
            return
        f = self.state.frame
        axis = self._axis()
        text = axis.text(f)
        self.frame_label.setText(text)
        self.frame_label.setToolTip(f"{text}\ncommon frames {tl.first}..{tl.last} (camera 1's numbering); "
                                    f"sync event at frame {tl.sync_frame}")
        for cf, lab in zip(tl.at(f), self.cam_labels):
            if cf.inside:
                text = f"{tl.labels[cf.camera]}: own frame {cf.frame}"
                lab.setText(text)
            else:
                text = f"{tl.labels[cf.camera]}: no frame here"
                lab.setText(text, "#c04040")
            lab.setToolTip(text)
        m = self.state.marks()
        text = f"marks {_s(m.get('start'))} – {_s(m.get('end'))} · step {tl.every}"
        self.marks_label.setText(text)
        self.marks_label.setToolTip(f"{text}\nthe task's start and end marks ([ and ]) and the sampling step "
                                    "(frames between processed samples)")

    def _time_axis_changed(self) -> None:
        self._set_templates()
        self._update_labels()

    # -- gestures -------------------------------------------------------------------------------
    def _slider_moved(self, v: int) -> None:
        self._seek(v)

    def _seek_now(self, v: int) -> None:
        self.state.set_frame(v)

    def step(self, n: int) -> None:
        self.state.step(n)

    def step_sampling(self, n: int) -> None:
        tl = self.state.timeline
        if tl is not None:
            self.state.step(n * tl.every)

    def go_first(self) -> None:
        tl = self.state.timeline
        if tl is not None:
            self.state.set_frame(tl.first)

    def go_last(self) -> None:
        tl = self.state.timeline
        if tl is not None:
            self.state.set_frame(tl.last)

    def jump_sync(self) -> None:
        tl = self.state.timeline
        if tl is not None:
            self.state.set_frame(tl.sync_frame)

    def jump_mark(self, which: str) -> None:
        f = self.state.marks().get(which)
        if f is not None:
            self.state.set_frame(f)

    def set_mark(self, which: str) -> None:
        self.state.set_mark(which, self.state.frame)

    # -- playback -------------------------------------------------------------------------------
    @property
    def playing(self) -> bool:
        return self._timer.isActive()

    def toggle_play(self) -> None:
        self.pause() if self.playing else self.play()

    def play(self) -> None:
        tl = self.state.timeline
        if tl is None:
            return
        if self.state.frame >= tl.last:
            self.state.set_frame(tl.first)
        self._speed_changed()
        self._timer.start()
        self.b_play.setIcon(self.style().standardIcon(QStyle.StandardPixmap.SP_MediaPause))
        self.playingChanged.emit(True)

    def pause(self) -> None:
        if self._timer.isActive():
            self._timer.stop()
            self.playingChanged.emit(False)
        self.b_play.setIcon(self.style().standardIcon(QStyle.StandardPixmap.SP_MediaPlay))

    def _speed_changed(self, *_):
        tl = self.state.timeline
        fps = tl.fps if tl is not None and tl.fps > 0 else 30.0
        self._timer.setInterval(max(1, int(round(1000.0 / (fps * self.speed.currentData())))))

    def _tick(self) -> None:
        tl = self.state.timeline
        if tl is None or self.state.frame >= tl.last:
            self.pause()
            return
        self.state.step(1)


def _s(v) -> str:
    return "—" if v is None else str(v)


def _zeros(text: str) -> str:
    """``text`` with every digit a 0 (digits are about equally wide: the widest of its kind)."""
    return "".join("0" if ch.isdigit() else ch for ch in text)
