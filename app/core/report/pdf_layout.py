"""The PDF page composition of the reports: text and tables flowed onto A4
landscape pages of a matplotlib PdfPages (page footers with the software
version and page number, tables shrunk to the page width, flagged cells in
:data:`FLAG_COLOR`), then the figures on pages of their own.

:meth:`app.core.report.report.Report.write_pdf` calls :func:`write_pdf_pages`;
:mod:`.report` re-exports :data:`PAGE`, :data:`MARGIN` and :data:`FLAG_COLOR`.
"""
from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib
import matplotlib.patches

from app import __version__
from app.core.fileio import atomic_target
from app.core.report import figures as F
from app.core.report import tables as T

PAGE = F.A4_LANDSCAPE
MARGIN = 0.55            # inches
FLAG_COLOR = "#b03a2e"


# --------------------------------------------------------------------------
# PDF layout: text and tables flowed onto A4 landscape pages
# --------------------------------------------------------------------------
class PdfFlow:
    """Headings, paragraphs and tables flowed onto A4 landscape pages (a table
    that fits on one page is never split; a longer one repeats its header),
    and figures each on a page of their own."""
    LINE = 1.45               # line height / font size

    def __init__(self, pdf, title: str):
        self.pdf = pdf
        self.title = title
        self.page = None
        self.y = MARGIN       # inches from the top
        self.pages = 0

    # -- pages -----------------------------------------------------------
    def _new(self):
        self.flush()
        self.page = F.new_figure(PAGE, 100)
        self.y = MARGIN

    def flush(self):
        if self.page is not None:
            self._footer(self.page)
            self.pdf.savefig(self.page)
            self.pages += 1
            self.page.clear()
            self.page = None

    def _footer(self, fig):
        fig.text(MARGIN / PAGE[0], 0.3 / PAGE[1], f"armcap {__version__} — {self.title}", fontsize=6.5,
                 color="0.4")
        fig.text(1 - MARGIN / PAGE[0], 0.3 / PAGE[1], f"page {self.pages + 1}", fontsize=6.5, color="0.4",
                 ha="right")

    def _room(self, h: float) -> None:
        if self.page is None or self.y + h > PAGE[1] - MARGIN - 0.3:
            self._new()

    def _text(self, x_in: float, s: str, size: float, **kw):
        self.page.text(x_in / PAGE[0], 1 - self.y / PAGE[1], s, fontsize=size, va="top", **kw)

    # -- content -------------------------------------------------------------
    def heading(self, s: str, level: int):
        size = {1: 15.0, 2: 12.0, 3: 10.0}.get(level, 9.0)
        need = size * 2.2 / 72 + 0.9      # keep a heading with what follows
        self._room(need)
        if self.y > MARGIN:
            self.y += size * 0.6 / 72
        self._text(MARGIN, s, size, weight="bold")
        self.y += size * self.LINE / 72 + 0.04

    def paragraph(self, s: str, size: float = 8.0, mono: bool = False, gap: float = 0.06):
        width_chars = int((PAGE[0] - 2 * MARGIN) * 72 / (size * (0.6 if mono else 0.52)))
        lines = []
        for para in s.split("\n"):
            lines += textwrap.wrap(para, width_chars) if not mono else [para[:width_chars]]
            if not para:
                lines.append("")
        lh = size * self.LINE / 72
        for ln in lines:
            self._room(lh)
            self._text(MARGIN, ln, size, family="monospace" if mono else None)
            self.y += lh
        self.y += gap

    def table(self, t: T.ReportTable):
        ncol = len(t.columns)
        cells = [[t.cell(r, c) for c in range(ncol)] for r in range(len(t.rows))]
        align = t.align
        head = [c.split("\n") for c in t.columns]
        avail = PAGE[0] - 2 * MARGIN
        size = 7.5
        # bold header text is ~12 % wider than body text
        chars = [max([1.12 * max(len(x) for x in head[c])] + [len(row[c]) for row in cells]) for c in range(ncol)]
        while size > 4.5 and sum(ch * size * 0.56 / 72 + 0.12 for ch in chars) > avail:
            size -= 0.5
        widths = [ch * size * 0.56 / 72 + 0.12 for ch in chars]
        scale = min(1.0, avail / sum(widths))
        widths = [w * scale for w in widths]
        lh = size * 1.55 / 72
        hl = max(len(h) for h in head) if head else 1
        title_h = 9 * self.LINE / 72
        n_notes = len(t.notes) + bool(t.flags) + bool(t.convention)
        whole = title_h + (hl + len(cells)) * lh + n_notes * 6.5 * self.LINE / 72 + 0.15
        if whole <= PAGE[1] - 2 * MARGIN - 0.3:
            self._room(whole)             # a table that fits on one page is never split
        else:
            self._room(title_h + (hl + 2) * lh)
        self._text(MARGIN, t.title, 9.0, weight="bold")
        self.y += title_h
        self._header_row(head, widths, align, size, lh)
        for r, row in enumerate(cells):
            if self.y + lh > PAGE[1] - MARGIN - 0.3:
                self._new()
                self._text(MARGIN, t.title + " (continued)", 9.0, weight="bold")
                self.y += title_h
                self._header_row(head, widths, align, size, lh)
            if r % 2:
                self._band(sum(widths), lh, "0.95")
            self._cells(row, widths, align, size, flags={c for c in range(ncol) if (r, c) in t.flags})
            self.y += lh
        notes = list(t.notes) + ([T.FLAG_NOTE] if t.flags else [])
        if t.convention:
            notes.append(f"Convention — {t.convention}")
        self.y += 0.03
        for n in notes:
            self.paragraph(n, size=6.5, gap=0.0)
        self.y += 0.1

    def _band(self, width, height, color):
        self.page.patches.append(matplotlib.patches.Rectangle(
            (MARGIN / PAGE[0], 1 - (self.y + height - 0.02) / PAGE[1]), width / PAGE[0], height / PAGE[1],
            transform=self.page.transFigure, color=color, zorder=0))

    def _cells(self, row, widths, align, size, flags=(), bold=False):
        x = MARGIN
        for c, s in enumerate(row):
            right = align[c] == "r"
            flagged = c in flags
            self.page.text((x + (widths[c] - 0.06 if right else 0.04)) / PAGE[0], 1 - self.y / PAGE[1], s,
                           fontsize=size, va="top", ha="right" if right else "left",
                           color=FLAG_COLOR if flagged else "black", weight="bold" if (flagged or bold) else "normal")
            x += widths[c]

    def _header_row(self, head, widths, align, size, lh):
        hl = max(len(h) for h in head)
        self._band(sum(widths), hl * lh, "#dde3f3")
        for k in range(hl):
            # bottom-aligned: a one-line header sits on the last line
            self._cells([h[k - (hl - len(h))] if k >= hl - len(h) else "" for h in head], widths, align, size,
                        bold=True)
            self.y += lh

    def figure(self, fig, caption: str = ""):
        # the figure's own title says what it is; nothing is drawn onto it here, as the
        # same Figure object is also written to HTML / PNG / SVG
        self.flush()
        self.pdf.savefig(fig)
        self.pages += 1

    def close(self):
        self.flush()


def write_pdf_pages(rep, path: Path, figs: dict) -> int:
    """Lay a :class:`~app.core.report.report.Report` out as a PDF at ``path``
    (written atomically): its title, then each block in order, with the
    already drawn ``figs`` (key -> Figure); returns the number of pages."""
    from matplotlib.backends.backend_pdf import PdfPages

    with matplotlib.rc_context(F.RC), atomic_target(path) as tmp:
        with PdfPages(tmp, metadata={"Title": rep.title, "Creator": f"armcap {__version__}"}) as pdf:
            flow = PdfFlow(pdf, rep.title)
            flow.heading(rep.title, 1)
            if rep.subtitle:
                flow.paragraph(rep.subtitle)
            for i, b in enumerate(rep.blocks):
                nxt = rep.blocks[i + 1] if i + 1 < len(rep.blocks) else None
                if b.kind == "heading":
                    if nxt is not None and nxt.kind == "figure":
                        continue      # figure pages carry their own titles; no stranded heading
                    flow.heading(b.text, b.level)
                elif b.kind == "text":
                    flow.paragraph(b.text)
                elif b.kind == "pre":
                    flow.paragraph(b.text, mono=True)
                elif b.kind == "table":
                    flow.table(b.table)
                elif b.kind == "figure" and b.key in figs:
                    flow.figure(figs[b.key], b.caption)
            flow.close()
            n = flow.pages
    return n
