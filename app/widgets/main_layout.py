"""The workbench window's layout kept in the settings, and its two arrangements for work.

A mixin of :class:`app.widgets.main_window.MainWindow` (kept apart: one idea); it uses the
window's ``settings``, ``pages``, ``main_splitter``, ``centre_splitter``, ``sticks``, ``angles``,
``labelling``, ``browser_dock`` and ``_layout_before``.

The splitters' sizes and the page shown are remembered in the settings (:data:`LAYOUT_KEYS`),
as the operator set them.  A large 3-D view (View ▸ Large 3-D view) gives the right column
:data:`LARGE_3D_SHARE` of the trial page; labelling gives the videos the room, the 3-D view
beside them alone (:data:`LABELLING_3D_WIDTH` px) and the angle graphs their least height.
Leaving either goes back to the sizes before it (labelling: the left dock column's width too).
"""
from __future__ import annotations

from PySide6.QtCore import Qt

LARGE_3D_SHARE = 0.5            # the right column's share of the trial page with a large 3-D view
LABELLING_3D_WIDTH = 180        # px, the 3-D view beside the videos while labelling
#: settings keys of the layout
LAYOUT_KEYS = {"page": "layout/page", "main": "layout/main_splitter", "centre": "layout/centre_splitter"}


class LayoutMixin:
    """The layout's memory and its arrangements (see the module docstring)."""

    def _restore_layout(self) -> None:
        for key, splitter in (("main", self.main_splitter), ("centre", self.centre_splitter)):
            state = self.settings.value(LAYOUT_KEYS[key])
            if state is not None:
                splitter.restoreState(state)
        try:
            page = int(self.settings.value(LAYOUT_KEYS["page"], 0))
        except (TypeError, ValueError):
            page = 0
        if 0 <= page < self.pages.count():
            self.pages.setCurrentIndex(page)
        self.pages.currentChanged.connect(lambda i: self.settings.setValue(LAYOUT_KEYS["page"], int(i)))
        for splitter in (self.main_splitter, self.centre_splitter):
            splitter.splitterMoved.connect(lambda _pos, _i: self._save_layout())

    def _save_layout(self) -> None:
        """The splitters' sizes as the operator set them (not those of a large 3-D view or of labelling)."""
        if self._layout_before:
            return
        self.settings.setValue(LAYOUT_KEYS["main"], self.main_splitter.saveState())
        self.settings.setValue(LAYOUT_KEYS["centre"], self.centre_splitter.saveState())

    def show_page(self, widget) -> None:
        """Bring a page (the trial page, the study results) to the front."""
        self.pages.setCurrentWidget(widget)

    def _right_width(self, large: bool) -> int:
        total = sum(self.main_splitter.sizes())
        return int(total * LARGE_3D_SHARE) if large else LABELLING_3D_WIDTH

    def _large_3d_layout(self, on: bool) -> None:
        main = self.main_splitter
        labelling = bool(getattr(self.labelling, "on", False))
        if on:
            self._layout_before.setdefault("main", main.sizes())
        elif not labelling:
            before = self._layout_before.pop("main", None)
            if before is not None:
                main.setSizes(before)
            return
        total = sum(main.sizes())
        right = self._right_width(on)
        main.setSizes([total - right, right])

    def _labelling_layout(self, on: bool) -> None:
        """Labelling: the videos get the room, the 3-D view stays beside them alone (the planes hidden), the
        angle graphs keep their least height; leaving restores the sizes."""
        main, centre = self.main_splitter, self.centre_splitter
        self.sticks.show_planes(not on)
        if on:
            self._layout_before.setdefault("main", main.sizes())
            self._layout_before.setdefault("centre", centre.sizes())
            self._layout_before.setdefault("left", self.browser_dock.width())     # the Labelling dock's tab over it
            total = sum(main.sizes())
            right = self._right_width(self.sticks.large_3d)
            main.setSizes([total - right, right])
            h = sum(centre.sizes())
            graphs = self.angles.minimumSizeHint().height()
            centre.setSizes([h - graphs, graphs])
            return
        left_before = self._layout_before.pop("left", None)
        if left_before is not None and self.browser_dock.isVisible() and not self.browser_dock.isFloating():
            self.resizeDocks([self.browser_dock], [left_before], Qt.Orientation.Horizontal)
        centre_before = self._layout_before.pop("centre", None)
        if centre_before is not None:
            centre.setSizes(centre_before)
        if self.sticks.large_3d:
            total = sum(main.sizes())
            right = self._right_width(True)
            main.setSizes([total - right, right])
        else:
            before = self._layout_before.pop("main", None)
            if before is not None:
                main.setSizes(before)
