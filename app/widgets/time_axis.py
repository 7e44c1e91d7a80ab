"""View ▸ Time axis: frames or seconds from sync, for the scrubber, the quality strip and the
angle graphs at once (:mod:`app.workbench.time_axis`); the choice is kept in the settings."""
from __future__ import annotations

from PySide6.QtCore import QObject, Signal
from PySide6.QtGui import QAction, QActionGroup

from app.workbench.time_axis import DEFAULT_MODE, MODES, axis_for

SETTINGS_KEY = "view/time_axis"


class FollowsTimeAxis:
    """A view drawn on the time axis: :meth:`_axis` is the current one (frames until a switch is
    given), :meth:`set_time_axis` follows View ▸ Time axis and calls the view's
    ``_time_axis_changed()`` on a switch (and at once when ``_redraw_on_follow``)."""

    time_axis = None
    _redraw_on_follow = True

    def _axis(self):
        return self.time_axis.axis() if self.time_axis is not None else axis_for(self.state.timeline, "frames")

    def set_time_axis(self, switch) -> None:
        """Follow View ▸ Time axis (a :class:`TimeAxisSwitch`)."""
        self.time_axis = switch
        switch.changed.connect(lambda _m: self._time_axis_changed())
        if self._redraw_on_follow:
            self._time_axis_changed()


class TimeAxisSwitch(QObject):
    """``changed(mode)`` when switched; :meth:`axis` the current trial's :class:`TimeAxis`."""

    changed = Signal(str)

    def __init__(self, state, settings, parent=None):
        super().__init__(parent)
        self.state = state
        self.settings = settings
        mode = str(settings.value(SETTINGS_KEY, DEFAULT_MODE)) if settings is not None else DEFAULT_MODE
        self.mode = mode if mode in MODES else DEFAULT_MODE

    def axis(self):
        return axis_for(self.state.timeline, self.mode)

    def set_mode(self, mode: str) -> None:
        if mode not in MODES or mode == self.mode:
            return
        self.mode = mode
        if self.settings is not None:
            self.settings.setValue(SETTINGS_KEY, mode)
        self.changed.emit(mode)


def install_time_axis(window) -> TimeAxisSwitch:
    """The switch (``window.time_axis``), its View-menu entries, and the views that follow it."""
    sw = TimeAxisSwitch(window.state, window.settings, window)
    window.time_axis = sw
    group = QActionGroup(window)
    group.setExclusive(True)
    view = next((a.menu() for a in window.menuBar().actions() if a.text().replace("&", "") == "View"), None)
    sub = view.addMenu("Time axis") if view is not None else None
    window.time_axis_actions = {}
    for mode, text in MODES.items():
        a = QAction(f"Time in {text}", window, checkable=True)
        a.setChecked(mode == sw.mode)
        a.triggered.connect(lambda _c=False, m=mode: sw.set_mode(m))
        group.addAction(a)
        window.time_axis_actions[mode] = a
        if sub is not None:
            sub.addAction(a)
    for v in (getattr(window, "scrubber", None), getattr(window, "quality", None), getattr(window, "angles", None)):
        if v is not None and hasattr(v, "set_time_axis"):
            v.set_time_axis(sw)
    return sw
