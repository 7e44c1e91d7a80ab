"""The engine's child process started ahead of Process, and a progress bar that moves (pytest-qt)."""
import json

import pytest

from PySide6.QtCore import QTimer  # noqa: F401

from app.widgets import main_processing
from tests.gui.conftest import open_and_wait

pytestmark = pytest.mark.gui


def test_process_uses_the_child_started_ahead_and_the_bar_moves(qtbot, window, study, monkeypatch):
    monkeypatch.setenv("ARMCAP_SPARE_ENGINE", "1")
    win = open_and_wait(qtbot, window, study, frame=20)
    qtbot.waitUntil(lambda: win._spare_engine is not None and win._spare_engine.ready, timeout=10000)
    spare = win._spare_engine
    seen: list[int] = []
    # every value the bar is given (its redraws are throttled to PROGRESS_MS; at 0 each message shows,
    # so what is tested is that the bar follows the engine's progress, not how fast this host is)
    monkeypatch.setattr(main_processing, "PROGRESS_MS", 0)
    if getattr(win, "_progress_timer", None) is not None:
        win._progress_timer.setInterval(0)

    def sample(v):
        if win.progress.maximum() > 1:
            seen.append(v)

    win.progress.valueChanged.connect(sample)
    with qtbot.waitSignal(win.processingFinished, timeout=90000) as sig:
        win.process_current()
        w = win._worker
    win.progress.valueChanged.disconnect(sample)
    assert sig.args == [False] and not win.errors
    assert w.engine is spare and spare.used                  # the warm child did the work
    meta = json.loads((study / "results" / "S01" / "drinking" / "1" / "trial.json").read_text())
    assert win.state.results.n_samples == len(meta["frames"]) == 117 - 18
    assert len(set(seen)) >= 3, f"the bar showed {sorted(set(seen))}"    # it moved during the run
    assert seen == sorted(seen)                                          # and only forward
    # the next child is started ahead for the next Process; closing the window ends it
    qtbot.waitUntil(lambda: win._spare_engine is not None and win._spare_engine.ready, timeout=10000)
    nxt = win._spare_engine
    assert nxt is not spare
    win.stop_engine()
    assert not nxt.process.is_alive() and not spare.process.is_alive()
    assert win._spare_engine is None


def test_a_child_started_ahead_and_never_used_ends_cleanly():
    from app.workbench.processing import EngineChild
    child = EngineChild()
    assert child.ready
    child.close(10.0)
    assert not child.ready and child.process.exitcode == 0              # it ended by itself, not terminated
