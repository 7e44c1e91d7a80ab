"""The HTML form of a report: one self-contained page (figures inline as
SVG, or base64 PNG) that reads on a 1280 px screen and on a phone.

* a viewport meta and a narrow-screen layout (``@media (max-width: 700px)``);
* a table of contents linking every section, table and figure;
* on a screen narrower than 1000 px the table cells wrap, and a table of
  many columns (class ``stack``; under 600 px also one of five or more,
  ``stack-phone``) shows each row as a block of "column: value" lines, so
  no column is cut off or hidden in a scrolling box;
  settings tables wrap their values;
* a figure is never shown smaller than its size (A4 wide, text ≥ 8 pt): on
  a narrow screen its box (``figure.wide``) scrolls sideways instead;
* beside each table a link to its CSV (when the tables are written), and the
  report's link lists (trial reports, data files) as links;
* every ``id`` unique: inline SVGs repeat matplotlib's ids (``glyph…``,
  ``p…``, ``m…``), so each figure's ids and their references get a prefix.
"""
from __future__ import annotations

import base64
import html
import os
import re
from pathlib import Path

from app import __version__
from app.core.files.atomic import atomic_write_text
from app.core.report.made_stamp import made_now, time_tag

CSS = """
*{box-sizing:border-box}
body{font-family:"DejaVu Sans",Arial,sans-serif;font-size:14px;line-height:1.4;margin:24px auto;max-width:1200px;
padding:0 16px;color:#222}
h1{font-size:22px}h2{font-size:18px;border-bottom:1px solid #bbb;margin-top:28px}h3{font-size:15px}
nav.toc{background:#f6f7fb;border:1px solid #dde;padding:6px 14px;font-size:13px}
nav.toc ul{margin:4px 0;padding-left:18px}nav.toc li{margin:1px 0}
div.table-wrap{max-width:100%;overflow-x:auto;margin:10px 0 4px 0}
table.data{border-collapse:collapse;font-size:12px}
table.data caption{text-align:left;font-weight:bold;padding:4px 0;caption-side:top;white-space:nowrap}
table.data th,table.data td{border:1px solid #ccc;padding:2px 6px;white-space:nowrap}
table.data th{background:#eef;vertical-align:bottom}.r{text-align:right}.l{text-align:left}
table.kv td{white-space:normal;overflow-wrap:anywhere;vertical-align:top}table.kv td.l:first-child{white-space:nowrap}
a.csv{font-weight:normal;font-size:11px;margin-left:8px}
td.flag{color:#b03a2e;font-weight:bold;background:#fdecea}
p.notes{font-size:11px;color:#555;margin:0 0 12px 0}p.subtitle{color:#555}
figure{margin:16px 0;max-width:100%}figure svg,figure img{max-width:100%;height:auto;display:block}
figcaption{font-size:12px;color:#444}pre{background:#f6f6f6;padding:6px;font-size:11px;overflow-x:auto;
white-space:pre-wrap}
ul.links{columns:2 260px;font-size:13px}
p.footer{font-size:11px;color:#777;margin-top:30px}
figure.wide{overflow-x:auto}figure.wide svg{max-width:none}
@media (max-width:1000px){table.data caption{white-space:normal}
table.data th,table.data td{white-space:normal;overflow-wrap:anywhere}
table.stack,table.stack tbody,table.stack tr,table.stack td{display:block;width:100%}
table.stack thead{display:none}table.stack caption{display:block}
table.stack tr{border:1px solid #ccc;margin:0 0 6px 0}table.stack tr:nth-child(odd){background:#f6f7fb}
table.stack td{border:none;border-bottom:1px solid #e4e4e4;text-align:left;padding:2px 6px}
table.stack td::before{content:attr(data-label);display:inline-block;width:45%;padding-right:8px;
font-weight:bold;color:#445;vertical-align:top}}
@media (max-width:600px){table.stack-phone,table.stack-phone tbody,table.stack-phone tr,table.stack-phone td{display:block;width:100%}
table.stack-phone thead{display:none}table.stack-phone caption{display:block}
table.stack-phone tr{border:1px solid #ccc;margin:0 0 6px 0}table.stack-phone tr:nth-child(odd){background:#f6f7fb}
table.stack-phone td{border:none;border-bottom:1px solid #e4e4e4;text-align:left;padding:2px 6px}
table.stack-phone td::before{content:attr(data-label);display:inline-block;width:45%;padding-right:8px;
font-weight:bold;color:#445;vertical-align:top}}
@media (max-width:700px){body{margin:8px auto;padding:0 8px;font-size:13px}h1{font-size:18px}
h2{font-size:16px}table.data{font-size:11px}ul.links{columns:1}}
"""

_ID = re.compile(r'\bid="([^"]+)"')


def prefix_svg_ids(svg: str, prefix: str) -> str:
    """Prefix every id of an SVG document and every reference to it
    (``url(#x)``, ``href="#x"``, ``xlink:href="#x"``)."""
    ids = set(_ID.findall(svg))
    if not ids:
        return svg
    svg = _ID.sub(lambda m: f'id="{prefix}{m.group(1)}"', svg)

    def ref(m):
        name = m.group(2)
        return f"{m.group(1)}#{prefix}{name}" if name in ids else m.group(0)
    svg = re.sub(r'(url\()#([^)\s]+)', ref, svg)
    return re.sub(r'((?:xlink:)?href=")#([^"]+)', ref, svg)


def slug(text: str) -> str:
    s = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")
    return s or "section"


class _Ids:
    def __init__(self):
        self.used: set[str] = set()

    def make(self, base: str) -> str:
        base = slug(base)
        k, name = 1, base
        while name in self.used:
            k += 1
            name = f"{base}-{k}"
        self.used.add(name)
        return name


def _href(target, page_dir: Path | None) -> str:
    """A link target: a relative href as given, an absolute path made relative to the page's folder."""
    p = Path(target) if not isinstance(target, str) else None
    if p is None or not p.is_absolute():
        return str(target)
    if page_dir is None:
        return p.as_uri()
    return Path(os.path.relpath(p, page_dir)).as_posix()


def report_html(rep, drawn: dict, embed: str = "svg", csv_dir: str | None = None, made=None,
                page_dir: Path | None = None) -> str:
    """The page of a :class:`~app.core.report.document.Report` as a string.

    ``drawn``: key -> {format: bytes} of the drawn figures (``svg`` or ``png``
    as ``embed`` says).  ``csv_dir``: folder (relative to the page) holding ``<table key>.csv``;
    None = no CSV links (the tables are not written)."""
    ids = _Ids()
    body, toc = [], []                    # toc: (level, id, text)
    for b in rep.blocks:
        if b.kind == "heading":
            lv = min(max(b.level, 2), 4)
            i = ids.make(b.text)
            toc.append((lv, i, b.text))
            body.append(f'<h{lv} id="{i}">{html.escape(b.text)}</h{lv}>')
        elif b.kind == "text":
            body.append(f"<p>{html.escape(b.text)}</p>")
        elif b.kind == "pre":
            body.append(f"<pre>{html.escape(b.text)}</pre>")
        elif b.kind == "links":
            items = "".join(f'<li><a href="{html.escape(_href(href, page_dir))}">{html.escape(text)}</a></li>'
                            for text, href in b.items)
            body.append(f'<ul class="links">{items}</ul>')
        elif b.kind == "table":
            t = b.table
            i = ids.make(f"table-{t.key}")
            toc.append((9, i, t.title))
            href = f"{csv_dir}/{t.key}.csv" if csv_dir is not None else None
            body.append(t.to_html(table_id=i, csv_href=href))
        elif b.kind in ("figure", "plot"):
            data = (drawn.get(b.key) or {}).get(embed)
            if data is None:
                continue
            i = ids.make(f"fig-{b.key}")
            if b.kind == "figure":
                toc.append((9, i, b.caption or b.key))
            if embed == "png":
                data = base64.b64encode(data).decode("ascii")
                inner = f'<img alt="{html.escape(b.caption or b.key)}" src="data:image/png;base64,{data}">'
            else:
                svg = data.decode("utf-8")
                inner = prefix_svg_ids(svg[svg.find("<svg"):], f"{i}-")
            style = f' style="max-width:{int(b.size[0] * 96)}px"' if b.kind == "plot" else ' class="wide"'
            body.append(f'<figure id="{i}"{style}>{inner}<figcaption>{html.escape(b.caption)}</figcaption></figure>')
    if csv_dir is not None and rep.tables:
        i = ids.make("tables-as-csv")
        toc.append((2, i, "Tables as CSV"))
        items = "".join(f'<li><a href="{html.escape(csv_dir)}/{html.escape(t.key)}.csv">{html.escape(t.title)}</a>'
                        f'{"" if t.in_document else " (CSV only)"}</li>' for t in rep.tables)
        body.append(f'<h2 id="{i}">Tables as CSV</h2><p>Every table, numbers at full precision, one file each '
                    f'(comment lines start with #):</p><ul class="links">{items}</ul>')
    h = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
         '<meta name="viewport" content="width=device-width, initial-scale=1">',
         f"<title>{html.escape(rep.title)}</title>", f"<style>{CSS}</style></head><body>",
         f"<h1>{html.escape(rep.title)}</h1>"]
    if rep.subtitle:
        h.append(f'<p class="subtitle">{html.escape(rep.subtitle)}</p>')
    h.append(_toc(toc))
    h += body
    h.append(f'<p class="footer">armcap {html.escape(__version__)} — made {time_tag(made or made_now())}</p></body></html>')
    return "\n".join(h) + "\n"


def _toc(toc) -> str:
    """Sections (h2 / h3) with their tables and figures nested under them."""
    if not toc:
        return ""
    groups: list[tuple[str | None, list[str]]] = []
    for lv, i, text in toc:
        link = f'<a href="#{i}">{html.escape(text)}</a>'
        if lv == 9:
            if not groups:
                groups.append((None, []))
            groups[-1][1].append(link)
        else:
            groups.append((link, []))
    out = ['<nav class="toc" aria-label="contents"><strong>Contents</strong><ul>']
    for head, kids in groups:
        sub = ("<ul>" + "".join(f"<li>{k}</li>" for k in kids) + "</ul>") if kids else ""
        out.append(f"<li>{head or ''}{sub}</li>")
    out.append("</ul></nav>")
    return "".join(out)


def write_html(rep, path: Path, drawn: dict, embed: str = "svg", csv_dir: str | None = None, made=None) -> Path:
    atomic_write_text(path, report_html(rep, drawn, embed, csv_dir, made, page_dir=Path(path).resolve().parent))
    return path
