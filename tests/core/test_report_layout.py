"""The reports read cleanly (issue 13 items 12, 13): the PDF's words do not
overlap and stay inside the margins, headings are never left at the foot of a
page, settings are key / value rows; the HTML's links all resolve, its ids
are unique, it has a viewport and lets wide tables scroll in their own box;
units are in the headers; the sync section shows offset, score and
confidence; wrist ψ is "—" with one note."""
from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from urllib.parse import unquote

import numpy as np
import pytest

from app.core.formats.trial_folder import read_study
from app.core.report.html_writer import prefix_svg_ids
from app.core.report.pdf_layout import MARGIN, MIN_TABLE_PT, PAGE, text_width, wrap_text
from app.core.report.study_report import (
    build_study_report,
    load_study_trials,
    trial_report_links,
)
from app.core.report.trial_report import build_trial_report
from tests.core.fixtures_results import build_study

# PyMuPDF is read in a child process: loaded into the test process, its SWIG runtime breaks
# ezc3d's (the C3D export tests then fail with "Wrong number or type of arguments").
_READ_PDF = r"""
import json, sys
import pymupdf
# word boxes as high as the font size: the report's Type 3 fonts would otherwise give every glyph
# the height of the font's whole bounding box (1.6 em), and lines 1.45 em apart would seem to overlap
pymupdf.TOOLS.set_small_glyph_heights(True)
out = []
for page in pymupdf.open(sys.argv[1]):
    spans = [{"text": s["text"], "size": s["size"], "bbox": list(s["bbox"])}
             for b in page.get_text("dict")["blocks"] for ln in b.get("lines", []) for s in ln["spans"]
             if s["text"].strip()]
    out.append({"w": page.rect.width, "h": page.rect.height, "words": [list(w[:5]) for w in page.get_text("words")],
                "spans": spans, "text": page.get_text()})
print("PAGES " + json.dumps(out))
"""


@pytest.fixture(autouse=True)
def _own_figure_cache(tmp_path, monkeypatch):
    """Each test draws into a figure cache of its own (not the user's)."""
    monkeypatch.setenv("ARMCAP_FIGURE_CACHE", str(tmp_path / "figure-cache"))


def read_pdf(path) -> list[dict]:
    """Per page: width, height (pt), words [x0, y0, x1, y1, text], spans {text, size, bbox}, text."""
    r = subprocess.run([sys.executable, "-c", _READ_PDF, str(path)], capture_output=True, text=True, timeout=120)
    if r.returncode != 0 and "No module named 'pymupdf'" in r.stderr:
        pytest.skip("PyMuPDF (the test extra) reads the PDF's text positions")
    assert r.returncode == 0, r.stderr
    return json.loads(next(ln for ln in r.stdout.splitlines() if ln.startswith("PAGES "))[6:])


TRUE_OFFSET = 3
LAGS = np.arange(-10, 11)


@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    """A 1-subject study; its study report (with the trial reports linked) and
    one trial's report, whose sync.json carries a score curve peaking at the
    trial's true camera-2 offset."""
    d = tmp_path_factory.mktemp("layout")
    build_study(d / "study", n_subjects=1, tasks=("drinking",))
    st = read_study(d / "study")
    ref = st.ref("S01/drinking/1")
    sync_path = ref.path / "sync.json"
    sync = json.loads(sync_path.read_text())
    off = int(sync["offsets"][1])
    scores = np.round(np.exp(-0.5 * ((LAGS - off) / 2.0) ** 2), 4)
    sync["evidence"] = {"method": "motion-correlation", "score": float(scores.max()),
                        "runner_up": {"lag": off + 1, "score": float(scores[LAGS == off + 1][0])},
                        "margin": float(scores.max() - scores[LAGS == off + 1][0]), "verdict": "confident",
                        "lag_range": [int(LAGS[0]), int(LAGS[-1])], "scores": scores.tolist(),
                        "reasons": ["a single clear peak"]}
    sync_path.write_text(json.dumps(sync))
    trials = load_study_trials(st)
    out = d / "out"
    fmts = ("pdf", "html")
    build_trial_report(trials[ref.id]).write(out / "trials/S01/drinking/1", fmts)
    links = [x for x in trial_report_links(st, fmts) if "drinking" in x[1]]   # the one trial report written
    rep = build_study_report(st, trials, trial_links=links, examples=False)
    rep.write(out, fmts, stem="study_report")
    return {"out": out, "study": st, "trial_dir": out / "trials/S01/drinking/1", "offset": off, "study_rep": rep}


# --------------------------------------------------------------------------
# PDF
# --------------------------------------------------------------------------
def _pdfs(reports):
    return [reports["out"] / "study_report.pdf", reports["trial_dir"] / "report.pdf"]


def _overlaps(words) -> list[tuple[str, str]]:
    """Pairs of words whose boxes overlap by more than 0.6 pt each way."""
    b = np.array([w[:4] for w in words])
    out = []
    for i in range(len(b)):
        ox = np.minimum(b[i, 2], b[i + 1:, 2]) - np.maximum(b[i, 0], b[i + 1:, 0])
        oy = np.minimum(b[i, 3], b[i + 1:, 3]) - np.maximum(b[i, 1], b[i + 1:, 1])
        for j in np.flatnonzero((ox > 0.6) & (oy > 0.6)):
            out.append((words[i][4], words[i + 1 + j][4]))
    return out


def test_pdf_words_do_not_overlap_and_stay_inside_the_margins(reports):
    m = MARGIN * 72
    for pdf in _pdfs(reports):
        pages = read_pdf(pdf)
        assert pages[0]["w"] == pytest.approx(PAGE[0] * 72, abs=1)
        for k, page in enumerate(pages):
            words = page["words"]
            assert words, f"{pdf.name} page {k + 1} is empty"
            assert not _overlaps(words), f"{pdf.name} page {k + 1}: overlapping words {_overlaps(words)[:5]}"
            if not _text_page(page, k):
                continue                        # a figure page: matplotlib places its own text
            W, H = page["w"], page["h"]
            for w in words:
                assert w[0] >= m - 1.0 and w[2] <= W - m + 1.0, f"{pdf.name} p{k + 1}: {w[4]!r} past the margin"
                assert w[1] >= m - 4.0 and w[3] <= H - 0.2 * 72, f"{pdf.name} p{k + 1}: {w[4]!r} off the page"


def _text_page(page, k: int) -> bool:
    """Text pages carry the report's footer ("page N"); figure pages do not."""
    return any(w[4] == str(k + 1) for w in page["words"] if w[1] > page["h"] - MARGIN * 72)


def test_pdf_headings_are_kept_with_what_follows_and_tables_are_readable(reports):
    for pdf in _pdfs(reports):
        for k, page in enumerate(read_pdf(pdf)):
            body = [s for s in page["spans"] if s["bbox"][3] < page["h"] - MARGIN * 72]   # not the footer
            heads = [s for s in body if s["size"] >= 11.5]
            for h in heads:
                below = [s for s in body if s["bbox"][1] > h["bbox"][3] + 1]
                assert len(below) >= 1, f"{pdf.name} page {k + 1}: heading {h['text']!r} stranded at the foot"
            if _text_page(page, k):
                small = [s["text"] for s in body if s["size"] < MIN_TABLE_PT - 0.1 and s["size"] < 6.4]
                assert not small, f"{pdf.name} page {k + 1}: text below 6.4 pt {small[:5]}"


def test_pdf_settings_are_key_value_rows(reports):
    text = "".join(p["text"] for p in read_pdf(reports["out"] / "study_report.pdf"))
    assert "detection: threshold" in text and "tracking: gate_px" in text
    assert '{"' not in text                                 # no JSON dumped


def test_wrap_text_breaks_long_words_within_the_width():
    s = "a" * 300 + " short words here " + "x" * 40
    lines = wrap_text(s, 2.0, 7.5)
    assert len(lines) > 3 and "".join(lines).replace(" ", "") == s.replace(" ", "")
    assert all(text_width(ln, 7.5) <= 2.0 + 1e-6 for ln in lines)


# --------------------------------------------------------------------------
# HTML
# --------------------------------------------------------------------------
def _htmls(reports):
    return [reports["out"] / "study_report.html", reports["trial_dir"] / "report.html"]


def test_html_links_resolve_ids_unique_viewport(reports):
    for page in _htmls(reports):
        s = page.read_text()
        assert '<meta name="viewport" content="width=device-width, initial-scale=1">' in s
        ids = re.findall(r'\bid="([^"]+)"', s)
        dup = {i for i in ids if ids.count(i) > 1}
        assert not dup, f"{page.name}: duplicate ids {sorted(dup)[:5]}"
        hrefs = re.findall(r'\bhref="([^"]+)"', s)
        assert hrefs
        for h in hrefs:
            if h.startswith("#"):
                assert h[1:] in ids, f"{page.name}: link {h} has no target"
            else:
                assert (page.parent / unquote(h)).is_file(), f"{page.name}: link {h} names no file"
        # every table in its own scrolling box, a CSV beside it
        assert s.count('<div class="table-wrap">') == s.count("<table ")
        assert re.search(r"div\.table-wrap\{[^}]*overflow-x:auto", s)
        assert re.search(r"@media \(max-width:\s*\d+px\)", s)
        assert s.count('class="csv"') == s.count("<table ")


def test_study_html_links_every_trial_report_and_has_contents(reports):
    s = (reports["out"] / "study_report.html").read_text()
    assert [h for _, h in trial_report_links(reports["study"], ("html",))] == [
        f"trials/{r.subject}/{r.task}/{r.trial}/report.html" for r in reports["study"].trials]
    assert 'href="trials/S01/drinking/1/report.html"' in s
    assert '<nav class="toc"' in s
    assert "tables/sync_offsets.csv" in s or "tables/sync_offsets_summary.csv" in s
    assert len(re.findall(r"<caption>Table 4\.9\.", s)) == 1


def test_units_in_the_headers(reports):
    rep = reports["study_rep"]
    t45 = next(t for t in rep.tables if t.key.startswith("table_4_5"))
    assert {"X (mm)", "Y (mm)", "Z (mm)", "ΔX (mm)", "|Δ| (mm)"} <= set(t45.header)
    t41 = next(t for t in rep.tables if t.key.startswith("table_4_1"))
    assert any(h.endswith("min (°)") for h in t41.header) and "joint" in t41.header


def test_svg_ids_are_prefixed_with_their_references():
    svg = '<svg><defs><path id="g1"/></defs><use xlink:href="#g1"/><g clip-path="url(#c2)"/><clipPath id="c2"/></svg>'
    out = prefix_svg_ids(svg, "f1-")
    assert 'id="f1-g1"' in out and 'xlink:href="#f1-g1"' in out and "url(#f1-c2)" in out


@pytest.mark.skipif(shutil.which("chromium") is None, reason="headless Chromium is not installed")
def test_no_horizontal_page_scroll_at_1280_px_in_chromium(reports, tmp_path):
    for page in _htmls(reports):
        probe = page.parent / "_probe.html"
        probe.write_text(page.read_text().replace(
            "</body>", '<script>addEventListener("load",()=>{document.body.dataset.sw='
            "document.documentElement.scrollWidth;document.body.dataset.cw=document.documentElement.clientWidth})"
            "</script></body>"))
        try:
            dom = subprocess.run(["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                                  f"--user-data-dir={tmp_path / 'chromium'}", "--window-size=1280,900",
                                  "--virtual-time-budget=3000", "--dump-dom", probe.as_uri()],
                                 capture_output=True, text=True, timeout=90).stdout
        finally:
            probe.unlink()
        m = re.search(r'data-sw="(\d+)" data-cw="(\d+)"', dom)
        assert m, f"{page.name}: Chromium gave no layout"
        assert int(m.group(1)) <= int(m.group(2)), f"{page.name} scrolls sideways: {m.group(1)} > {m.group(2)} px"


# --------------------------------------------------------------------------
# content: sync, wrist ψ
# --------------------------------------------------------------------------
def test_trial_sync_section_shows_offset_score_confidence_and_plot(reports):
    d = reports["trial_dir"]
    s = (d / "report.html").read_text()
    assert "evidence:" not in s and "lag_range" not in s
    assert 'id="fig-sync-scores-2"' in s
    rows = (d / "tables" / "sync.csv").read_text().splitlines()
    data = [r.split(",") for r in rows if not r.startswith("#")]
    assert data[0][:3] == ["camera", "offset (frames)", "score"]
    assert data[1][1] == str(reports["offset"]) and data[1][2] == "1.000" and data[1][5] == "confident"


def test_wrist_psi_is_a_dash_with_one_note(reports):
    s = (reports["trial_dir"] / "report.html").read_text()
    assert s.count("cannot be measured with this marker set") == 1
    rows = re.findall(r"<tr><td[^>]*>wrist</td><td[^>]*>ψ</td>(.*?)</tr>", s)
    assert rows and all("—" in r and not re.search(r">−?\d+\.\d<", r) for r in rows)


# --------------------------------------------------------------------------
# figures: 300 dpi PNG files, no text below 8 pt
# --------------------------------------------------------------------------
def test_figures_have_no_text_below_8_pt_and_png_files_are_300_dpi(reports, tmp_path):
    from matplotlib.text import Text

    from app.core.formats.trial_folder import read_trial
    from app.core.report import figures as F
    trial = read_trial(reports["study"].ref("S01/drinking/1").path)
    figs = {"stick": F.stick_figure(trial), "angles": F.angle_figure(trial),
            "sync": F.sync_figure(json.loads((trial.path / "sync.json").read_text())["evidence"], 3)}
    for name, fig in figs.items():
        fig.canvas.draw()
        small = [(t.get_text(), t.get_fontsize()) for t in fig.findobj(Text)
                 if t.get_visible() and t.get_text().strip() and t.get_fontsize() < 8.0]
        assert not small, f"{name}: text below 8 pt {small[:5]}"
    import matplotlib.image as mpimg
    png = F.save_figure(figs["stick"], tmp_path / "stick", ["png"])[0]
    h, w = mpimg.imread(png).shape[:2]
    assert (w, h) == (round(F.A4_LANDSCAPE[0] * 300), round(F.A4_LANDSCAPE[1] * 300))
