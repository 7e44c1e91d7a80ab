"""The report PDF's figure pages: a figure not drawn before is drawn onto its
page of the report's own PDF (its fonts embedded once for the whole file),
and that page is kept in the figure cache as a one-page PDF that the next
report showing the figure merges in without drawing."""
from __future__ import annotations

import io

import pytest
from pypdf import PdfReader

from app.core.formats.trial_folder import read_study, read_trial
from app.core.report.figure_cache import FigureCache, figure_key, trial_digest
from app.core.report.study_report import build_study_report, load_study_trials
from app.core.report.trial_report import build_trial_report
from tests.core.fixtures_results import build_study


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("pages")
    build_study(d, n_subjects=1, tasks=("drinking",))
    return d


def _font_objects(pdf) -> dict[str, set]:
    """BaseFont name -> the distinct font objects of that font on the pages, and the
    font types seen."""
    out: dict[str, set] = {}
    for page in PdfReader(pdf).pages:
        fonts = page["/Resources"].get("/Font") or {}
        for ref in fonts.values():
            font = ref.get_object()
            out.setdefault(str(font["/BaseFont"]), set()).add((str(font["/Subtype"]), ref.idnum))
    return out


def test_figures_drawn_in_place_embed_each_font_once(study_dir, tmp_path):
    st = read_study(study_dir)
    tr = read_trial(st.task_trials()[0].path)
    cache = FigureCache(tmp_path / "c")
    build_trial_report(tr).write(tmp_path / "r", ("pdf",), cache=cache)
    fonts = {name: objs for name, objs in _font_objects(tmp_path / "r" / "report.pdf").items() if "DejaVu" in name}
    assert fonts, "no DejaVu font embedded"
    assert all(len(objs) == 1 for objs in fonts.values()), fonts          # once for the text and the figures
    # Type 3 (glyph outlines written by matplotlib, with a ToUnicode map): no fontTools subsetting per report
    assert {t for objs in fonts.values() for t, _ in objs} == {"/Type3"}, fonts
    text = PdfReader(tmp_path / "r" / "report.pdf").pages[0].extract_text()
    assert "Range and arc" in text and "flexion / extension" in text         # the text is still text


def test_a_figure_page_drawn_in_place_is_kept_and_merged_into_the_next_report(study_dir, tmp_path):
    st = read_study(study_dir)
    ref = st.task_trials()[0]
    tr = read_trial(ref.path)
    cache = FigureCache(tmp_path / "c")
    build_trial_report(tr).write(tmp_path / "r", ("pdf",), cache=cache)
    trial_pages = [p.extract_text() for p in PdfReader(tmp_path / "r" / "report.pdf").pages]
    stick = cache.get(figure_key(trial_digest(ref.path), "stick", 1), "pdf")
    assert stick is not None
    kept = PdfReader(io.BytesIO(stick))
    assert len(kept.pages) == 1
    text = kept.pages[0].extract_text()
    assert f"Stick diagrams — {tr.id}" in text and text in trial_pages
    # the study report shows that figure among its examples: merged from the cache, not drawn
    cache.misses = 0
    build_study_report(st, load_study_trials(st)).write(tmp_path / "s", ("pdf",), stem="study_report", cache=cache)
    assert cache.misses == 1               # the range chart only
    study_pages = [p.extract_text() for p in PdfReader(tmp_path / "s" / "study_report.pdf").pages]
    assert text in study_pages
