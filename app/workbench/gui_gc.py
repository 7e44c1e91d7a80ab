"""Garbage collection in the GUI thread only.

Python's cyclic garbage collector runs in whichever thread happens to
allocate when a generation fills up.  If that is a worker thread and the
garbage holds Qt objects (pyqtgraph items, an old loader), Shiboken destroys
QObjects there; that thread then waits for the GIL while holding a Qt mutex
that the GUI thread, holding the GIL, waits for — a deadlock (seen in the GUI
tests: a TrialLoader thread collecting a closed window's items).  So, as
pyqtgraph's ``GarbageCollector`` recommends, automatic collection is switched
off and the GUI thread collects on a timer, generation by generation when
its threshold is passed.
"""
from __future__ import annotations

import gc

from PySide6.QtCore import QCoreApplication, QObject, QTimer

INTERVAL_MS = 500
_collector = None


class GuiGarbageCollector(QObject):
    def __init__(self, parent: QObject, interval_ms: int = INTERVAL_MS):
        super().__init__(parent)
        self.threshold = gc.get_threshold()
        gc.disable()
        self.timer = QTimer(self)
        self.timer.timeout.connect(self.check)
        self.timer.start(interval_ms)

    def check(self) -> None:
        l0, l1, l2 = gc.get_count()
        if l0 > self.threshold[0]:
            gc.collect(0)
            if l1 > self.threshold[1]:
                gc.collect(1)
                if l2 > self.threshold[2]:
                    gc.collect(2)


def install() -> GuiGarbageCollector | None:
    """Start collecting in the GUI thread (once per application); call from the GUI thread."""
    global _collector
    app = QCoreApplication.instance()
    if app is None:
        return None
    if _collector is None or _collector.parent() is not app:
        _collector = GuiGarbageCollector(app)
        gc.collect()
        gc.freeze()          # what exists now (modules, classes) is never scanned again: full passes stay short
    return _collector


def collect_now() -> None:
    """A full collection in the calling (GUI) thread, e.g. after closing a trial or a window."""
    gc.collect()
