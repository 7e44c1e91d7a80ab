"""The angle–time graphs that follow the cursor (:class:`AngleGraphs`): shoulder, elbow and
wrist, the rotations as reported clinically (elbow ψ − 90° = forearm rotation) — those the marker
set can measure (wrist ψ cannot: said once above the graphs, not plotted,
:func:`app.core.kinematics.angles.unmeasurable_columns`) — each curve's legend
naming its meaning and sign, the convention above them (in full where there is room, else one
short line with the whole in its tooltip: the plots keep :data:`PLOT_MIN_HEIGHT`), a cursor line at
the current frame; clicking a graph seeks there (``seek(frame)``).
"""
from __future__ import annotations

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import Signal
from PySide6.QtWidgets import QGridLayout, QLabel, QVBoxLayout, QWidget

from app.core.kinematics.angles import CONVENTION_TEXT, unmeasurable_columns
from app.core.kinematics.markers import N_MARKERS
from app.widgets.plots import nice_range
from app.widgets.time_axis import FollowsTimeAxis
from app.workbench.trial_data import angle_label, joint_columns

EMPTY_X_RANGE = (0.0, 100.0)           # the angle graphs' axes when no trial is open (frames)
EMPTY_Y_RANGE = (-90.0, 90.0)          # (degrees)
#: px, an angle graph's least height, its axes included: the frame axis and its name take about 40 px,
#: leaving about 80 px of curves, room for three or more degree numbers 20 px apart (a curve read to one step)
PLOT_MIN_HEIGHT = 120
#: how much of the angle graphs shows (:meth:`AngleGraphs.fold`): all; the plots alone (the note and the
#: curves' names in the plots' tooltips); a one-line strip saying they are folded
FOLD_LEVELS = ("full", "bare", "strip")
ANGLE_SYMBOLS = {"phi": "φ", "theta": "θ", "psi": "ψ"}
CURVE_COLOURS = ["#1f77b4", "#d62728", "#2ca02c"]


def column_name(column: str) -> str:
    """An angle column as the graphs name it: ``"wrist_psi"`` -> ``"wrist ψ"``."""
    joint, _, angle = column.partition("_")
    return f"{joint} {ANGLE_SYMBOLS.get(angle, angle)}"


class AngleGraphs(FollowsTimeAxis, QWidget):
    """Angle–time graphs of the current trial (shoulder | elbow | wrist side by side);
    ``seek(frame)`` when clicked.  Each graph's header names its curves with
    their clinical meaning and sign, in the curves' colours."""

    seek = Signal(int)

    def __init__(self, state, parent=None):
        super().__init__(parent)
        self.state = state
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.setSpacing(1)
        self.convention = QLabel("")
        self._measure = QLabel("")                # the same label, never shown: measures the note's wordings
        self._note = ("", "")                     # (full, short) wordings of the note (see _set_note)
        for lab in (self.convention, self._measure):
            lab.setWordWrap(True)
            lab.setStyleSheet("color: #555; font-size: 8pt;")
        lay.addWidget(self.convention)
        self.strip = QLabel("angle graphs folded: the window is too short for them beside the videos")
        self.strip.setStyleSheet("color: #555; font-size: 8pt;")
        self.strip.hide()
        lay.addWidget(self.strip)
        self.fold_level = "full"
        row = QGridLayout()
        row.setSpacing(2)
        lay.addLayout(row, 1)
        self.plots: dict[str, pg.PlotWidget] = {}
        self.headers: dict[str, QLabel] = {}
        self.curves: dict[str, pg.PlotDataItem] = {}
        self.cursors: dict[str, pg.InfiniteLine] = {}
        first = None
        for k, joint in enumerate(("shoulder", "elbow", "wrist")):
            head = QLabel(f"<b>{joint}</b>")
            head.setWordWrap(True)
            head.setStyleSheet("font-size: 8pt;")
            pw = pg.PlotWidget()
            pw.setBackground("w")
            pw.showGrid(x=True, y=True, alpha=0.25)
            pw.setLabel("left", "deg")
            pw.setLabel("bottom", "frame (camera 1)")
            pw.setMinimumHeight(PLOT_MIN_HEIGHT)  # a usable graph in every layout (labelling, a large 3-D view)
            pw.disableAutoRange()                 # ranges follow the data in steps (see refresh)
            cur = pg.InfiniteLine(angle=90, movable=False, pen=pg.mkPen("#ff7f0e", width=2))
            pw.addItem(cur, ignoreBounds=True)
            pw.scene().sigMouseClicked.connect(lambda ev, p=pw: self._clicked(p, ev))
            if first is None:
                first = pw
            else:
                pw.setXLink(first)
            self.plots[joint] = pw
            self.headers[joint] = head
            self.cursors[joint] = cur
            row.addWidget(head, 0, k)
            row.addWidget(pw, 1, k)
        row.setRowStretch(1, 1)
        self.row = row
        self._columns: list[str] = []
        state.trialChanged.connect(lambda _t: self.rebuild())
        state.resultsChanged.connect(self.refresh)
        state.frameSettled.connect(self.set_frame)

    _span = None
    _yrange: dict = {}

    def _note_height(self, text: str, width: int) -> int:
        """px the convention note ``text`` takes wrapped at ``width`` (measured on a label like it)."""
        if not text:
            return 0
        self._measure.setText(text)
        return self._measure.heightForWidth(max(width, 1))

    def _below_note(self, width: int) -> int:
        """px under the note: the tallest header wrapped at a graph's width, and plots of PLOT_MIN_HEIGHT."""
        col = max(1, (width - 2 * self.row.spacing()) // 3)
        heads = max(h.heightForWidth(col) for h in self.headers.values())
        return self.layout().spacing() + heads + self.row.spacing() + PLOT_MIN_HEIGHT

    def least_height(self, width: int, level: str | None = None) -> int:
        """px the graphs need at ``width`` shown at fold ``level`` (default: the one shown): all, the short
        convention note and the tallest header, wrapped at that width, over plots of PLOT_MIN_HEIGHT; bare,
        the plots alone; folded, the strip's one line."""
        level = level or self.fold_level
        if level == "strip":
            return self.strip.sizeHint().height()
        if level == "bare":
            return PLOT_MIN_HEIGHT
        return self._note_height(self._note[1], width) + self._below_note(width)

    def fold(self, level: str) -> None:
        """Show the graphs at ``level`` of :data:`FOLD_LEVELS`: ``"full"``; ``"bare"``, the plots alone (the note
        and each plot's curve names in its tooltip); ``"strip"``, one line in their place."""
        if level not in FOLD_LEVELS:
            raise ValueError(f"fold level {level!r}: one of {', '.join(FOLD_LEVELS)}")
        if level == self.fold_level:
            return
        self.fold_level = level
        self.strip.setVisible(level == "strip")
        self.convention.setVisible(level == "full")
        for joint, pw in self.plots.items():
            self.headers[joint].setVisible(level == "full")
            pw.setVisible(level != "strip")
        self._fold_tips()
        self.updateGeometry()

    def _fold_tips(self) -> None:
        """Bare graphs: each plot's tooltip names its curves and the convention (the hidden header and note)."""
        for joint, pw in self.plots.items():
            tip = f"{self.headers[joint].text()}<br>{self._note[0]}" if self.fold_level == "bare" else ""
            pw.setToolTip(tip)

    def minimumSizeHint(self):  # noqa: N802 - Qt name
        """:meth:`least_height` at the width the graphs have: the splitter above never squeezes the plots
        under the wrapped texts (a label's minimum alone does not know its wrapped height)."""
        hint = super().minimumSizeHint()
        hint.setHeight(self.least_height(self.width()))
        return hint

    def resizeEvent(self, ev):  # noqa: N802 - Qt name
        super().resizeEvent(ev)
        if ev.size().width() != ev.oldSize().width():
            self.updateGeometry()                 # the texts wrap anew: the least height changes with the width
        self._fit_note()

    def _set_note(self, full: str, short: str | None = None) -> None:
        """The note above the graphs: ``full`` where the graphs have the room for it, else ``short`` (one
        line where it fits); the full text always in its tooltip."""
        self._note = (full, full if short is None else short)
        self.convention.setToolTip(full if short is not None else "")
        self.convention.setText("")
        self._fit_note()
        self.updateGeometry()                     # new texts: a new least height

    def _fit_note(self) -> None:
        if self.fold_level != "full":
            return
        full, short = self._note
        w = self.width()
        room = self.height() - self._below_note(w)
        text = full if self._note_height(full, w) <= room else short
        if self.convention.text() != text:
            self.convention.setText(text)

    def rebuild(self) -> None:
        self._span = None
        self._yrange: dict[str, tuple] = {}
        for pw in self.plots.values():
            for c in list(pw.plotItem.listDataItems()):
                pw.plotItem.removeItem(c)
        self.curves.clear()
        res = self.state.results
        self._columns = [] if res is None else list(res.columns)
        if res is not None and not len(res.columns):
            # a marker set that defines no joint angles (e.g. two markers on a leg): said once, nothing plotted
            self._set_note("This trial's marker set defines no joint angles (they need the arm's seven "
                           "markers); its 3-D trajectories are in points3d.csv.")
            for joint, head in self.headers.items():
                head.setText(f"<b>{joint}</b> —")
        elif res is not None:
            skip = unmeasurable_columns() if res.xyz.shape[-2] == N_MARKERS else {}
            skip = {c: why for c, why in skip.items() if c in res.columns}
            definition = CONVENTION_TEXT.get(res.convention, res.convention)
            text = "convention: " + definition
            short = "convention: " + definition.split(" (", 1)[0].split(";", 1)[0]
            if skip:
                text += "<br><i>not plotted: " + "; ".join(skip.values()) + ".</i>"
                short += (" · <i>not plotted: " + ", ".join(column_name(c) for c in skip)
                          + " (cannot be measured with this marker set)</i>")
            self._set_note(text, short + " · hover: in full")
            for joint, cols in joint_columns(res.columns).items():
                parts = [f"<b>{joint}</b>"]
                for k, col in enumerate(c for c in cols if c not in skip):
                    colour = CURVE_COLOURS[k % 3]
                    self.curves[col] = self.plots[joint].plot(pen=pg.mkPen(colour, width=1.6), antialias=True)
                    parts.append(f"<span style='color:{colour}'>━ {angle_label(col)}</span>")
                self.headers[joint].setText("<br>".join(parts))
        else:
            self._set_note("")
            for joint, head in self.headers.items():
                head.setText(f"<b>{joint}</b>")
        self._fold_tips()
        self.updateGeometry()                     # new texts: a new least height
        self.refresh()

    def refresh(self) -> None:
        res = self.state.results
        if res is None:
            if self.curves or self._columns:
                self.rebuild()                    # curves of results no longer shown (a stopped run) go
                return
            self._span = None
            tl = self.state.timeline
            if tl is not None:                    # the empty graphs span the trial, not a stopped run's samples
                ax = self._axis()
                self.plots["shoulder"].setXRange(ax.x(tl.first), ax.x(max(tl.last, tl.first + 1)), padding=0.02)
            else:                                 # no trial: no other trial's axes either
                self._yrange = {}
                self.plots["shoulder"].setXRange(*EMPTY_X_RANGE, padding=0)
                for pw in self.plots.values():
                    pw.setYRange(*EMPTY_Y_RANGE, padding=0)
            self.set_frame(self.state.frame)      # no samples: the cursors hide
            return
        if list(res.columns) != self._columns:
            self.rebuild()
            return
        ax = self._axis()
        t = ax.x(res.frames) if res.n_samples else np.zeros(0)
        lohi: dict[str, list] = {}
        for col, curve in self.curves.items():
            y, _ = res.clinical(col)
            curve.setData(t, y, connect="finite")
            ok = np.isfinite(y)
            if ok.any():
                lohi.setdefault(col.split("_", 1)[0], []).extend([float(y[ok].min()), float(y[ok].max())])
        for joint, v in lohi.items():
            rng = nice_range(min(v) - 2.0, max(v) + 2.0)
            if self._yrange.get(joint) != rng:
                self._yrange[joint] = rng
                self.plots[joint].setYRange(*rng, padding=0)
        if len(t):
            # the three graphs share x (linked views); set it explicitly, since linking turns off auto-range.
            # Live, the whole expected take is shown at once: a fixed range keeps the axes from re-rendering.
            last = int(res.frames[-1])
            if res.live and res.expected_s:
                last = max(last, int(res.frames[0] + round(res.expected_s * res.fps)))
            span = (ax.x(int(res.frames[0])), ax.x(max(last, int(res.frames[0]) + 1)), ax.mode)
            if span != self._span:
                self._span = span
                for pw in self.plots.values():
                    pw.setLabel("bottom", ax.label)
                self.plots["shoulder"].setXRange(span[0], span[1], padding=0.02)
        self.set_frame(self.state.frame)

    _redraw_on_follow = False

    def _time_axis_changed(self) -> None:
        self.refresh()

    def time_of(self, frame: int) -> float | None:
        """Where common frame ``frame`` lies on the graphs' x axis (None: no samples)."""
        res = self.state.results
        if res is None or not res.n_samples:
            return None
        return self._axis().x(frame)

    def set_frame(self, f: int) -> None:
        x = self.time_of(f)
        for cur in self.cursors.values():
            if x is None:
                cur.hide()
            else:
                cur.setValue(x)
                cur.show()

    def curve_lengths(self) -> dict[str, int]:
        return {c: len(curve.xData) if curve.xData is not None else 0 for c, curve in self.curves.items()}

    def _clicked(self, pw, ev) -> None:
        res = self.state.results
        if res is None or not res.n_samples:
            return
        vb = pw.plotItem.vb
        if not vb.sceneBoundingRect().contains(ev.scenePos()):
            return
        x = vb.mapSceneToView(ev.scenePos()).x()
        frame = self._axis().frame_at(x)
        i = int(np.argmin(np.abs(res.frames - frame)))
        self.seek.emit(int(res.frames[i]))
