"""The undo history as a dock: every operator edit, click one to go back to it (QUndoView)."""
from __future__ import annotations

from PySide6.QtCore import Qt, Signal
from PySide6.QtGui import QUndoStack
from PySide6.QtWidgets import QDockWidget, QLabel, QUndoView, QVBoxLayout, QWidget


class QtUndoHistory(QWidget):
    """A QUndoView of ``stack`` with a one-line saved/unsaved status.

    ``cleanChanged(bool)`` re-emits the stack's clean state: clean = no
    unsaved changes.
    """

    cleanChanged = Signal(bool)

    def __init__(self, stack: QUndoStack, parent=None):
        super().__init__(parent)
        self.stack = stack
        self.view = QUndoView(stack, self)
        self.view.setEmptyLabel("<opened>")
        self.view.setObjectName("undoHistoryView")
        self.status = QLabel(self)
        self.status.setObjectName("undoHistoryStatus")
        lay = QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        lay.addWidget(self.view)
        lay.addWidget(self.status)
        stack.cleanChanged.connect(self._on_clean)
        stack.indexChanged.connect(lambda _i: self._on_clean(stack.isClean()))
        self._on_clean(stack.isClean())

    def _on_clean(self, clean: bool) -> None:
        n = self.stack.count()
        self.status.setText("no unsaved changes" if clean else
                            f"unsaved changes (step {self.stack.index()} of {n})")
        self.cleanChanged.emit(clean)


class QtUndoHistoryDock(QDockWidget):
    """Dock holding :class:`QtUndoHistory`; ``objectName`` 'undoHistoryDock' (for saved window state)."""

    def __init__(self, stack: QUndoStack, parent=None, title: str = "Undo history"):
        super().__init__(title, parent)
        self.setObjectName("undoHistoryDock")
        self.history = QtUndoHistory(stack, self)
        self.setWidget(self.history)
        self.setAllowedAreas(Qt.DockWidgetArea.LeftDockWidgetArea | Qt.DockWidgetArea.RightDockWidgetArea)

    @property
    def cleanChanged(self):
        return self.history.cleanChanged


__all__ = ["QtUndoHistory", "QtUndoHistoryDock"]
