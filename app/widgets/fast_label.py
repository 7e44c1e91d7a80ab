"""A one-line text that can change every frame without re-laying out the window.

``QLabel.setText`` asks its layout to recompute (``updateGeometry``) unless
the label has a fixed size; in the workbench that cascaded up to the main
window at every frame step (measured: ~7 ms per step, before the new frame
could be shown).  :class:`FastLabel` keeps a constant size hint (from a
template text) and only repaints itself.
"""
from __future__ import annotations

from PySide6.QtCore import QSize, Qt
from PySide6.QtGui import QColor, QFont, QPainter
from PySide6.QtWidgets import QSizePolicy, QWidget


class FastLabel(QWidget):
    def __init__(self, text: str = "", template: str = "", bold: bool = False, parent=None):
        super().__init__(parent)
        self._text = text
        self._colour: QColor | None = None
        self._template = template or text or "M" * 12
        if bold:
            f = QFont(self.font())
            f.setBold(True)
            self.setFont(f)
        self.setSizePolicy(QSizePolicy.Policy.Preferred, QSizePolicy.Policy.Fixed)

    def text(self) -> str:
        return self._text

    def setText(self, text: str, colour=None) -> None:  # noqa: N802 - Qt naming
        colour = None if colour is None else QColor(colour)
        if text != self._text or colour != self._colour:
            self._text, self._colour = text, colour
            self.update()

    def set_template(self, template: str) -> None:
        """The text whose width the label asks for (e.g. the widest text a trial can give it)."""
        template = template or "M" * 12
        if template != self._template:
            self._template = template
            self.updateGeometry()

    def fits(self) -> bool:
        """True when the whole text is shown (not elided at the label's present width)."""
        return self.fontMetrics().horizontalAdvance(self._text) <= self.rect().adjusted(4, 0, -2, 0).width()

    def sizeHint(self) -> QSize:  # noqa: N802
        fm = self.fontMetrics()
        return QSize(fm.horizontalAdvance(self._template) + 8, fm.height() + 4)

    def minimumSizeHint(self) -> QSize:  # noqa: N802
        fm = self.fontMetrics()
        return QSize(fm.horizontalAdvance("M" * 4), fm.height() + 4)

    def paintEvent(self, _ev):  # noqa: N802
        p = QPainter(self)
        if self._colour is not None:
            p.setPen(self._colour)
        else:
            p.setPen(self.palette().windowText().color())
        r = self.rect().adjusted(4, 0, -2, 0)
        text = self.fontMetrics().elidedText(self._text, Qt.TextElideMode.ElideRight, r.width())
        p.drawText(r, int(Qt.AlignmentFlag.AlignVCenter | Qt.AlignmentFlag.AlignLeft), text)
        p.end()
