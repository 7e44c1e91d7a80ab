"""The PDF page composition of the reports: text and tables flowed onto A4
landscape pages of a matplotlib PdfPages (page footers with the software
version and page number, flagged cells in :data:`FLAG_COLOR`), small plots
inline, and the figures on pages of their own: a figure not drawn before is
drawn onto its page in the same PdfPages document (its fonts embedded once
for the whole file, with the text's), and a figure whose one-page PDF the
:mod:`.figure_cache` holds is merged in from it with pypdf.  A figure page
drawn in place is cut out as a one-page PDF (:func:`page_pdfs`) for the
cache, so another report reuses it without drawing.

Text is measured with the renderer's font metrics (not guessed from a
character count), so a cell never runs into its neighbour and nothing passes
the margin: a table wider than the page first drops its font to
:data:`MIN_TABLE_PT`, then wraps its widest columns (long words are broken).
A heading is kept with the start of what follows it.

A page of text is first recorded (:class:`PageOps`: its texts, bands and
small plots) and drawn only when needed: with a page cache (the study
report's), a page whose content the cache holds under its key (the SHA-256
of what it shows) is merged in from there like a figure page, and a page
drawn is cut out for it — so re-making a report after one trial changed
draws again only the pages that trial's numbers are on.

:meth:`app.core.report.document.Report.write_pdf` calls :func:`write_pdf_pages`.
"""
from __future__ import annotations

import functools
import hashlib
from dataclasses import dataclass
from pathlib import Path

import matplotlib
import matplotlib.patches
from matplotlib.font_manager import FontProperties

from app import __version__
from app.core.files.atomic import atomic_target
from app.core.report import figures as F
from app.core.report.figure_cache import figure_key
from app.core.report.report_table import FLAG_NOTE, ReportTable

PAGE = F.A4_LANDSCAPE
MARGIN = 0.55            # inches
FLAG_COLOR = "#b03a2e"
TABLE_PT = 7.5           # table text size (points) when the table fits
MIN_TABLE_PT = 6.5       # never smaller: wrap columns instead
CELL_PAD = 0.10          # inches of padding per cell (left + right)
FOOT = 0.3               # inches kept free above the bottom margin for the footer
#: The report PDF's settings: its fonts embedded as Type 3 (each glyph's outline as a PDF path,
#: with a ToUnicode map, so the text is still found, selected and copied), which matplotlib writes
#: itself; a Type 42 (TrueType) subset goes through fontTools, which parses each font's whole
#: layout tables per subset, about half a second of every trial report.  The figure files
#: (:func:`app.core.report.figures.save_figure`) keep Type 42, for editing in a drawing program.
PDF_RC = {**F.RC, "pdf.fonttype": 3, "ps.fonttype": 3}


# --------------------------------------------------------------------------
# text metrics
# --------------------------------------------------------------------------
@functools.lru_cache(maxsize=8)
def _font(size: float, bold: bool, mono: bool):
    """The FreeType font the PDF backend uses for this style (found once)."""
    from matplotlib.font_manager import findfont, get_font
    with matplotlib.rc_context(F.RC):
        prop = FontProperties(size=size, weight="bold" if bold else "normal",
                              family="monospace" if mono else None)
        return get_font(findfont(prop))


@functools.lru_cache(maxsize=8192)
def _advance(c: str, size: float, bold: bool, mono: bool) -> float:
    """The advance width (inches) of one character at ``size`` points, from the
    font's unhinted outlines as the PDF backend lays text out."""
    from matplotlib.ft2font import LoadFlags
    font = _font(size, bold, mono)
    font.set_size(size, 72)
    return font.load_char(ord(c), flags=LoadFlags.NO_HINTING).linearHoriAdvance / 65536.0 / 72.0


@functools.lru_cache(maxsize=20000)
def text_width(s: str, size: float, bold: bool = False, mono: bool = False) -> float:
    """Width of ``s`` in inches at ``size`` points: the sum of its characters'
    unhinted advances (Agg's hinted metrics run ~5 % short; kerning only
    tightens a line, so this is never narrower than what is drawn), plus 2 %
    to spare.  Per character, so a page's thousands of cells are measured
    without laying out each string."""
    return 1.02 * sum(_advance(c, size, bold, mono) for c in s)


def wrap_text(s: str, width_in: float, size: float, bold: bool = False, mono: bool = False) -> list[str]:
    """Greedy word wrap of one paragraph to ``width_in`` inches; a word longer
    than the width is broken between characters."""
    width_in += 1e-6                       # the widest cell of a column is exactly its width
    if text_width(s, size, bold, mono) <= width_in:
        return [s]
    lines, cur = [], ""
    for word in s.split(" "):
        trial = f"{cur} {word}" if cur else word
        if text_width(trial, size, bold, mono) <= width_in:
            cur = trial
            continue
        if cur:
            lines.append(cur)
        cur = ""
        while text_width(word, size, bold, mono) > width_in and len(word) > 1:
            k = len(word) - 1
            while k > 1 and text_width(word[:k], size, bold, mono) > width_in:
                k -= 1
            lines.append(word[:k])
            word = word[k:]
        cur = word
    if cur:
        lines.append(cur)
    return lines or [""]


def _cap_widths(natural: list[float], avail: float, floor: float = 0.45) -> list[float]:
    """Column widths summing to at most ``avail``: the widest columns are cut
    to a common cap (water filling), none below ``floor`` inches."""
    if sum(natural) <= avail:
        return list(natural)
    lo, hi = floor, max(natural)
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        if sum(min(w, mid) for w in natural) > avail:
            hi = mid
        else:
            lo = mid
    return [min(w, lo) for w in natural]


@dataclass
class TableLayout:
    """A table laid out for the page: font size, column widths (inches),
    header and body cells as lists of lines, each row's line count."""
    size: float
    widths: list[float]
    head: list[list[str]]
    rows: list[list[list[str]]]
    align: list[str]
    lh: float

    @property
    def head_lines(self) -> int:
        return max((len(h) for h in self.head), default=1)

    def row_lines(self, r: int) -> int:
        return max((len(c) for c in self.rows[r]), default=1)


def layout_table(t: ReportTable, avail: float) -> TableLayout:
    ncol = len(t.columns)
    cells = [[t.cell(r, c) for c in range(ncol)] for r in range(len(t.rows))]
    head = [c.split("\n") for c in t.header]
    size = TABLE_PT

    def natural(sz):
        return [max([text_width(x, sz, bold=True) for x in head[c]]
                    + [text_width(row[c], sz) for row in cells]) + CELL_PAD for c in range(ncol)]
    nat = natural(size)
    while sum(nat) > avail and size > MIN_TABLE_PT:
        size -= 0.5
        nat = natural(size)
    widths = _cap_widths(nat, avail)
    inner = [w - CELL_PAD for w in widths]
    head_l = [[ln for part in h for ln in wrap_text(part, inner[c], size, bold=True)] for c, h in enumerate(head)]
    rows_l = [[wrap_text(s, inner[c], size) if "\n" not in s else
               [ln for part in s.split("\n") for ln in wrap_text(part, inner[c], size)]
               for c, s in enumerate(row)] for row in cells]
    return TableLayout(size, widths, head_l, rows_l, t.align, size * 1.5 / 72)


# --------------------------------------------------------------------------
# PDF layout: text and tables flowed onto A4 landscape pages
# --------------------------------------------------------------------------
class PageOps:
    """What one page of text shows, in figure coordinates (0 … 1): texts,
    shaded bands and small plots, recorded to be keyed and drawn later."""

    def __init__(self):
        self.ops: list[tuple] = []
        self.cacheable = True

    def text(self, x: float, y: float, s: str, **kw) -> None:
        self.ops.append(("text", x, y, s, tuple(sorted(kw.items()))))

    def rect(self, x: float, y: float, w: float, h: float, color: str) -> None:
        self.ops.append(("rect", x, y, w, h, color))

    def plot(self, rect, draw, key: str = "") -> None:
        """``draw(ax)`` on an axes at ``rect``; ``key`` names what it draws (a page with an unnamed plot is never cached)."""
        self.ops.append(("plot", tuple(rect), key, draw))
        self.cacheable = self.cacheable and bool(key)

    def key(self) -> str:
        """The page's cache key (what it shows, and the code drawing it), or '' when it has an unnamed plot."""
        if not self.cacheable:
            return ""
        shown = repr([op[:3] if op[0] == "plot" else op for op in self.ops])
        return figure_key(hashlib.sha256(shown.encode("utf-8")).hexdigest(), "pdf_text_page")

    def draw(self):
        """The page as a matplotlib Figure."""
        fig = F.new_figure(PAGE, 100)
        for op in self.ops:
            if op[0] == "text":
                fig.text(op[1], op[2], op[3], **dict(op[4]))
            elif op[0] == "rect":
                fig.patches.append(matplotlib.patches.Rectangle((op[1], op[2]), op[3], op[4],
                                                                transform=fig.transFigure, color=op[5], zorder=0))
            else:
                ax = fig.add_axes(list(op[1]))
                with matplotlib.rc_context(PDF_RC):
                    op[3](ax)
        return fig


class PdfFlow:
    """Headings, paragraphs, tables and small plots flowed onto A4 landscape
    pages (a table that fits on one page is never split; a longer one repeats
    its header), and figures each on a page of their own."""
    LINE = 1.45               # line height / font size
    TITLE_PT = 9.0
    NOTE_PT = 6.5

    def __init__(self, pdf, title: str, page_cache=None):
        self.pdf = pdf
        self.page_cache = page_cache                 # a FigureCache of whole text pages, or None
        self.title = title
        self.page = None
        self.y = MARGIN       # inches from the top
        self.pages = 0
        self.text_pages = 0   # pages drawn here; the figure pages are merged in after
        self.inserts: list[tuple[int, bytes]] = []   # (text pages before it, one-page PDF)
        self.placed: dict[str, int] = {}             # figure key -> its page (0-based) when drawn in place
        self.figure_pages: list[int] = []            # the pages (0-based) that hold a figure
        self.drawn_pages: dict[str, int] = {}        # cache key -> its page (0-based) of each text page drawn
        self.avail = PAGE[0] - 2 * MARGIN

    # -- pages -----------------------------------------------------------
    def _new(self):
        self.flush()
        self.page = PageOps()
        self.y = MARGIN

    def flush(self):
        if self.page is not None:
            self._footer(self.page)
            key = self.page.key() if self.page_cache is not None else ""
            data = self.page_cache.get_page(key) if key else None
            if data is not None:
                self.inserts.append((self.text_pages, data))
            else:
                fig = self.page.draw()
                self.pdf.savefig(fig)
                fig.clear()
                if key:
                    self.drawn_pages[key] = self.pages
                self.text_pages += 1
            self.pages += 1
            self.page = None

    def _footer(self, fig):
        left = f"armcap {__version__} — {self.title}"
        left = wrap_text(left, self.avail / 2 - 1.1, 6.5)[0]   # the middle holds the made stamp
        fig.text(MARGIN / PAGE[0], 0.3 / PAGE[1], left, fontsize=6.5, color="0.4")
        fig.text(1 - MARGIN / PAGE[0], 0.3 / PAGE[1], f"page {self.pages + 1}", fontsize=6.5, color="0.4",
                 ha="right")

    @property
    def bottom(self) -> float:
        return PAGE[1] - MARGIN - FOOT

    def _room(self, h: float) -> None:
        if self.page is None or self.y + h > self.bottom:
            self._new()

    def _text(self, x_in: float, s: str, size: float, **kw):
        self.page.text(x_in / PAGE[0], 1 - self.y / PAGE[1], s, fontsize=size, va="top", **kw)

    # -- heights (for keeping a heading with what follows) -----------------
    def heading_height(self, level: int) -> float:
        size = {1: 15.0, 2: 12.0, 3: 10.0}.get(level, 9.0)
        return size * 0.6 / 72 + size * self.LINE / 72 + 0.04

    def paragraph_lines(self, s: str, size: float = 8.0, mono: bool = False) -> list[str]:
        lines = []
        for para in s.split("\n"):
            lines += wrap_text(para, self.avail, size, mono=mono) if para else [""]
        return lines

    def table_start_height(self, t: ReportTable, above: float = 0.0) -> float:
        """The height the table needs before it may start on this page: all of
        it when it fits here, or when it fits on one page and this page is
        already more than half full; else its title, header and two rows (a
        table is split rather than leave most of a page empty; a list of
        settings is split wherever the page ends).  ``above``:
        inches still to be drawn before it (the heading it is kept with)."""
        lay = layout_table(t, self.avail)
        whole = self._table_height(t, lay)
        room = (self.bottom - self.y if self.page is not None else self.bottom - MARGIN) - above
        full_page = self.bottom - MARGIN
        listing = t.columns == ["setting", "value"]      # read down, not across: split wherever the page ends
        if whole <= room or (not listing and whole <= full_page and room < 0.5 * full_page):
            return whole
        n = sum(lay.row_lines(r) for r in range(min(2, len(lay.rows))))
        return self.TITLE_PT * self.LINE / 72 + (lay.head_lines + n) * lay.lh

    def _notes(self, t: ReportTable) -> list[str]:
        notes = list(t.notes) + ([FLAG_NOTE] if t.flags else [])
        if t.convention:
            notes.append(f"Convention — {t.convention}")
        return notes

    def _table_height(self, t, lay: TableLayout) -> float:
        body = sum(lay.row_lines(r) for r in range(len(lay.rows)))
        note_lines = sum(len(self.paragraph_lines(n, self.NOTE_PT)) for n in self._notes(t))
        title_lines = len(wrap_text(t.title, self.avail, self.TITLE_PT, bold=True))
        return (title_lines * self.TITLE_PT * self.LINE / 72 + (lay.head_lines + body) * lay.lh
                + note_lines * self.NOTE_PT * self.LINE / 72 + 0.13)

    # -- content -------------------------------------------------------------
    def heading(self, s: str, level: int, keep: float = 0.0):
        """A heading, moved to a new page unless ``keep`` inches of what
        follows fit under it."""
        size = {1: 15.0, 2: 12.0, 3: 10.0}.get(level, 9.0)
        self._room(self.heading_height(level) + min(keep, self.bottom - MARGIN - 0.6))
        if self.y > MARGIN:
            self.y += size * 0.6 / 72
        for ln in wrap_text(s, self.avail, size, bold=True):
            self._text(MARGIN, ln, size, weight="bold")
            self.y += size * self.LINE / 72
        self.y += 0.04

    def paragraph(self, s: str, size: float = 8.0, mono: bool = False, gap: float = 0.06):
        lh = size * self.LINE / 72
        for ln in self.paragraph_lines(s, size, mono):
            self._room(lh)
            self._text(MARGIN, ln, size, family="monospace" if mono else None)
            self.y += lh
        self.y += gap

    def _title(self, s: str):
        for ln in wrap_text(s, self.avail, self.TITLE_PT, bold=True):
            self._text(MARGIN, ln, self.TITLE_PT, weight="bold")
            self.y += self.TITLE_PT * self.LINE / 72

    def table(self, t: ReportTable):
        lay = layout_table(t, self.avail)
        self._room(self.table_start_height(t))
        self._title(t.title)
        self._header_row(lay)
        for r, row in enumerate(lay.rows):
            h = lay.row_lines(r) * lay.lh
            if self.y + h > self.bottom:
                self._new()
                self._title(t.title + " (continued)")
                self._header_row(lay)
            if r % 2:
                self._band(sum(lay.widths), h, "0.95")
            self._cells(row, lay, flags={c for c in range(len(row)) if (r, c) in t.flags})
            self.y += h
        self.y += 0.03
        for n in self._notes(t):
            self.paragraph(n, size=self.NOTE_PT, gap=0.0)
        self.y += 0.1

    def _band(self, width, height, color):
        self.page.rect(MARGIN / PAGE[0], 1 - (self.y + height - 0.02) / PAGE[1], width / PAGE[0], height / PAGE[1],
                       color)

    def _cells(self, row, lay: TableLayout, flags=(), bold=False, bottom_align: int = 0):
        x = MARGIN
        for c, lines in enumerate(row):
            right = lay.align[c] == "r"
            flagged = c in flags
            y0 = self.y + (bottom_align - len(lines)) * lay.lh if bottom_align else self.y
            for k, s in enumerate(lines):
                self.page.text((x + (lay.widths[c] - CELL_PAD / 2 if right else CELL_PAD / 2)) / PAGE[0],
                               1 - (y0 + k * lay.lh) / PAGE[1], s, fontsize=lay.size, va="top",
                               ha="right" if right else "left", color=FLAG_COLOR if flagged else "black",
                               weight="bold" if (flagged or bold) else "normal")
            x += lay.widths[c]

    def _header_row(self, lay: TableLayout):
        hl = lay.head_lines
        self._band(sum(lay.widths), hl * lay.lh, "#dde3f3")
        self._cells(lay.head, lay, bold=True, bottom_align=hl)   # a one-line header sits on the last line
        self.y += hl * lay.lh

    def plot(self, draw, size: tuple[float, float], caption: str = "", key: str = ""):
        """A small plot drawn in place: ``draw(ax)`` on an axes of ``size``
        (w, h) inches (axis labels inside that box), its caption below;
        ``key`` names what it draws (its figure-cache key)."""
        w, h = size
        cap = self.paragraph_lines(caption, 7.0) if caption else []
        self._room(h + len(cap) * 7.0 * self.LINE / 72 + 0.1)
        left, bottom = 0.55, 0.45          # room for tick labels and axis titles
        self.page.plot([(MARGIN + left) / PAGE[0], 1 - (self.y + h - bottom) / PAGE[1],
                        (w - left - 0.1) / PAGE[0], (h - bottom - 0.1) / PAGE[1]], draw, key)
        self.y += h + 0.05
        for ln in cap:
            self._text(MARGIN, ln, 7.0, color="0.25")
            self.y += 7.0 * self.LINE / 72
        self.y += 0.08

    def figure(self, page, key: str = ""):
        """A figure on a page of its own: ``page`` is its one-page PDF (bytes,
        kept in the figure cache), merged in at this place when the file is
        closed, or a matplotlib Figure, drawn here onto the document's next page."""
        self.flush()
        self.figure_pages.append(self.pages)
        if isinstance(page, (bytes, bytearray)):
            self.inserts.append((self.text_pages, bytes(page)))
        else:
            self.pdf.savefig(page)
            self.placed[key] = self.pages
            self.text_pages += 1
        self.pages += 1

    def close(self):
        self.flush()


def _keep_height(flow: PdfFlow, blocks, i: int) -> float:
    """How much of what follows block ``i`` (a heading) must fit under it: a
    short text and the start of the table or plot after it."""
    h = 0.0
    for b in blocks[i + 1:i + 3]:
        if b.kind == "table":            # judged as from under the heading, as table() will judge it
            return h + flow.table_start_height(b.table, above=h + flow.heading_height(blocks[i].level))
        if b.kind == "plot":
            return h + b.size[1]
        if b.kind in ("text", "pre"):
            n = len(flow.paragraph_lines(b.text))
            h += min(3, n) * 8.0 * flow.LINE / 72
            if n > 3:
                return h
        else:
            return h
    return h


def write_pdf_pages(rep, path: Path, figure_pdfs: dict, placed: dict | None = None,
                    text_pages: list | None = None, page_cache=None, page_keys: dict | None = None) -> int:
    """Lay a :class:`~app.core.report.document.Report` out as a PDF at ``path``
    (written atomically): its title, then each block in order, each figure
    from ``figure_pdfs`` (key -> its one-page PDF bytes, merged in, or a
    matplotlib Figure, drawn in place); returns the number of pages.
    ``placed``, when given, receives key -> page index (0-based) of each
    figure drawn in place; ``text_pages`` the indices of the pages of text and tables.
    ``page_cache`` (a :class:`~app.core.report.figure_cache.FigureCache`): text
    pages it holds are merged in from it, and ``page_keys`` receives cache key
    -> page index of each text page drawn, to be cut out for it."""
    from matplotlib.backends.backend_pdf import PdfPages

    with matplotlib.rc_context(PDF_RC), atomic_target(path) as tmp:
        text_tmp = Path(str(tmp) + ".text.pdf")
        try:
            with PdfPages(text_tmp, metadata={"Title": rep.title, "Creator": f"armcap {__version__}"}) as pdf:
                flow = PdfFlow(pdf, rep.title, page_cache)
                _flow_blocks(flow, rep, figure_pdfs)
                flow.close()
            if flow.inserts:
                _merge_pages(text_tmp, flow.inserts, tmp, rep.title)
            else:
                text_tmp.replace(tmp)
        finally:
            text_tmp.unlink(missing_ok=True)
    if placed is not None:
        placed.update(flow.placed)
    if page_keys is not None:
        page_keys.update(flow.drawn_pages)
    if text_pages is not None:
        text_pages.extend(i for i in range(flow.pages) if i not in set(flow.figure_pages))
    return flow.pages


def _flow_blocks(flow: PdfFlow, rep, figure_pdfs: dict) -> None:
    flow.heading(rep.title, 1)
    if rep.subtitle:
        flow.paragraph(rep.subtitle)
    for i, b in enumerate(rep.blocks):
        nxt = rep.blocks[i + 1] if i + 1 < len(rep.blocks) else None
        if b.kind == "heading":
            if nxt is not None and nxt.kind == "figure":
                continue      # figure pages carry their own titles; no stranded heading
            flow.heading(b.text, b.level, keep=_keep_height(flow, rep.blocks, i))
        elif b.kind == "text":
            flow.paragraph(b.text)
        elif b.kind == "pre":
            flow.paragraph(b.text, mono=True)
        elif b.kind == "table":
            flow.table(b.table)
        elif b.kind == "plot":
            flow.plot(b.draw, b.size, b.caption, b.cache_key)
        elif b.kind == "links":
            flow.paragraph("; ".join(t if Path(str(h)).is_absolute() else f"{t}: {h}"
                                     for t, h in b.items), size=7.0)
        elif b.kind == "figure" and b.key in figure_pdfs:
            flow.figure(figure_pdfs[b.key], b.key)


def _merge_pages(text_pdf: Path, inserts: list[tuple[int, bytes]], out: Path, title: str) -> None:
    """The text pages with each figure page put in its place (pypdf)."""
    import io

    from pypdf import PdfReader, PdfWriter
    text = PdfReader(text_pdf) if text_pdf.exists() else None     # None: every page came from the cache
    writer = PdfWriter()
    k = 0
    for n_before, data in inserts:
        while k < n_before:
            writer.add_page(text.pages[k])
            k += 1
        writer.add_page(PdfReader(io.BytesIO(data)).pages[0])
    while text is not None and k < len(text.pages):
        writer.add_page(text.pages[k])
        k += 1
    writer.add_metadata({"/Title": title, "/Creator": f"armcap {__version__}"})
    writer.compress_identical_objects()      # pages cut from one file bring the same fonts: kept once
    with open(out, "wb") as f:
        writer.write(f)


def page_pdfs(path: Path, pages: dict) -> dict:
    """key -> a one-page PDF (bytes) of page ``pages[key]`` (0-based) of the
    PDF at ``path``: a figure drawn in place, cut out for the figure cache."""
    import io

    from pypdf import PdfReader, PdfWriter
    if not pages:
        return {}
    reader = PdfReader(path)
    out = {}
    for key, i in pages.items():
        writer = PdfWriter()
        writer.add_page(reader.pages[i])
        b = io.BytesIO()
        writer.write(b)
        out[key] = b.getvalue()
    return out
