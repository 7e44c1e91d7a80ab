"""The time a report was made, stamped into its PDF and HTML each time the
file is written — drawn anew or written again from the report cache — so a
report always carries the time it was (re)made, never the time its cached
pieces were first drawn.

* PDF: the footer of every page of text and tables gets ``made YYYY-MM-DD
  HH:MM:SS UTC`` in its middle (a content stream appended to the page, in
  the standard Helvetica font: the stamp is ASCII, nothing is embedded, no
  page is drawn again; the figure pages, which fill their page, are left as
  drawn), and the document information gets the same ``/CreationDate`` and
  ``/ModDate``.  Stamping again replaces the earlier stamp on the same pages:
  a file stamped before has its times rewritten in place (the stamp's text
  and the dates have a fixed length and sit in uncompressed objects, so the
  file's byte offsets stay valid), without reading the PDF.
* HTML: the footer's ``<time class="made" datetime="…">…</time>``.
"""
from __future__ import annotations

import datetime as _dt
import io
import re
from pathlib import Path

from app.core.files.atomic import atomic_write_bytes

#: The key in the dictionary of each content stream a stamp adds to a PDF page (how an earlier stamp is found).
PDF_MARK = "/ArmcapMadeStamp"
STAMP_PT = 6.5
FOOTER_Y_IN = 0.3          # the footer's baseline above the page's bottom edge (pdf_layout's footer line)
_TIME_TAG = re.compile(r'<time class="made" datetime="[^"]*">[^<]*</time>')


def made_now() -> _dt.datetime:
    """The current time in UTC, to the second."""
    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0)


def made_text(when: _dt.datetime) -> str:
    """'2026-12-21 18:00:05 UTC'."""
    return when.astimezone(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")


def time_tag(when: _dt.datetime) -> str:
    """The HTML footer's ``<time>`` element of ``when``."""
    return f'<time class="made" datetime="{when.isoformat()}">{made_text(when)}</time>'


def stamp_html(page: str, when: _dt.datetime) -> str:
    """The HTML page with its footer's time replaced by ``when``."""
    return _TIME_TAG.sub(time_tag(when), page, count=1)


def _helvetica_width(s: str, size: float) -> float:
    """Width in points of ASCII ``s`` in Helvetica (its average digit / letter
    widths: 556/1000 em for digits and most lower case; close enough to centre
    a short stamp)."""
    narrow = set(" -:.il")
    return sum((278 if c in narrow else 556 if not c.isupper() else 667) for c in s) * size / 1000.0


#: The stamp's text, and the dates (``D:``, its colon written as is or as ``\\072``, as pypdf writes it).
_PDF_TIMES = re.compile(rb"\(made \d{4}-\d\d-\d\d \d\d:\d\d:\d\d UTC\)|\(D(:|\\072)\d{14}Z\)")


def restamp_pdf(data: bytes, when: _dt.datetime) -> bytes | None:
    """A PDF stamped before (by :func:`stamp_pdf`) with its times set to
    ``when`` in place; None when it carries no stamp."""
    if b"/ArmcapMadeStamp" not in data:
        return None
    text = f"(made {made_text(when)})".encode("ascii")
    digits = when.astimezone(_dt.timezone.utc).strftime("%Y%m%d%H%M%S").encode("ascii")
    return _PDF_TIMES.sub(lambda m: b"(D" + m.group(1) + digits + b"Z)" if m.group(1) else text, data)


def stamp_pdf(data: bytes, when: _dt.datetime, pages=None) -> bytes:
    """The PDF ``data`` with the footers of ``pages`` (0-based; default: the
    pages stamped before) stamped ``made …`` (an earlier stamp removed) and its
    information dictionary's dates set to ``when``."""
    from pypdf import PdfReader, PdfWriter
    from pypdf.generic import (
        ArrayObject,
        BooleanObject,
        DecodedStreamObject,
        DictionaryObject,
        NameObject,
    )

    reader = PdfReader(io.BytesIO(data))
    writer = PdfWriter(clone_from=reader)
    text = f"made {made_text(when)}"
    font = DictionaryObject({NameObject("/Type"): NameObject("/Font"), NameObject("/Subtype"): NameObject("/Type1"),
                             NameObject("/BaseFont"): NameObject("/Helvetica"),
                             NameObject("/Encoding"): NameObject("/WinAnsiEncoding")})
    font_ref = writer._add_object(font)       # pypdf's way to add an indirect object (streams must be)
    for i, page in enumerate(writer.pages):
        contents = page.get("/Contents")
        streams = list(contents.get_object()) if isinstance(contents.get_object(), ArrayObject) else \
            ([contents] if contents is not None else [])
        own = [s for s in streams if not _is_stamp(s)]
        if (i not in pages) if pages is not None else len(own) == len(streams):
            continue
        streams = own
        w = float(page.mediabox.width)
        x = (w - _helvetica_width(text, STAMP_PT)) / 2
        body = (b"Q q 0.4 g BT /ArmcapMade %.1f Tf 1 0 0 1 %.2f %.2f Tm (%s) Tj ET Q\n"
                % (STAMP_PT, x, FOOTER_Y_IN * 72, text.encode("ascii")))
        open_q, stamp = DecodedStreamObject(), DecodedStreamObject()
        open_q.set_data(b"q\n")
        stamp.set_data(body)
        for s in (open_q, stamp):
            s[NameObject(PDF_MARK)] = BooleanObject(True)
        page[NameObject("/Contents")] = ArrayObject(
            [writer._add_object(open_q), *streams, writer._add_object(stamp)])
        res = page.get("/Resources")
        res = res.get_object() if res is not None else DictionaryObject()
        fonts = res.get("/Font")
        fonts = fonts.get_object() if fonts is not None else DictionaryObject()
        fonts[NameObject("/ArmcapMade")] = font_ref
        res[NameObject("/Font")] = fonts
        page[NameObject("/Resources")] = res
    stamp_date = when.astimezone(_dt.timezone.utc).strftime("D:%Y%m%d%H%M%SZ")
    meta = dict(reader.metadata or {})
    meta.update({"/CreationDate": stamp_date, "/ModDate": stamp_date})
    writer.add_metadata(meta)
    out = io.BytesIO()
    writer.write(out)
    return out.getvalue()


def _is_stamp(ref) -> bool:
    return PDF_MARK in ref.get_object()


def stamp_file(path: Path, when: _dt.datetime) -> None:
    """Stamp a written report file (``.pdf`` or ``.html``; other files carry no time) in place."""
    path = Path(path)
    if path.suffix == ".pdf":
        atomic_write_bytes(path, stamp_pdf(path.read_bytes(), when))
    elif path.suffix == ".html":
        page = path.read_text(encoding="utf-8")
        atomic_write_bytes(path, stamp_html(page, when).encode("utf-8"))
