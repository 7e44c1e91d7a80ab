"""The study browser: subjects → tasks → trials of the project.

Per trial: its state (calibrated, synced, tracked, reconstructed), the
session whose calibrations it uses, and its status - "ready to process",
"processed", or the first thing it lacks (a video that will not open, no
calibration, no labels) with a warning icon; the tooltip lists every line
(:func:`app.workbench.study_view.trial_view`).  A bad trial is a line; the
others still show and work.  Checks of the tracker are shown in italics
with "(check)" and are left out of the task tables.

Activating a trial (double-click, Enter) asks to open it:
``trialActivated(trial_id)``.  With the study tools installed
(:func:`app.widgets.new_study.install_study_tools` calls :meth:`set_tools`)
the buttons under the tree and the context menus add subjects, tasks and
trials, open the sessions, label, find the camera offset, process, mark a
trial as a check and remove.  The buttons stand in one row where the browser
is wide enough for them, else in two (or one column), so the dock can be
narrow (the tree scrolls sideways); it asks for ``WIDTH`` px (a small window gives its dock less,
:func:`app.widgets.main_layout.study_dock_width`) and can be narrowed to ``LEAST_WIDTH``.
"""
from __future__ import annotations

from PySide6.QtCore import QSize, Qt, Signal
from PySide6.QtGui import QBrush, QColor, QFont
from PySide6.QtWidgets import (
    QGridLayout,
    QHeaderView,
    QMenu,
    QPushButton,
    QStyle,
    QTreeWidget,
    QTreeWidgetItem,
    QVBoxLayout,
    QWidget,
)

from app.workbench.project import STATE_KEYS

ID_ROLE = Qt.ItemDataRole.UserRole + 1
KIND_ROLE = Qt.ItemDataRole.UserRole + 2          # "subject" | "task" | "trial"
_SHORT = {"calibrated": "cal", "synced": "sync", "tracked": "trk", "reconstructed": "3-D"}
COL_STATUS, COL_SESSION = 1, 2                     # then the state ticks
COL_STATE = 3
BAD = QColor("#b42318")
WARN = QColor("#9a6700")
GOOD = QColor("#1a7f37")
WIDTH = 360                                        # px the browser asks for (its dock's width at first)
LEAST_WIDTH = 220                                  # px it can be narrowed to


class StudyBrowser(QWidget):
    trialActivated = Signal(str)

    def __init__(self, state, parent=None):
        super().__init__(parent)
        self.state = state
        self.tools = None
        self.views: dict = {}                       # trial id -> TrialView
        self.tree = QTreeWidget(self)
        self.tree.setColumnCount(COL_STATE + len(STATE_KEYS))
        self.tree.setHeaderLabels(["study", "status", "session", *[_SHORT[k] for k in STATE_KEYS]])
        self.tree.setTextElideMode(Qt.TextElideMode.ElideRight)
        for k, key in enumerate(STATE_KEYS, start=COL_STATE):
            self.tree.headerItem().setToolTip(k, key)
        self.tree.headerItem().setToolTip(COL_SESSION, "the recording session whose calibrations the trial uses")
        self.tree.headerItem().setToolTip(COL_STATUS, "what the trial lacks, or ready / processed (hover a trial)")
        h = self.tree.header()
        h.setStretchLastSection(False)
        h.setSectionResizeMode(0, QHeaderView.ResizeMode.ResizeToContents)
        h.setSectionResizeMode(COL_STATUS, QHeaderView.ResizeMode.Interactive)
        h.resizeSection(COL_STATUS, 190)
        h.setSectionResizeMode(COL_SESSION, QHeaderView.ResizeMode.Interactive)
        h.resizeSection(COL_SESSION, 80)
        for k in range(COL_STATE, COL_STATE + len(STATE_KEYS)):
            h.setSectionResizeMode(k, QHeaderView.ResizeMode.ResizeToContents)
        self.setMinimumWidth(LEAST_WIDTH)
        self.tree.itemActivated.connect(self._activated)      # double-click or Enter, as the platform has it
        self.tree.setContextMenuPolicy(Qt.ContextMenuPolicy.CustomContextMenu)
        self.tree.customContextMenuRequested.connect(lambda pos: self._context_menu(self.tree.itemAt(pos), pos))
        self.buttons = QWidget()
        bl = QGridLayout(self.buttons)
        bl.setContentsMargins(2, 0, 2, 2)
        bl.setSpacing(4)
        self.button_columns = 0                     # buttons per row (set by _arrange_buttons)
        self.button = {}
        for key, text, tip in (("subject", "+ Subject", "add a subject"), ("task", "+ Task", "add a task"),
                               ("trial", "+ Trial", "add a trial from each camera's video (or drop two videos)"),
                               ("sessions", "Sessions…", "the recording sessions and their calibrations")):
            b = QPushButton(text)
            b.setToolTip(tip)
            b.setObjectName(f"browser_{key}")
            self.button[key] = b
        self._arrange_buttons()
        self.buttons.hide()
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.tree)
        lay.addWidget(self.buttons)
        self._items: dict[str, QTreeWidgetItem] = {}
        state.projectChanged.connect(lambda _p: self.refresh())
        state.trialChanged.connect(lambda _t: self._mark_current())

    def sizeHint(self) -> QSize:  # noqa: N802 - Qt name
        hint = super().sizeHint()
        return QSize(WIDTH, hint.height())

    def _arrange_buttons(self) -> None:
        """As many buttons per row as the browser's width holds whole (4, 2 or 1), in equal columns."""
        lay = self.buttons.layout()
        m = lay.contentsMargins()
        room = self.width() - m.left() - m.right()
        widest = max(b.sizeHint().width() for b in self.button.values())
        n = len(self.button)
        cols = next((c for c in (n, 2, 1) if c * widest + (c - 1) * lay.horizontalSpacing() <= room), 1)
        if cols == self.button_columns:
            return
        self.button_columns = cols
        for b in self.button.values():
            lay.removeWidget(b)
        for k, b in enumerate(self.button.values()):
            lay.addWidget(b, k // cols, k % cols)
        for c in range(n):
            lay.setColumnStretch(c, 1 if c < cols else 0)

    def resizeEvent(self, ev):  # noqa: N802 - Qt name
        super().resizeEvent(ev)
        if ev.size().width() != ev.oldSize().width():
            self._arrange_buttons()

    def set_tools(self, tools) -> None:
        """The study tools (:class:`~app.widgets.new_study.StudyTools`): buttons and context menus."""
        from app.widgets.new_study import open_sessions
        self.tools = tools
        self.button["subject"].clicked.connect(lambda: tools.ask_subject())
        self.button["task"].clicked.connect(lambda: tools.ask_task())
        self.button["trial"].clicked.connect(lambda: tools.ask_trial())
        self.button["sessions"].clicked.connect(lambda: open_sessions(tools.window))
        self.buttons.show()

    # ------------------------------------------------------------------ the tree
    def refresh(self) -> None:
        self.tree.clear()
        self._items.clear()
        self.views.clear()
        p = self.state.project
        if p is None:
            return
        tree = p.tree()
        subjects = list(dict.fromkeys([*getattr(p, "subjects", []), *tree]))
        tasks_all = list(getattr(p, "tasks", []))
        for subject in subjects:
            si = QTreeWidgetItem(self.tree, [subject])
            si.setData(0, KIND_ROLE, "subject")
            si.setData(0, ID_ROLE, subject)
            have = tree.get(subject, {})
            for task in dict.fromkeys([*tasks_all, *have]):
                trials = have.get(task, [])
                ti = QTreeWidgetItem(si, [task])
                ti.setData(0, KIND_ROLE, "task")
                ti.setData(0, ID_ROLE, f"{subject}/{task}")
                if not trials and task == "standard":
                    ti.setText(0, "standard  (none yet)")
                    ti.setForeground(0, QBrush(WARN))
                    ti.setToolTip(0, f"{subject} has no standard-position take: the angles of {subject}'s trials "
                                     "are not corrected for the initial deviation.  Right-click to add it.")
                elif not trials:
                    ti.setForeground(0, QBrush(Qt.GlobalColor.gray))
                    ti.setToolTip(0, f"{subject} has no {task} trial yet: right-click to add one")
                for t in trials:
                    label = f"trial {t.trial}" if t.trial else t.id
                    it = QTreeWidgetItem(ti, [label + ("  (check)" if getattr(t, "check", False) else "")])
                    it.setData(0, ID_ROLE, t.id)
                    it.setData(0, KIND_ROLE, "trial")
                    self._items[t.id] = it
                    self.update_trial(t.id)
                ti.setExpanded(bool(trials))
            si.setExpanded(True)
        self._mark_current()

    def update_trial(self, trial_id: str) -> None:
        it = self._items.get(trial_id)
        p = self.state.project
        if it is None or p is None:
            return
        entry = p.trial(trial_id)
        st = entry.state
        for k, key in enumerate(STATE_KEYS, start=COL_STATE):
            done = getattr(st, key)
            it.setText(k, "✓" if done else "·")
            it.setForeground(k, Qt.GlobalColor.darkGreen if done else Qt.GlobalColor.gray)
            it.setTextAlignment(k, Qt.AlignmentFlag.AlignCenter)
        from app.workbench.study_view import calibration_summary, trial_view
        v = trial_view(p, entry)
        self.views[trial_id] = v
        it.setText(COL_SESSION, calibration_summary(v))
        it.setText(COL_STATUS, v.status_text())
        colour = BAD if v.lacks else WARN if v.warnings else GOOD
        it.setForeground(COL_STATUS, QBrush(colour))
        it.setForeground(COL_SESSION, QBrush(BAD if "not calibrated" in it.text(COL_SESSION)
                                             or "no calibration" in it.text(COL_SESSION) else QColor("#333")))
        if not v.ok:
            it.setIcon(0, self.style().standardIcon(QStyle.StandardPixmap.SP_MessageBoxWarning))
        else:
            it.setIcon(0, _no_icon())
        tip = f"{st.label()}\n" + v.tooltip()
        for k in (0, COL_SESSION, COL_STATUS):
            it.setToolTip(k, tip)
        f = QFont(it.font(0))
        f.setItalic(bool(entry.check))
        it.setFont(0, f)

    def _mark_current(self) -> None:
        cur = self.state.trial.id if self.state.trial is not None else None
        for tid, it in self._items.items():
            f = QFont(it.font(0))
            f.setBold(tid == cur)
            it.setFont(0, f)
            if tid == cur:
                self.tree.setCurrentItem(it)

    def select(self, trial_id: str) -> None:
        it = self._items.get(trial_id)
        if it is not None:
            self.tree.setCurrentItem(it)

    def selected_subject_task(self) -> tuple[str | None, str | None]:
        """The subject and task of the selected row (a subject row: no task)."""
        it = self.tree.currentItem()
        if it is None:
            return None, None
        kind, key = it.data(0, KIND_ROLE), str(it.data(0, ID_ROLE) or "")
        parts = key.split("/")
        if kind == "subject":
            return parts[0], None
        return parts[0], parts[1] if len(parts) > 1 else None

    def _activated(self, item, _col=0) -> None:
        if item.data(0, KIND_ROLE) == "trial":
            self.trialActivated.emit(str(item.data(0, ID_ROLE)))

    # ------------------------------------------------------------------ context menus
    def menu_for(self, item) -> QMenu:
        """The context menu of a row (None: the empty area) - its actions run the study tools."""
        menu = QMenu(self)
        t = self.tools
        if t is None:
            return menu
        from app.widgets.new_study import open_sessions, open_sync, process_ready
        w = t.window
        kind = item.data(0, KIND_ROLE) if item is not None else None
        key = str(item.data(0, ID_ROLE) or "") if item is not None else ""
        parts = key.split("/")
        if kind == "trial":
            p = self.state.project
            entry = p.trial(key)
            menu.addAction("Open", lambda: self.trialActivated.emit(key))
            menu.addAction("Label the markers (guided)…", lambda: label_trial(w, key))
            menu.addAction("Camera offset…", lambda: open_sync(w, key))
            menu.addAction("Process this trial", lambda: process_trial(w, key))
            menu.addSeparator()
            a = menu.addAction("A check of the tracker (not a task)")
            a.setCheckable(True)
            a.setChecked(bool(entry.check))
            a.toggled.connect(lambda on: t.set_check(key, on))
            menu.addAction("Sessions and calibrations…", lambda: open_sessions(w))
            menu.addSeparator()
            menu.addAction("Remove from the study", lambda: t.remove_trial(key))
        elif kind == "task":
            menu.addAction(f"Add a trial of {parts[1]}…", lambda: t.ask_trial(parts[0], parts[1]))
            menu.addSeparator()
            menu.addAction(f"Remove task '{parts[1]}' from the study", lambda: t.remove_task(parts[1]))
        elif kind == "subject":
            menu.addAction(f"Add a trial of {parts[0]}…", lambda: t.ask_trial(parts[0]))
            menu.addAction(f"Add {parts[0]}'s standard-position take…", lambda: t.ask_trial(parts[0], "standard"))
            menu.addSeparator()
            menu.addAction(f"Remove subject {parts[0]}", lambda: t.remove_subject(parts[0]))
        menu.addSeparator()
        menu.addAction("Add a subject…", t.ask_subject)
        menu.addAction("Add a task…", t.ask_task)
        if t.project is not None and t.project.trials:
            menu.addAction("Process all ready trials", lambda: process_ready(w))
        return menu

    def _context_menu(self, item, pos) -> None:
        if self.tools is None:
            return
        self.menu_for(item).popup(self.tree.viewport().mapToGlobal(pos))


def _no_icon():
    from PySide6.QtGui import QIcon
    return QIcon()


def label_trial(window, trial_id: str) -> None:
    """Open a trial and start labelling it (guided from each camera's first frames when it has no labels)."""
    cur = window.state.trial
    lab = getattr(window, "labelling", None)
    if lab is None:
        return
    if cur is not None and cur.id == trial_id:
        lab.set_mode(True)
        return

    def opened(tid):
        if tid == trial_id:
            window.trialOpened.disconnect(opened)
            lab.set_mode(True)
    window.trialOpened.connect(opened)
    window.open_trial(trial_id)


def process_trial(window, trial_id: str) -> None:
    """Process one trial of the study (the open one or another) with the window's progress and Cancel."""
    p = window.state.project
    window._start_processing([p.trial(trial_id)])


