"""The study browser: subjects → tasks → trials of the project, with each
trial's state (calibrated, synced, tracked, reconstructed).  Activating a
trial (double-click, Enter) asks to open it: ``trialActivated(trial_id)``."""
from __future__ import annotations

from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QFont
from PySide6.QtWidgets import QHeaderView, QTreeWidget, QTreeWidgetItem, QVBoxLayout, QWidget

from app.workbench.project import STATE_KEYS

ID_ROLE = Qt.ItemDataRole.UserRole + 1
_SHORT = {"calibrated": "cal", "synced": "sync", "tracked": "trk", "reconstructed": "3-D"}


class StudyBrowser(QWidget):
    trialActivated = Signal(str)

    def __init__(self, state, parent=None):
        super().__init__(parent)
        self.state = state
        self.tree = QTreeWidget(self)
        self.tree.setColumnCount(1 + len(STATE_KEYS))
        self.tree.setHeaderLabels(["study", *[_SHORT[k] for k in STATE_KEYS]])
        for k, key in enumerate(STATE_KEYS, start=1):
            self.tree.headerItem().setToolTip(k, key)
        h = self.tree.header()
        h.setStretchLastSection(False)
        h.setSectionResizeMode(0, QHeaderView.ResizeMode.Stretch)
        for k in range(1, 1 + len(STATE_KEYS)):
            h.setSectionResizeMode(k, QHeaderView.ResizeMode.ResizeToContents)
        self.tree.itemActivated.connect(self._activated)      # double-click or Enter, as the platform has it
        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.addWidget(self.tree)
        self._items: dict[str, QTreeWidgetItem] = {}
        state.projectChanged.connect(lambda _p: self.refresh())
        state.trialChanged.connect(lambda _t: self._mark_current())

    def refresh(self) -> None:
        self.tree.clear()
        self._items.clear()
        p = self.state.project
        if p is None:
            return
        for subject, tasks in p.tree().items():
            si = QTreeWidgetItem(self.tree, [subject])
            for task, trials in tasks.items():
                ti = QTreeWidgetItem(si, [task])
                for t in trials:
                    it = QTreeWidgetItem(ti, [f"trial {t.trial}" if t.trial else t.id])
                    it.setData(0, ID_ROLE, t.id)
                    it.setToolTip(0, f"{t.id}: {t.state.label()}")
                    self._items[t.id] = it
                    self.update_trial(t.id)
            si.setExpanded(True)
            for k in range(si.childCount()):
                si.child(k).setExpanded(True)
        self._mark_current()

    def update_trial(self, trial_id: str) -> None:
        it = self._items.get(trial_id)
        p = self.state.project
        if it is None or p is None:
            return
        st = p.trial(trial_id).state
        for k, key in enumerate(STATE_KEYS, start=1):
            done = getattr(st, key)
            it.setText(k, "✓" if done else "·")
            it.setForeground(k, Qt.GlobalColor.darkGreen if done else Qt.GlobalColor.gray)
            it.setTextAlignment(k, Qt.AlignmentFlag.AlignCenter)
        it.setToolTip(0, f"{trial_id}: {st.label()}")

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

    def _activated(self, item, _col=0) -> None:
        tid = item.data(0, ID_ROLE)
        if tid:
            self.trialActivated.emit(str(tid))
