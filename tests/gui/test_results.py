"""The study results view and the export tools (offscreen).

The view must show exactly the cells of the core's report tables
(app.core.report), switch Table 4.1 → 4.2 with the initial deviation, and
mark values beyond the normal range of motion; the exports run on a worker,
write real PNG / SVG / PDF / HTML / data files, can be cancelled, and show
their errors.
"""
from __future__ import annotations

import time

import pytest
from PySide6.QtCore import Qt, QTimer
from PySide6.QtGui import QColor

from app.core.formats.trial_folder import read_study, read_trial
from app.core.report import tables as T
from app.core.report.study_report import build_study_report, load_study_trials
from app.core.report.report_table import fmt
from app.core.report.tables_ranges import trial_range_table
from app.widgets.report_tools import ExportDialog, install_results_tools
from app.widgets.results import FLAG_COLOR, FLAG_ROLE, QtResultsView, study_results
from app.workbench.report_jobs import DATA_FORMATS, figure_job
from tests.core.fixtures_results import build_study
from tests.gui.conftest import open_and_wait

pytestmark = pytest.mark.gui
R = Qt.ItemDataRole
BUMP_DEG = 60.0           # added to S01's drinking elbow flexion: beyond the normal range (154.1°)


def _bump(path, column: str, delta: float) -> None:
    """Add ``delta`` to one column of an armcap angle CSV (comments kept)."""
    out, header = [], None
    for ln in path.read_text().splitlines():
        if ln.startswith("#") or not ln.strip():
            out.append(ln)
            continue
        cells = ln.split(",")
        if header is None:
            header = cells
            k = header.index(column)
        elif cells[k] not in ("", "NaN"):
            cells[k] = repr(float(cells[k]) + delta)
        out.append(",".join(cells))
    path.write_text("\n".join(out) + "\n")


@pytest.fixture(scope="module")
def results_study(tmp_path_factory):
    """Two subjects, two tasks, standard takes; S01 drinking's elbow flexion pushed past normal."""
    d = tmp_path_factory.mktemp("results_study")
    build_study(d, n_subjects=2, tasks=("drinking", "fork"))
    t = d / "results" / "S01" / "drinking" / "1"
    for name in ("angles.csv", "angles_corrected.csv"):
        _bump(t / name, "elbow_phi", BUMP_DEG)
    return d


@pytest.fixture(scope="module")
def computed(results_study):
    st = read_study(results_study)
    trials = load_study_trials(st)
    core = build_study_report(st, trials, angles="both", examples=False)       # what the PDF report holds
    return study_results(st), {t.key: t for t in core.tables}, trials


def _cells(w):
    m = w.model
    return [[w.text(r, c) for c in range(m.columnCount())] for r in range(m.rowCount())]


def _core_cells(t):
    return [[t.cell(r, c) for c in range(len(t.columns))] for r in range(len(t.rows))]


def test_results_view_shows_the_core_tables(qtbot, computed):
    res, core, trials = computed
    view = QtResultsView()
    qtbot.addWidget(view)
    view.set_results(res)
    shown = {w.table.key: w for w in view.shown_tables()}
    for key in ("table_4_1_task_ranges_raw", "table_4_3_performance", "table_4_9_required_range_raw",
                "appendix_c_S01_raw", "appendix_c_S02_raw", "table_4_5_static_error", "table_4_6_ruler_static",
                "table_4_7_angle_spread", "table_4_8_ruler_dynamic", "table_2_1_normal_rom"):
        assert key in shown, key
        w, t = shown[key], core[key]
        assert _cells(w) == _core_cells(t), key                       # the very cells of the report
        m = w.model
        assert [m.headerData(c, Qt.Orientation.Horizontal) for c in range(m.columnCount())] == t.columns
    # spot check against the numbers themselves: Table 4.1 shoulder φ drinking max = mean over subjects
    t41 = core["table_4_1_task_ranges_raw"]
    row = next(r for r in t41.data_rows if r[0] == "drinking" and r[1] == "shoulder_phi")
    assert shown["table_4_1_task_ranges_raw"].text(0, 4).startswith(fmt(row[8]))
    # the convention is named once, above the tables (not repeated under each)
    assert "thesis" in view.heading.text() and "Euler" in view.heading.text()
    assert not any("Convention" in w.notes.text() for w in view.shown_tables())
    # a trial's own range table
    tid = "S02/fork/1"
    view.set_current_trial(tid)
    w = view.find_table("trial_ranges_raw")
    assert w is not None and _cells(w) == _core_cells(trial_range_table(T.summarise(trials[tid])))


def test_switch_raw_to_initial_deviation(qtbot, computed):
    res, core, _ = computed
    view = QtResultsView()
    qtbot.addWidget(view)
    view.set_results(res)
    raw = _cells(view.find_table("table_4_1_task_ranges_raw"))
    assert view.angles.isEnabled() and view.find_table("table_4_2_task_ranges_corrected") is None
    with qtbot.waitSignal(view.correctedChanged):
        view.angles.setCurrentIndex(1)                                 # the operator's switch
    assert view.find_table("table_4_1_task_ranges_raw") is None
    corr = _cells(view.find_table("table_4_2_task_ranges_corrected"))
    assert corr == _core_cells(core["table_4_2_task_ranges_corrected"])
    assert corr != raw and [r[:3] for r in corr] == [r[:3] for r in raw]       # same rows, other values
    for key in ("table_4_9_required_range_corrected", "appendix_c_S01_corrected"):
        assert _cells(view.find_table(key)) == _core_cells(core[key])
    assert "Table 4.2" in view.heading.text()
    view.set_corrected(False)
    assert _cells(view.find_table("table_4_1_task_ranges_raw")) == raw


def test_values_beyond_normal_range_are_flagged(qtbot, computed):
    res, core, _ = computed
    view = QtResultsView()
    qtbot.addWidget(view)
    view.set_results(res)
    for key in ("appendix_c_S01_raw", "table_4_1_task_ranges_raw"):
        t = core[key]
        assert t.flags, f"{key}: the bumped elbow flexion should be flagged by the core"
        w = view.find_table(key)
        m = w.model
        for r in range(m.rowCount()):
            for c in range(m.columnCount()):
                i = m.index(r, c)
                if (r, c) in t.flags:
                    assert m.data(i, FLAG_ROLE) and m.data(i).endswith("*")
                    assert m.data(i, R.ForegroundRole).color() == QColor(FLAG_COLOR)
                    assert m.data(i, R.BackgroundRole) is not None and "normal range" in m.data(i, R.ToolTipRole)
                else:
                    assert not m.data(i, FLAG_ROLE) and m.data(i, R.ForegroundRole) is None
        assert "beyond the normal range" in w.notes.text()
    s02 = view.find_table("appendix_c_S02_raw")
    assert not core["appendix_c_S02_raw"].flags and not any(
        s02.model.data(s02.model.index(r, c), FLAG_ROLE) for r in range(8) for c in range(s02.model.columnCount()))


def test_figure_job_writes_png_svg_pdf(tmp_path, study_src):
    folder = study_src / "results" / "S01" / "drinking" / "1"
    ticks = []
    for kind, ext, magic in (("sticks", "png", b"\x89PNG"), ("angles", "svg", b"<?xml"), ("angles", "pdf", b"%PDF")):
        out = figure_job(folder, kind, tmp_path / f"fig_{kind}.{ext}", progress=lambda d, t: ticks.append(d),
                         should_stop=lambda: False)
        (p,) = out.written
        assert p == tmp_path / f"fig_{kind}.{ext}" and p.stat().st_size > 2000
        assert p.read_bytes()[:5].startswith(magic)
    assert ticks[-1] == 3


# --------------------------------------------------------------------------
# in the workbench window
# --------------------------------------------------------------------------
def _tools(win):
    return getattr(win, "results_tools", None) or install_results_tools(win)


def _run(qtbot, tools, start, timeout=60000):
    with qtbot.waitSignal(tools.jobFinished, timeout=timeout) as sig:
        assert start() is not None
    assert not tools.busy and tools.progress_dialog is None
    return sig.args[0]


def test_results_page_and_menu_in_the_window(qtbot, window, study_src):
    tools = _tools(window)
    names = [a.text().replace("&", "") for a in window.menuBar().actions()]
    assert "Results" in names
    acts = {a.objectName() for a in tools.menu.actions()}
    assert {"action_study_results", "action_export_sticks", "action_export_angles", "action_export_trial_report",
            "action_export_study_report", "action_export_trial_data", "action_export_study_data"} <= acts
    assert not tools.view.isVisible() and not tools.shown
    open_and_wait(qtbot, window, study_src)
    heights = {k: pw.height() for k, pw in window.angles.plots.items()}
    videos = [v.height() for v in window.views]
    with qtbot.waitSignal(tools.resultsReady, timeout=20000) as sig:
        tools.show_results()
    res = sig.args[0]
    assert tools.view.isVisible() and list(res.trials) == ["S01/drinking/1"]
    assert window.pages.currentWidget() is tools.view and not window.trial_page.isVisible()
    window.show_page(window.trial_page)                                 # back: nothing squeezed by the tables
    qtbot.wait(50)
    assert {k: pw.height() for k, pw in window.angles.plots.items()} == heights
    assert [v.height() for v in window.views] == videos
    trial = read_trial(study_src / "results" / "S01" / "drinking" / "1")
    w = tools.view.find_table("trial_ranges_raw")
    assert _cells(w) == _core_cells(trial_range_table(T.summarise(trial)))
    assert not tools.view.angles.isEnabled()                 # no standard take: no Table 4.2
    assert _cells(tools.view.find_table("table_4_1_task_ranges_raw"))[0][0] == "shoulder"


def test_tables_whole_and_the_reference_beside_or_in_a_tab(qtbot, computed):
    """Every table as wide as its cells (no column cut): with room, Table 2.1 beside the study
    tables; in a narrower dock, its own tab, so the widest study table is not cut."""
    res, _core, _trials = computed
    view = QtResultsView()
    qtbot.addWidget(view)
    view.set_results(res)
    wide = view.widest_table() + view.ref_width + 200
    view.resize(wide, 700)
    view.show()
    qtbot.wait(20)
    assert view.reference_beside and view.side.isVisible()
    view.resize(view.widest_table() + 120, 700)
    qtbot.wait(20)
    assert not view.reference_beside and not view.side.isVisible()
    assert view.tabs.tabText(view.tabs.count() - 1) == "Reference (Table 2.1)"
    t41 = view.find_table("table_4_1_task_ranges_raw")
    assert t41.view.width() <= view.tasks_page.viewport().width()      # whole, no sideways scrolling
    for w in view.shown_tables():                                      # columns sized to their content
        hh = w.view.horizontalHeader()
        assert all(hh.sectionSize(c) >= w.view.sizeHintForColumn(c) for c in range(w.model.columnCount()))
    view.resize(wide, 700)
    qtbot.wait(20)
    assert view.reference_beside and view.tabs.indexOf(view.ref_tab_page) < 0


def test_export_figure_asks_before_overwriting(qtbot, window, study_src, tmp_path):
    tools = _tools(window)
    open_and_wait(qtbot, window, study_src)
    target = tmp_path / "sticks.svg"
    tools.ask_figure_path = lambda kind, suggestion: target
    asked = []
    tools.ask_overwrite = lambda paths: asked.append(paths) or False
    out = _run(qtbot, tools, lambda: tools.figure_action("sticks"))
    assert out.written == [target] and target.stat().st_size > 2000 and not asked
    before = target.stat().st_mtime_ns
    assert tools.figure_action("sticks") is None                       # asked, said no: nothing done
    assert asked == [[target]] and target.stat().st_mtime_ns == before
    tools.ask_overwrite = lambda paths: True
    out = _run(qtbot, tools, lambda: tools.figure_action("sticks"))
    assert out.written == [target] and target.stat().st_mtime_ns != before
    # no initial deviation in this trial: the error reaches the operator
    n = len(window.errors)
    out = _run(qtbot, tools, lambda: tools.export_figure("angles_corrected", tmp_path / "c.png"))
    assert out is None and len(window.errors) == n + 1 and "initial deviation" in window.errors[-1][1]


def test_study_report_on_a_worker_and_cancel(qtbot, window, study_src, tmp_path):
    tools = _tools(window)
    open_and_wait(qtbot, window, study_src)
    ticks = []
    timer = QTimer()
    timer.timeout.connect(lambda: ticks.append(time.perf_counter()))
    timer.start(20)
    t0 = time.perf_counter()
    out = _run(qtbot, tools, lambda: tools.export_study_report(tmp_path / "rep", ["pdf", "html"]))
    dt = time.perf_counter() - t0
    timer.stop()
    assert not out.cancelled and not out.errors
    for name in ("study_report.pdf", "study_report.html"):
        p = tmp_path / "rep" / name
        assert p in out.written and p.stat().st_size > 5000
    assert (tmp_path / "rep" / "study_report.pdf").read_bytes()[:4] == b"%PDF"
    assert any(p.parent.name == "tables" for p in out.written)
    assert len(ticks) >= max(3, 0.2 * dt / 0.02)                # the event loop kept running meanwhile
    # the same again, cancelled at its first progress report
    tools.jobProgress.connect(lambda d, t: tools.cancel_job())
    out = _run(qtbot, tools, lambda: tools.export_study_report(tmp_path / "rep2", ["pdf", "html"]))
    assert out.cancelled and not (tmp_path / "rep2" / "study_report.pdf").exists()
    assert "cancelled" in window.statusBar().currentMessage()


def test_export_errors_are_shown_and_logged(qtbot, window, study_src, tmp_path):
    tools = _tools(window)
    open_and_wait(qtbot, window, study_src)
    (tmp_path / "blocker").write_text("a file where the output folder should go")
    n = len(window.errors)
    with qtbot.waitSignal(tools.jobFailed, timeout=30000):
        out = _run(qtbot, tools, lambda: tools.export_trial_data(tmp_path / "blocker" / "out", ["csv"]))
    assert out is None
    title, msg = window.errors[n]
    assert "trial data" in title and "failed" in title and msg
    assert "failed" in window.log_file.read_text()


def test_data_exports_from_the_window(qtbot, window, study_src, tmp_path):
    tools = _tools(window)
    tools.batch_workers = 1                                         # in this process: no pool start-up
    open_and_wait(qtbot, window, study_src)
    out = _run(qtbot, tools, lambda: tools.export_trial_data(tmp_path / "trial", ["csv", "c3d", "trc", "dltdv"]))
    names = {p.name for p in out.written}
    assert {"points3d.csv", "angles.csv", "S01_drinking_1.c3d", "S01_drinking_1.trc", "S01_drinking_1.mot",
            "S01_drinking_1_xypts.csv"} <= names
    assert all(p.stat().st_size > 0 for p in out.written)
    # the export dialog's answer, then the overwrite question
    tools.ask_export = lambda kind, suggestion: (tmp_path / "trial", ["c3d"], False)
    asked = []
    tools.ask_overwrite = lambda paths: asked.append(paths) or False
    assert tools.export_action("trial_data") is None and asked == [[tmp_path / "trial" / "S01_drinking_1.c3d"]]
    out = _run(qtbot, tools, lambda: tools.export_study_data(tmp_path / "study", ["csv", "trc"]))
    assert not out.errors and (tmp_path / "study" / "S01" / "drinking" / "1" / "points3d.csv").exists()
    assert (tmp_path / "study" / "S01" / "drinking" / "1" / "S01_drinking_1.trc").exists()
    assert any(p.parent == tmp_path / "study" / "tables" for p in out.written)


def test_export_dialog_answers(qtbot, tmp_path):
    dlg = ExportDialog("Export study data…", tmp_path / "out", DATA_FORMATS, ("csv",), "an option")
    qtbot.addWidget(dlg)
    dlg.boxes["c3d"].setChecked(True)
    dlg.option.setChecked(True)
    assert dlg.request() == (tmp_path / "out", ["csv", "c3d"], True)


def test_the_windows_study_tables_leave_a_check_out(qtbot, window, results_study):
    """A trial marked as a check of the tracker (as the demo's occlusion take) is left out of the
    window's task tables, as it is out of ``armcap study process`` / ``armcap report``."""
    from app.workbench.project_import import open_project
    tools = _tools(window)
    project = open_project(results_study)
    check = project.trial("S02/fork/1")
    check.check = True
    window.state.set_project(project)
    study = tools.current_study()
    ids = [r.id for r in study.task_trials()]
    assert "S02/fork/1" not in ids and "S01/fork/1" in ids and "S02/drinking/1" in ids
    assert "S02/fork/1" in [r.id for r in study.trials]               # listed, apart


def test_one_sample_count_in_trial_json_and_the_study_table(computed, results_study):
    """Table 4.3's processed samples are the rows each trial.json lists (the trial report's and the window's
    count), not the samples with a value in the task window."""
    import json

    import numpy as np
    _res, core, trials = computed
    t43 = core["table_4_3_performance"]
    h = t43.data_header
    st = read_study(results_study)
    for row in t43.data_rows:
        refs = [r for r in st.task_trials() if r.task == row[0]]
        counts = [len(json.loads((r.path / "trial.json").read_text())["frames"]) for r in refs]
        assert row[h.index("processed_samples_mean")] == pytest.approx(np.mean(counts))
        assert all(len(trials[r.id].frames) == n for r, n in zip(refs, counts))
