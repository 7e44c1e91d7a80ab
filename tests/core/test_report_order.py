"""The reports' reading order, titles and counts, the narrow-screen HTML, and
the figure cache (a figure drawn once; only what changed drawn again)."""
from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest
from pypdf import PdfReader

from app.core.formats.trial_folder import read_study, read_trial
from app.core.report.figure_cache import FigureCache, trial_digest
from app.core.report.study_report import (
    build_study_report,
    load_study_trials,
    write_study_report,
)
from app.core.report.trial_report import build_trial_report, trial_report_job
from tests.core.fixtures_results import build_study


@pytest.fixture(autouse=True)
def _own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("ARMCAP_FIGURE_CACHE", str(tmp_path / "figure-cache"))


@pytest.fixture(scope="module")
def one_subject(tmp_path_factory):
    """One subject, one task take (drinking) in a study that lists three tasks."""
    d = tmp_path_factory.mktemp("one")
    build_study(d, n_subjects=1, tasks=("drinking",))
    meta = json.loads((d / "study.json").read_text())
    meta["tasks"] = ["drinking", "fork", "spoon"]
    (d / "study.json").write_text(json.dumps(meta))
    return d


def _pages(pdf: Path) -> list[str]:
    return [p.extract_text() or "" for p in PdfReader(pdf).pages]


def test_trial_report_opens_with_results_and_ends_with_settings(one_subject, tmp_path):
    st = read_study(one_subject)
    tr = read_trial(st.task_trials()[0].path)
    build_trial_report(tr).write(tmp_path / "r", ("pdf",))
    pages = _pages(tmp_path / "r" / "report.pdf")
    assert "Range and arc" in pages[0] and "Trial report" in pages[0]
    assert "Settings used" not in pages[0] and "detection" not in pages[0]
    assert "Appendix: settings used" in pages[-1] or "Appendix: settings used" in pages[-2]
    # a heading is kept with the start of its table (not left at the foot of the page before it)
    assert all("Settings used" in p for p in pages if "Appendix: settings used" in p)
    # the figure pages (merged one-page PDFs) come after the results, before the appendix
    figs = [k for k, p in enumerate(pages) if "Stick diagrams —" in p or "Angle–time graphs —" in p]
    settings = next(k for k, p in enumerate(pages) if "Appendix: settings used" in p)
    assert len(figs) == 3 and 0 < min(figs) and max(figs) < settings


def test_study_report_counts_and_order(one_subject, tmp_path):
    st = read_study(one_subject)
    rep = build_study_report(st, load_study_trials(st))
    assert rep.subtitle.startswith("1 subject, 1 task, 1 task take;")
    heads = [b.text for b in rep.blocks if b.kind == "heading"]
    assert heads[0] == "Range and arc per task" and heads[-1] == "Appendix: study and settings"
    settings = next(t for t in rep.tables if t.key == "study_settings")
    rows = dict((r[0], r[1]) for r in settings.rows)
    assert rows["tasks"] == "drinking from a cup"
    assert rows["trials"] == "1 task take, 1 standard-position take"
    rep.write(tmp_path / "s", ("pdf",), stem="study_report")
    first = _pages(tmp_path / "s" / "study_report.pdf")[0]
    assert "Table 4.1" in first and "Study and settings" not in first


def test_a_trial_without_subject_or_task_is_titled_by_its_folder(one_subject, tmp_path):
    src = Path(read_study(one_subject).task_trials()[0].path)
    dst = tmp_path / "bench_take_03"
    shutil.copytree(src, dst)
    meta = json.loads((dst / "trial.json").read_text())
    meta["subject"], meta["task"] = "", ""
    (dst / "trial.json").write_text(json.dumps(meta))
    assert build_trial_report(read_trial(dst)).title == "Trial report — bench_take_03"


def test_wrist_psi_by_one_rule_in_trial_and_study_tables(one_subject):
    st = read_study(one_subject)
    trials = load_study_trials(st)
    trial_rep = build_trial_report(trials[st.task_trials()[0].id])
    study_rep = build_study_report(st, trials)
    cells = []
    for t in trial_rep.tables + study_rep.tables:
        if t.key.startswith(("trial_ranges", "table_4_1", "table_4_2")):
            row = next(r for r in t.rows if r[0] == "wrist" and r[1] == "ψ")
            cells += [c for c in row[3:] if c != ""]
    assert cells and set(cells) == {"—"}


def test_html_tables_stack_and_figures_keep_their_size(one_subject, tmp_path):
    st = read_study(one_subject)
    rep = build_study_report(st, load_study_trials(st))
    rep.write(tmp_path / "h", ("html",), stem="study_report")
    page = (tmp_path / "h" / "study_report.html").read_text()
    assert "@media (max-width:1000px)" in page and "table.stack td::before{content:attr(data-label)" in page
    assert "@media (max-width:600px){table.stack-phone" in page
    from app.core.report.report_table import STACK_WIDTH_PX
    for t in (t for t in rep.tables if t.in_document):
        m = re.search(rf'<table class="([^"]*)" id="[^"]*{t.key.replace("_", "-").lower()}"', page)
        assert ("stack" in m.group(1).split()) == (t.html_width_px() > STACK_WIDTH_PX), t.key
    assert 'class="data stack stack-phone"' in page             # Table 4.7 (a column per rotation)
    assert 'data-label="drinking min (°)"' in page      # the header's lines joined, units added
    assert page.count('<figure id="fig-') == page.count('class="wide"') + page.count('style="max-width:')


def test_figures_are_drawn_once_and_again_only_when_a_file_changes(one_subject, tmp_path):
    st = read_study(one_subject)
    ref = st.task_trials()[0]
    tr = read_trial(ref.path)
    cache = FigureCache(tmp_path / "c")
    build_trial_report(tr).write(tmp_path / "a", ("pdf", "html", "svg"), cache=cache)
    drawn_first = cache.misses
    assert drawn_first > 0
    cache.misses = cache.hits = 0
    build_trial_report(tr).write(tmp_path / "b", ("pdf", "html", "svg"), cache=cache)
    assert cache.misses == 0 and cache.hits == drawn_first
    for f in ("stick_diagrams.svg", "angles_raw.svg"):
        assert (tmp_path / "a" / "figures" / f).read_bytes() == (tmp_path / "b" / "figures" / f).read_bytes()
    # the study report's example figures are the trial report's
    cache.misses = 0
    build_study_report(st, load_study_trials(st)).write(tmp_path / "s", ("pdf", "html", "svg"), stem="study_report",
                                                        cache=cache)
    assert cache.misses == 2          # the range chart: PDF and SVG; the example trial's figures were drawn
    # a changed result file draws that trial's figures again
    copy = tmp_path / "t"
    shutil.copytree(ref.path, copy)
    before = trial_digest(copy)
    with open(copy / "points3d.csv", "a") as f:
        f.write("\n")
    assert trial_digest(copy) != before
    cache.misses = 0
    build_trial_report(read_trial(copy)).write(tmp_path / "d", ("pdf",), cache=cache)
    assert cache.misses > 0


def test_unchanged_reports_come_back_from_the_cache(one_subject, tmp_path):
    st = read_study(one_subject)
    ref = st.task_trials()[0]
    job = {"path": str(ref.path), "outdir": str(tmp_path / "tr"), "formats": ["pdf", "html"], "overwrite": True}
    first = trial_report_job(job)
    html1 = (tmp_path / "tr" / "report.html").read_bytes()
    (tmp_path / "tr" / "report.html").unlink()
    second = trial_report_job(job)
    html2 = (tmp_path / "tr" / "report.html").read_bytes()
    made = re.compile(rb'<time class="made"[^<]*</time>')
    assert sorted(first) == sorted(second) and made.sub(b"", html2) == made.sub(b"", html1)   # but its own time
    a = write_study_report(st, tmp_path / "st", ["pdf"], overwrite=True)
    b = write_study_report(st, tmp_path / "st", ["pdf"], overwrite=True)
    assert [p.name for p in a] == [p.name for p in b]
    # refusal without --force is kept when the report comes from the cache
    from app.core.errors import ArmcapError
    with pytest.raises(ArmcapError, match="already exists"):
        trial_report_job(dict(job, overwrite=False))


def test_stick_figure_text_stays_on_the_page(one_subject):
    """Every note, title and axis label of the stick diagrams (the image-plane note too) ends inside the figure."""
    from app.core.report import figures as F
    tr = read_trial(read_study(one_subject).task_trials()[0].path)
    fig = F.stick_figure(tr)
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    W = fig.get_figwidth() * fig.dpi
    texts = list(fig.texts) + [t for ax in fig.axes for t in (*ax.texts, ax.title, ax.xaxis.label, ax.yaxis.label)]
    texts = [t for t in texts if t.get_text().strip() and t.get_visible()]
    assert any("Image planes" in t.get_text() for t in texts)
    for t in texts:
        bb = t.get_window_extent(r)
        assert bb.x0 >= 0 and bb.x1 <= W, (t.get_text()[:40], bb.x1, W)



def test_a_settings_list_is_split_where_a_data_table_moves_to_the_next_page():
    """On a page more than half full, a table that fits on a page of its own starts on the next
    page; a list of settings (read down, not across) starts here and is continued."""
    from app.core.report.pdf_layout import PdfFlow
    from app.core.report.report_table import ReportTable
    rows = [[f"detection: setting {k}", str(k)] for k in range(30)]
    listing = ReportTable(key="settings", title="Settings used", columns=["setting", "value"], rows=rows)
    grid = ReportTable(key="grid", title="A grid", columns=["setting", "value (mm)"], rows=rows)
    flow = PdfFlow(None, "t")
    flow._new()
    flow.y = 0.6 * flow.bottom                      # the page is more than half full
    room = flow.bottom - flow.y
    whole = flow.table_start_height(grid)
    assert whole > room and whole < flow.bottom      # too tall for here, not for a page: moved whole
    assert flow.table_start_height(listing) < room   # the list starts here
