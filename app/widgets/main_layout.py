"""The workbench window's layout kept in the settings, and its two arrangements for work.

A mixin of :class:`app.widgets.main_window.MainWindow` (kept apart: one idea); it uses the
window's ``settings``, ``pages``, ``main_splitter``, ``centre_splitter``, ``sticks``, ``angles``,
``labelling``, ``browser_dock`` and ``_layout_before``.

The splitters' sizes and the page shown are remembered in the settings (:data:`LAYOUT_KEYS`),
as the operator set them.  A large 3-D view (View ▸ Large 3-D view) gives the right column
:data:`LARGE_3D_SHARE` of the trial page; labelling gives the videos the room, the 3-D view
beside them alone (:data:`LABELLING_3D_WIDTH` px) and the angle graphs their least height.
On a short screen the videos come first while labelling: the graphs fold as far as the videos need to keep
:data:`LABELLING_VIDEO_MIN_HEIGHT` px (their note and headers hide, then the plots give way to a
one-line strip), and unfold as the window grows or labelling ends.
Leaving either goes back to the sizes before it (labelling: the left dock column's width too).
"""
from __future__ import annotations

from PySide6.QtCore import QEvent, QObject, Qt, QTimer

LARGE_3D_SHARE = 0.5            # the right column's share of the trial page with a large 3-D view
LABELLING_3D_WIDTH = 180        # px, the 3-D view beside the videos while labelling
#: px, the video pictures' least height while labelling: a 640 x 480 picture shown at least 150/480 of its
#: size, so the demo's markers (about 24 px across in the picture) stay 7 px or more across on screen and
#: the seven marker labels (about 16 px high each) can stand beside them without piling up
LABELLING_VIDEO_MIN_HEIGHT = 150
#: settings keys of the layout
LAYOUT_KEYS = {"page": "layout/page", "main": "layout/main_splitter", "centre": "layout/centre_splitter"}


class ResizeWatch(QObject):
    """Calls ``fn`` after each resize of the widgets it filters (once the layout has settled)."""

    def __init__(self, fn, parent=None):
        super().__init__(parent)
        self.fn = fn

    def eventFilter(self, obj, ev):  # noqa: N802 - Qt name
        if ev.type() == QEvent.Type.Resize:
            QTimer.singleShot(0, self.fn)
        return False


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
            self._fit_labelling_graphs()
            if getattr(self, "_labelling_watch", None) is None:
                self._labelling_watch = ResizeWatch(self._fit_labelling_graphs, self)
                centre.installEventFilter(self._labelling_watch)
            QTimer.singleShot(0, self._fit_labelling_graphs)      # again once the banner and the dock are laid out
            return
        self.angles.fold("full")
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

    def _fit_labelling_graphs(self) -> None:
        """While labelling: the videos keep LABELLING_VIDEO_MIN_HEIGHT px where the centre column can hold it;
        the graphs get what is left, at the fullest fold level that fits there, and their least height of it."""
        if not getattr(self.labelling, "on", False):
            return
        centre, angles = self.centre_splitter, self.angles
        top = centre.widget(0)
        total = sum(centre.sizes())
        picture = max(v.graphics.height() for v in self.views if v.isVisible())
        need = top.height() - picture + LABELLING_VIDEO_MIN_HEIGHT      # the rest of the column's top part is fixed
        room = total - need
        width = angles.width()
        level = next((lv for lv in ("full", "bare") if angles.least_height(width, lv) <= room), "strip")
        angles.fold(level)
        graphs = angles.least_height(width, level)
        if centre.sizes() != [total - graphs, graphs]:
            centre.setSizes([total - graphs, graphs])
