"""Remappable keyboard shortcuts, kept in QSettings (``shortcuts/<action id>``).

Each action may have several shortcuts, written as Qt's portable text
separated by ``;`` (e.g. ``Right; F``).  :class:`ShortcutDialog` edits them.
"""
from __future__ import annotations

from PySide6.QtCore import Qt
from PySide6.QtGui import QKeySequence
from PySide6.QtWidgets import (
    QDialog,
    QDialogButtonBox,
    QHeaderView,
    QLabel,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
)

PREFIX = "shortcuts/"


def parse(text: str) -> list[QKeySequence]:
    out = []
    for part in str(text or "").split(";"):
        part = part.strip()
        if part:
            seq = QKeySequence.fromString(part, QKeySequence.SequenceFormat.PortableText)
            if not seq.isEmpty():
                out.append(seq)
    return out


def to_text(seqs) -> str:
    return "; ".join(s.toString(QKeySequence.SequenceFormat.PortableText) for s in seqs)


def load(settings, action_id: str, default: str) -> list[QKeySequence]:
    v = settings.value(PREFIX + action_id, None)
    seqs = parse(v) if isinstance(v, str) else []
    return seqs if seqs or v == "" else parse(default)


def save(settings, action_id: str, text: str) -> None:
    settings.setValue(PREFIX + action_id, to_text(parse(text)))


class ShortcutDialog(QDialog):
    """Table of actions and their shortcuts; OK writes the changes to the settings."""

    def __init__(self, actions: dict, defaults: dict, settings, parent=None):
        super().__init__(parent)
        self.setWindowTitle("Keyboard shortcuts")
        self.actions, self.defaults, self.settings = actions, defaults, settings
        self.table = QTableWidget(len(actions), 2, self)
        self.table.setHorizontalHeaderLabels(["action", "shortcuts (separate several with ;)"])
        self.table.horizontalHeader().setSectionResizeMode(0, QHeaderView.ResizeMode.ResizeToContents)
        self.table.horizontalHeader().setStretchLastSection(True)
        self.ids = list(actions)
        for r, aid in enumerate(self.ids):
            a = actions[aid]
            name = QTableWidgetItem(a.text().replace("&", ""))
            name.setFlags(name.flags() & ~Qt.ItemFlag.ItemIsEditable)
            self.table.setItem(r, 0, name)
            self.table.setItem(r, 1, QTableWidgetItem(to_text(a.shortcuts())))
        buttons = QDialogButtonBox(QDialogButtonBox.StandardButton.Ok | QDialogButtonBox.StandardButton.Cancel
                                   | QDialogButtonBox.StandardButton.RestoreDefaults)
        buttons.accepted.connect(self.accept)
        buttons.rejected.connect(self.reject)
        buttons.button(QDialogButtonBox.StandardButton.RestoreDefaults).clicked.connect(self.restore_defaults)
        lay = QVBoxLayout(self)
        lay.addWidget(QLabel("Double-click a cell to change it, e.g. 'Right; F' or 'Ctrl+Shift+P'."))
        lay.addWidget(self.table)
        lay.addWidget(buttons)
        self.resize(560, 520)

    def restore_defaults(self) -> None:
        for r, aid in enumerate(self.ids):
            self.table.item(r, 1).setText(self.defaults.get(aid, ""))

    def apply(self) -> None:
        for r, aid in enumerate(self.ids):
            text = self.table.item(r, 1).text()
            save(self.settings, aid, text)
            self.actions[aid].setShortcuts(parse(text))

    def accept(self) -> None:
        self.apply()
        super().accept()
