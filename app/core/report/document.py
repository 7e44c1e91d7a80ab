"""A report document and its files: the document model (headings, text,
tables, figures, small plots, links) that the trial and the study reports
fill (:mod:`.trial_report`, :mod:`.study_report`), written as self-contained
HTML (figures inline as SVG, or base64 PNG; :mod:`.html_writer`) and as PDF
(text and tables flowed onto A4 landscape pages, then the figures;
:mod:`.pdf_layout`), plus the figures as PNG / SVG / PDF files and every
table as CSV — drawn once, or taken from the :mod:`.figure_cache`; a report
folder is written as one transaction, in steps a progress dialog can follow
and stop.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from app.core.errors import ArmcapError
from app.core.files.atomic import atomic_write_bytes
from app.core.report import figures as F
from app.core.report import html_writer
from app.core.report.figure_cache import FigureCache
from app.core.report.made_stamp import made_now, restamp_pdf, stamp_html, stamp_pdf
from app.core.report.pdf_layout import page_pdfs, write_pdf_pages
from app.core.report.report_table import ReportTable


@dataclass
class Block:
    kind: str                                  # heading | text | pre | table | figure | plot | links
    text: str = ""
    level: int = 2
    table: ReportTable | None = None
    figure: Callable | None = None             # () -> matplotlib Figure (figure; plot: for the HTML)
    key: str = ""
    caption: str = ""
    draw: Callable | None = None               # plot: draw(ax) in place on a PDF page
    size: tuple = (5.0, 2.0)                   # plot: (w, h) inches
    cache_key: str = ""                        # figure / plot: key of its drawings in the figure cache
    items: list = field(default_factory=list)  # links: [(text, relative href)]


@dataclass
class Report:
    title: str
    subtitle: str = ""
    blocks: list[Block] = field(default_factory=list)
    csv_tables: list[ReportTable] = field(default_factory=list)     # CSV-only tables
    cache_pages: bool = False      # keep each PDF page of text in the figure cache (a study report: most
                                   # of its pages stay the same when one trial changes)

    def heading(self, text: str, level: int = 2) -> None:
        self.blocks.append(Block("heading", text, level))

    def text(self, text: str) -> None:
        self.blocks.append(Block("text", text))

    def pre(self, text: str) -> None:
        self.blocks.append(Block("pre", text))

    def table(self, t: ReportTable | None) -> None:
        if t is None:
            return
        if t.in_document:
            self.blocks.append(Block("table", table=t))
        else:
            self.csv_tables.append(t)

    def figure(self, key: str, factory: Callable, caption: str = "", cache_key: str = "") -> None:
        """A figure on a page of its own; ``cache_key`` (:func:`.figure_cache.figure_key`)
        names what it is drawn from, so that a drawing of it is reused."""
        self.blocks.append(Block("figure", key=key, figure=factory, caption=caption, cache_key=cache_key))

    def plot(self, key: str, draw: Callable, size: tuple, factory: Callable, caption: str = "",
             cache_key: str = "") -> None:
        """A small plot in the flow of the text: ``draw(ax)`` on the PDF page,
        ``factory()`` -> Figure for the HTML."""
        self.blocks.append(Block("plot", key=key, draw=draw, size=size, figure=factory, caption=caption,
                                 cache_key=cache_key))

    def links(self, items: list[tuple[str, str]]) -> None:
        """A list of links to files beside the report (HTML; the PDF lists them)."""
        if items:
            self.blocks.append(Block("links", items=list(items)))

    @property
    def tables(self) -> list[ReportTable]:
        return [b.table for b in self.blocks if b.kind == "table"] + list(self.csv_tables)

    @property
    def figure_keys(self) -> list[str]:
        return [b.key for b in self.blocks if b.kind == "figure"]

    # -- outputs -------------------------------------------------------------
    def draw_figures(self, formats=("pdf", "html"), cache: FigureCache | None = None) -> dict:
        """key -> {format: bytes} of every figure and plot, for the given
        report formats (:func:`drawings_needed`); each figure is drawn once,
        and not at all when the cache holds its drawings (a PDF page the
        cache lacks is left to :meth:`write_pdf`: see :func:`draw_block`).
        Pass the result to :func:`release_figures` when done."""
        cache = cache if cache is not None else FigureCache()
        fig_fmts = [f for f in ("svg", "png") if f in formats]
        return {b.key: draw_block(b, drawings_needed(b, formats, fig_fmts), cache)
                for b in self.blocks if b.kind in ("figure", "plot")}

    def write(self, outdir, formats=("pdf", "html"), overwrite: bool = False, stem: str = "report",
              tables: bool = True, cache: FigureCache | None = None) -> list[Path]:
        """All requested outputs into ``outdir``: ``<stem>.pdf``, ``<stem>.html``,
        ``figures/<key>.<png|svg>`` and ``tables/<key>.csv``."""
        written, _ = write_report_steps(self, outdir, formats, overwrite, stem, tables=tables, cache=cache)
        return written

    def write_html(self, path, overwrite: bool = False, embed: str = "svg", drawn: dict | None = None,
                   csv_dir: str | None = None, made=None) -> Path:
        """Self-contained HTML (:mod:`.html_writer`): tables as HTML tables (each
        linked to ``csv_dir/<key>.csv`` when given), figures inline (SVG or base64 PNG)."""
        from app.core.formats.export import check_targets
        path = Path(path)
        check_targets([path], overwrite)
        if drawn is None:
            drawn = self.draw_figures(("html", "png") if embed == "png" else ("html",))
        return html_writer.write_html(self, path, drawn, embed=embed, csv_dir=csv_dir, made=made or made_now())

    def write_pdf(self, path, overwrite: bool = False, drawn: dict | None = None,
                  cache: FigureCache | None = None, made=None) -> int:
        """PDF via PdfPages (page layout: :mod:`.pdf_layout`); returns the number of pages.
        A figure whose one-page PDF ``drawn`` does not hold is drawn onto its
        page of this file, and that page then kept in ``cache`` (when given)
        for the next report that shows the figure.  Every page of text is stamped with
        the time ``made`` (default now: :mod:`.made_stamp`), the figure pages excepted."""
        from app.core.formats.export import check_targets
        path = Path(path)
        check_targets([path], overwrite)
        own = drawn is None
        if own:
            cache = cache if cache is not None else FigureCache()
            drawn = self.draw_figures(("pdf",), cache)
        try:
            pages = {k: d["pdf"] if "pdf" in d else d["figure"] for k, d in drawn.items()
                     if "pdf" in d or "figure" in d}
            placed: dict = {}
            text_pages: list = []
            page_keys: dict = {}
            n = write_pdf_pages(self, path, pages, placed, text_pages, page_keys=page_keys,
                                page_cache=cache if self.cache_pages else None)
            if cache is not None:
                keys = {b.key: b.cache_key for b in self.blocks if b.kind == "figure"}
                cuts = {keys[k]: i for k, i in placed.items() if keys.get(k)} | page_keys
                for k, data in page_pdfs(path, cuts).items():
                    cache.put(k, "pdf", data)
            atomic_write_bytes(path, stamp_pdf(path.read_bytes(), made or made_now(), text_pages))
        finally:
            if own:
                release_figures(drawn)
        return n


def drawings_needed(b: Block, formats, fig_fmts) -> set[str]:
    """The drawings of a figure or plot block the report formats use: SVG for
    the HTML, a one-page PDF for a figure of the PDF (a plot is drawn on the
    page itself), and the SVG / PNG figure files."""
    need = {"svg"} if "html" in formats else set()
    if b.kind == "figure":
        need |= {"pdf"} if "pdf" in formats else set()
        need |= set(fig_fmts)
    return need


def draw_block(b: Block, need: set[str], cache: FigureCache) -> dict:
    """{format: bytes} of one figure block: from the cache where it has them,
    else the figure made once and drawn in each missing format (and kept).
    A PDF page the cache lacks is not drawn as a PDF of its own (which would
    embed its fonts once more): the figure itself is returned under
    ``'figure'`` for the report's PDF to draw in place (:meth:`Report.write_pdf`),
    which keeps that page in the cache; :func:`release_figures` frees it."""
    out = {f: cache.get(b.cache_key, f) for f in sorted(need)}
    missing = [f for f, v in out.items() if v is None]
    if missing:
        fig = b.figure()
        in_place = "pdf" in missing
        try:
            for f in missing:
                if f == "pdf":
                    continue
                out[f] = F.figure_bytes(fig, f)
                cache.put(b.cache_key, f, out[f])
        finally:
            if not in_place:
                fig.clear()
        if in_place:
            del out["pdf"]
            out["figure"] = fig
    return out


def release_figures(drawn: dict) -> None:
    """Free the figures :func:`draw_block` left for drawing in place."""
    for d in drawn.values():
        fig = d.pop("figure", None)
        if fig is not None:
            fig.clear()




def write_stored_report(cache: FigureCache, key: str, out: Path, overwrite: bool) -> list[Path] | None:
    """Write a report kept in the cache into ``out`` (one transaction, nothing
    replaced without ``overwrite``); None when the cache does not hold it."""
    files = cache.get_files(key)
    if files is None:
        return None
    return write_report_files(out, files, overwrite)


def write_report_files(out: Path, files: dict[str, bytes], overwrite: bool) -> list[Path]:
    """A report's files (relative name -> bytes) into ``out`` as one transaction
    (nothing replaced without ``overwrite``), its PDF and HTML stamped with the
    time now (:mod:`.made_stamp`)."""
    from app.core.files.transaction import write_outputs

    def write(d: Path):
        paths = []
        made = made_now()
        for name, data in files.items():
            if name.endswith(".pdf"):
                data = restamp_pdf(data, made) or stamp_pdf(data, made)
            elif name.endswith(".html"):
                data = stamp_html(data.decode("utf-8"), made).encode("utf-8")
            (d / name).parent.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(d / name, data)
            paths.append(d / name)
        return paths, False
    written, _ = write_outputs(out, overwrite, write)
    return written


def write_report_steps(rep: "Report", outdir, formats=("pdf", "html"), overwrite: bool = False,
                       stem: str = "report", tables: bool = True, should_stop=None, note=None,
                       add_steps=None, tick=None, cache: FigureCache | None = None) -> tuple[list[Path], bool]:
    """Write a report's files in steps (each figure drawn or taken from the
    figure cache, each file written), with a stop check between steps;
    returns (written paths, cancelled).

    ``add_steps(n)`` announces the number of steps, ``tick()`` reports one
    done, ``note(text)`` says what is being done — for a progress dialog.
    Nothing is overwritten without ``overwrite`` (checked before any work).
    The folder is written as one transaction (app.core.files.transaction): it
    holds the old report or the new one; a cancelled run leaves the old one."""
    from app.core.files.transaction import write_outputs
    cache = cache if cache is not None else FigureCache()
    done = write_outputs(outdir, overwrite, lambda d: _write_report_steps(
        rep, d, outdir, formats, overwrite, stem, tables, should_stop, note, add_steps, tick, cache))
    if cache.root is not None:
        cache.trim()                        # within its size limit, the entries used longest ago out
    return done


def _write_report_steps(rep, out, final, formats, overwrite, stem, tables, should_stop, note, add_steps, tick,
                        cache):
    from app.core.formats.export import check_targets
    stop = should_stop or (lambda: False)
    note = note or (lambda _t: None)
    tick = tick or (lambda: None)
    out, final = Path(out), Path(final)
    bad = [f for f in formats if f not in ("pdf", "html", "svg", "png")]
    if bad:
        raise ArmcapError(f"unknown report format(s) {', '.join(bad)}; choose pdf, html, svg, png")
    fig_fmts = [f for f in ("svg", "png") if f in formats]
    planned = [final / f"{stem}.{f}" for f in ("pdf", "html") if f in formats]
    planned += [final / "figures" / f"{k}.{f}" for k in rep.figure_keys for f in fig_fmts]
    if tables:
        planned += [final / "tables" / f"{t.key}.csv" for t in rep.tables]
    check_targets(planned, overwrite)
    blocks = [b for b in rep.blocks if b.kind in ("figure", "plot")]
    file_keys = set(rep.figure_keys)
    if add_steps:
        add_steps(len(blocks) + len(file_keys) * bool(fig_fmts) + ("pdf" in formats) + ("html" in formats) + bool(tables))
    drawn: dict = {}
    try:
        return _draw_and_write(rep, out, formats, stem, tables, stop, note, tick, cache, blocks, fig_fmts, drawn)
    finally:
        release_figures(drawn)


def _draw_and_write(rep, out, formats, stem, tables, stop, note, tick, cache, blocks, fig_fmts, drawn):
    written = []
    made = made_now()                       # one time for the PDF and the HTML of this report
    for b in blocks:
        if stop():
            return written, True
        note(f"drawing {b.key}")
        drawn[b.key] = draw_block(b, drawings_needed(b, formats, fig_fmts), cache)
        tick()
    for f in ("pdf", "html"):
        if f in formats:
            if stop():
                return written, True
            note(f"writing {stem}.{f}")
            if f == "html":
                rep.write_html(out / f"{stem}.{f}", overwrite=True, drawn=drawn, csv_dir="tables" if tables else None,
                               made=made)
            else:
                rep.write_pdf(out / f"{stem}.{f}", overwrite=True, drawn=drawn, cache=cache, made=made)
            written.append(out / f"{stem}.{f}")
            tick()
    if fig_fmts:
        for k in rep.figure_keys:
            if stop():
                return written, True
            for f in fig_fmts:
                p = out / "figures" / f"{k}.{f}"
                p.parent.mkdir(parents=True, exist_ok=True)
                atomic_write_bytes(p, drawn[k][f])
                written.append(p)
            tick()
    if tables:
        if stop():
            return written, True
        note("writing the tables")
        written += [t.write_csv(out / "tables" / f"{t.key}.csv", overwrite=True) for t in rep.tables]
        tick()
    return written, False
