"""The window's narrow panes (a laptop's 1280 × 720, a netbook's 1024 × 600), measured offscreen.

The scrubber's info row whole (its cameras on a second line when one is too narrow), every label's
whole text in its tooltip; the Study dock narrowed to 280 px with every button whole inside it; a
1024 × 600 window accepted in the trial view, in labelling and on the Study results page (the
tables scroll); the quality strip's legend on one line, the whole legend in its tooltip.
"""
from __future__ import annotations

import pytest
from PySide6.QtCore import QPoint, QRect, Qt
from PySide6.QtGui import QTextDocument

from tests.gui.conftest import open_and_wait


def _rect_in(widget, ancestor) -> QRect:
    return QRect(widget.mapTo(ancestor, QPoint(0, 0)), widget.size())


def _resize(qtbot, win, w, h):
    win.resize(w, h)
    qtbot.waitUntil(lambda: (win.width(), win.height()) == (w, h), timeout=3000)
    qtbot.wait(100)


def _plain(html: str) -> str:
    doc = QTextDocument()
    doc.setHtml(html)
    return doc.toPlainText()


def _scrubber_labels(sc):
    return [sc.frame_label, *sc.cam_labels, sc.marks_label]


def _scrubber_problems(sc) -> list[str]:
    """Labels cut, overlapping one another or outside the scrubber, and tooltips without their label's text."""
    out = []
    labels = _scrubber_labels(sc)
    for lab in labels:
        if not lab.fits():
            out.append(f"cut: {lab.text()!r} in {lab.width()} px")
        if lab.text() not in lab.toolTip():
            out.append(f"tooltip of {lab.text()!r} is {lab.toolTip()!r}")
        if not sc.rect().contains(_rect_in(lab, sc)):
            out.append(f"{lab.text()!r} at {_rect_in(lab, sc)} outside the scrubber {sc.rect()}")
    for i, a in enumerate(labels):
        for b in labels[i + 1:]:
            if _rect_in(a, sc).intersects(_rect_in(b, sc)):
                out.append(f"{a.text()!r} overlaps {b.text()!r}")
    return out


@pytest.mark.parametrize("size", [(1280, 720), (1366, 768), (1024, 600)])
def test_the_scrubbers_labels_are_whole_at_laptop_sizes(qtbot, window, study_src, size):
    """The frame, both cameras' own frames and the marks whole (were "frame 30 (t = +0.300 s from sy…",
    "camera 1: own fra…" at 1280 and 1366), at a frame where camera 2 has a frame and where it has none."""
    win = open_and_wait(qtbot, window, study_src, frame=40)
    _resize(qtbot, win, *size)
    sc = win.scrubber
    assert sc.width() < sc.one_row_width(), "the centre column is too narrow for one line at this size"
    assert sc.two_rows
    assert _scrubber_problems(sc) == []
    tl = win.state.timeline
    bare = next(f for f in range(tl.first, tl.last + 1) if not all(cf.inside for cf in tl.at(f)))
    win.state.set_frame(bare)                                # the fixture's cameras are offset by 3 frames
    qtbot.wait(50)
    assert any("no frame here" in lab.text() for lab in sc.cam_labels)
    assert _scrubber_problems(sc) == []


def test_the_scrubbers_cameras_take_a_second_line_only_when_narrow(qtbot, window, study_src):
    """One line where it holds every label whole (a wide window, or the Study dock closed), two where not;
    back to one line when widened again."""
    win = open_and_wait(qtbot, window, study_src, frame=40)
    sc = win.scrubber
    one_line = sc.minimumSizeHint().height()
    _resize(qtbot, win, 1280, 720)
    assert sc.two_rows and sc.minimumSizeHint().height() > one_line
    cams = [_rect_in(lab, sc) for lab in sc.cam_labels]
    frame = _rect_in(sc.frame_label, sc)
    assert all(r.top() >= frame.bottom() for r in cams)        # under the frame's line
    _resize(qtbot, win, 2400, 960)
    qtbot.waitUntil(lambda: sc.width() >= sc.one_row_width(), timeout=3000)
    qtbot.wait(50)
    assert not sc.two_rows
    assert all(abs(_rect_in(lab, sc).center().y() - _rect_in(sc.frame_label, sc).center().y()) <= 1
               for lab in sc.cam_labels)
    assert _scrubber_problems(sc) == []


def _dock_problems(win) -> list[str]:
    dock = win.browser_dock
    out = []
    for key, b in win.browser.button.items():
        r = _rect_in(b, dock)
        if not b.isVisible():
            out.append(f"{key} hidden")
        elif not dock.rect().contains(r):
            out.append(f"{key} at {r} outside the dock {dock.rect()}")
        elif b.width() < b.sizeHint().width():
            out.append(f"{key} {b.width()} px, its text needs {b.sizeHint().width()}")
    buttons = list(win.browser.button.values())
    for i, a in enumerate(buttons):
        for b in buttons[i + 1:]:
            if _rect_in(a, dock).intersects(_rect_in(b, dock)):
                out.append(f"{a.text()!r} overlaps {b.text()!r}")
    return out


def test_the_study_dock_fits_in_280_px_with_every_button(qtbot, window, study_src):
    """The dock narrowed to 280 px (it needed 360 for its button row): the buttons in two rows, each whole
    and inside the dock, and a click on one reaches its action; at its first width, one row."""
    win = open_and_wait(qtbot, window, study_src, frame=40)
    dock = win.browser_dock
    assert dock.minimumSizeHint().width() <= 260
    assert win.browser.button_columns == 4 and _dock_problems(win) == []
    win.resizeDocks([dock], [280], Qt.Orientation.Horizontal)
    qtbot.waitUntil(lambda: dock.width() <= 280, timeout=3000)
    qtbot.wait(50)
    assert win.browser.button_columns == 2
    assert _dock_problems(win) == []
    asked = []
    win.study_tools.ask_subject = lambda *a: asked.append("subject")
    b = win.browser.button["subject"]
    qtbot.mouseClick(b, Qt.MouseButton.LeftButton, pos=b.rect().center())
    assert asked == ["subject"]


def test_a_netbook_window_of_1024_x_600(qtbot, window, study_src):
    """The window takes 1024 × 600 (it stopped at 1133, at 1270 once the Labelling dock was shown): in the
    trial view, in labelling and after it, and on the Study results page, where Table 2.1 goes to a tab
    and a table wider than the page scrolls sideways."""
    win = open_and_wait(qtbot, window, study_src, frame=40)
    assert win.minimumSizeHint().width() <= 1024 and win.minimumSizeHint().height() <= 600
    _resize(qtbot, win, 1024, 600)
    win.labelling.set_mode(True)
    qtbot.waitUntil(lambda: win.labelling.dock.isVisible(), timeout=3000)
    qtbot.wait(100)
    assert (win.width(), win.height()) == (1024, 600)
    win.labelling.set_mode(False)
    qtbot.wait(100)
    assert (win.width(), win.height()) == (1024, 600)
    _resize(qtbot, win, 1024, 600)
    tools = win.results_tools
    with qtbot.waitSignal(tools.resultsReady, timeout=20000):
        tools.show_results()
    qtbot.wait(100)
    assert (win.width(), win.height()) == (1024, 600)
    view = tools.view
    assert not view.reference_beside and view.tabs.indexOf(view.ref_tab_page) >= 0
    for page in view.pages:
        for t in page.tables:
            bar = page.horizontalScrollBar()
            if t.view.width() > page.viewport().width():          # wider than the page: it scrolls to it
                assert bar.maximum() >= t.view.width() - page.viewport().width()
    assert view.tasks_page.tables, "the fixture study has task tables"


def test_the_reference_beside_is_never_narrower_than_table_2_1(qtbot, window, study_src):
    """With room for the widest study table and Table 2.1, the reference stands beside them at least as wide
    as Table 2.1 (no least width holds the window wide any more)."""
    win = open_and_wait(qtbot, window, study_src, frame=40)
    tools = win.results_tools
    with qtbot.waitSignal(tools.resultsReady, timeout=20000):
        tools.show_results()
    view = tools.view
    _resize(qtbot, win, view.widest_table() + view.ref_width + 500, 800)
    assert view.reference_beside and view.side.isVisible()
    assert view.side.width() >= view.ref_width


def _legend_lines(strip) -> int:
    fm = strip.title.fontMetrics()
    return round(strip.title.height() / fm.lineSpacing())


@pytest.mark.parametrize("size", [(1280, 720), (1366, 768), (1024, 600), (1600, 960)])
def test_the_quality_legend_is_one_line(qtbot, window, study_src, size):
    """The legend one line high and whole at its width (it wrapped to 3 lines at 1280), naming every mark;
    its tooltip the whole legend."""
    from app.widgets.quality_strip import LEGEND
    win = open_and_wait(qtbot, window, study_src, frame=40)
    _resize(qtbot, win, *size)
    strip = win.quality
    assert _legend_lines(strip) == 1
    assert strip.title.sizeHint().width() <= strip.title.width()
    assert _plain(LEGEND) in _plain(strip.title.toolTip())
    shown = _plain(strip.title.text())
    assert all(mark in shown for mark in ("▆", "■", "▲", "│"))


def test_the_legend_takes_the_longest_wording_that_fits(qtbot):
    """Alone, at widths from a wide monitor's to a narrow column's: the whole legend where it fits on one line,
    else a shorter wording, always one line."""
    from app.widgets.quality_strip import LEGEND, LEGENDS, QualityStrip
    from app.workbench.state import WorkbenchState
    strip = QualityStrip(WorkbenchState())
    qtbot.addWidget(strip)
    strip.show()
    full = strip.legend_width(LEGEND)
    shown = []
    for width in (full + 20, full - 20, 700, 520, 420):
        strip.resize(width, 100)
        qtbot.wait(20)
        text = strip.title.text()
        shown.append(LEGENDS.index(text))
        assert strip.legend_width(text) <= width
        assert _legend_lines(strip) == 1
    assert shown[0] == 0 and shown[1] > 0 and shown == sorted(shown)
