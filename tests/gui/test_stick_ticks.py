"""The stick planes' tick numbers (pytest-qt, offscreen): drawn as pyqtgraph lays them out, the
numbers of an axis never overlap, in a narrow column or an empty window (the planes' 0–1000 mm
range), and a plane of ordinary size still numbers each axis at least twice."""
from __future__ import annotations

import pytest
from PySide6.QtGui import QImage, QPainter
from PySide6.QtWidgets import QApplication

pytestmark = pytest.mark.gui


def _numbers(axis) -> list:
    """The tick numbers' rectangles as the axis draws them (its own draw specifications)."""
    img = QImage(10, 10, QImage.Format.Format_ARGB32)
    p = QPainter(img)
    try:
        specs = axis.generateDrawSpecs(p)
    finally:
        p.end()
    return [] if specs is None else [(rect, text) for rect, _flags, text in specs[2]]


def _overlaps(numbers, horizontal: bool) -> list:
    spans = sorted(((r.left(), r.right()) if horizontal else (r.top(), r.bottom()), t) for r, t in numbers)
    return [(a[1], b[1]) for a, b in zip(spans, spans[1:]) if b[0][0] < a[0][1]]


def _sticks(qtbot, w: int, h: int):
    from app.widgets.plots import StickViews
    from app.workbench.state import WorkbenchState
    views = StickViews(WorkbenchState())
    qtbot.addWidget(views)
    views.resize(w, h)
    views.show()
    qtbot.waitExposed(views)
    views.refresh()                                   # no trial: the neutral 0–1000 mm planes
    for _ in range(3):
        QApplication.processEvents()
    return views


@pytest.mark.parametrize("w, h", [(230, 260), (300, 420), (180, 600)])
def test_the_stick_planes_numbers_never_run_together_in_a_narrow_empty_window(qtbot, w, h):
    views = _sticks(qtbot, w, h)
    for pw in views.plots:
        for side, horizontal in (("bottom", True), ("left", False)):
            axis = pw.getAxis(side)
            nums = _numbers(axis)
            assert nums, f"{side} axis of {pw.plotItem.titleLabel.text}: no number at all"
            assert not _overlaps(nums, horizontal), (side, w, h, [t for _, t in nums])


def test_a_plane_of_ordinary_size_numbers_each_axis_at_least_twice(qtbot):
    views = _sticks(qtbot, 900, 900)
    for pw in views.plots:
        for side, horizontal in (("bottom", True), ("left", False)):
            nums = _numbers(pw.getAxis(side))
            assert len(nums) >= 2, (side, [t for _, t in nums])
            assert not _overlaps(nums, horizontal)
