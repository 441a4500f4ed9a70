"""Report builder: one document, written as Markdown and as a self-contained HTML page.

Content is added as headings (with anchors), paragraphs, tables and figures (PNG bytes). The
same content renders to both formats, so the two pages never disagree.

Numbers in tables: a :class:`Num` cell keeps the value and its display text. The HTML page shows
it right-aligned in tabular figures, never wrapped, with the typographic minus U+2212; its
``data-value`` attribute holds the plain ASCII form (Python ``float()`` / ``complex()``
syntax), and copying from the page turns U+2212 back into ASCII ``-``, so a pasted value parses.
The Markdown page writes ASCII ``-`` in tables (it is pasted from as text). Prose keeps U+2212.

The HTML page embeds its figures (``data:`` URIs) and needs no other file; it has a viewport for
narrow screens, on which wide tables scroll inside their own box and the summary (``table(...,
stack=True)``) turns each row into a block.
"""

from __future__ import annotations

import base64
import cmath
import html
import io
import math
import re
from dataclasses import dataclass, field

__all__ = [
    "Report",
    "Num",
    "Link",
    "MINUS",
    "FIGURE_DPI",
    "fmt_number",
    "fmt_complex",
    "prose",
    "png_of",
]

MINUS = "\u2212"
FIGURE_DPI = 200  # twice the 100 dpi of a standard screen: sharp on a high-density display


def png_of(fig, dpi: int = FIGURE_DPI) -> tuple[bytes, tuple[int, int]]:
    """A matplotlib figure as PNG bytes and its pixel size. The image is reduced to a palette of
    256 colours without dithering (line plots and charts use far fewer): a third of the bytes,
    the same picture."""
    from PIL import Image

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    im = Image.open(io.BytesIO(buf.getvalue())).convert("RGB")
    pal = im.quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    out = io.BytesIO()
    pal.save(out, format="PNG", optimize=True)
    return out.getvalue(), im.size


def fmt_number(x: float, digits: int = 6, ascii_minus: bool = False) -> str:
    """``x`` to ``digits`` significant digits; non-finite values as words, not ``inf``."""
    if isinstance(x, float) and not math.isfinite(x):
        return "not finite" if math.isnan(x) else ("+∞" if x > 0 else f"{MINUS}∞")
    s = f"{x:.{digits}g}"
    return s if ascii_minus else s.replace("-", MINUS)


def fmt_complex(z: complex, digits: int = 6, ascii_minus: bool = False) -> str:
    """``a+bj`` with no spaces (so ``complex()`` parses it once the minus is ASCII)."""
    if not (cmath.isfinite(z)):
        return "not finite"
    re_s = f"{z.real:.{digits}g}"
    im_s = f"{abs(z.imag):.{digits}g}"
    s = f"{re_s}{'-' if z.imag < 0 else '+'}{im_s}j"
    return s if ascii_minus else s.replace("-", MINUS)


@dataclass(frozen=True)
class Num:
    """A numeric table cell: ``value`` (float, int or complex) shown with ``digits`` significant
    digits and an optional ``suffix`` (e.g. " %" or " (×3)")."""

    value: float | int | complex
    digits: int = 6
    suffix: str = ""
    scale: float = 1.0  # shown value = value * scale (e.g. 100 for a percentage)

    def text(self, ascii_minus: bool = False) -> str:
        v = self.value * self.scale if self.scale != 1.0 else self.value
        if isinstance(v, complex):
            body = fmt_complex(v, self.digits, ascii_minus)
        elif isinstance(v, int) and not isinstance(v, bool):
            body = str(v) if ascii_minus else str(v).replace("-", MINUS)
        else:
            body = fmt_number(float(v), self.digits, ascii_minus)
        return body + self.suffix

    def data(self) -> str:
        v = self.value
        if isinstance(v, complex):
            return fmt_complex(v, 17, ascii_minus=True)
        return repr(v) if isinstance(v, int) else repr(float(v))


@dataclass(frozen=True)
class Link:
    """A table cell (or paragraph part) that links to an anchor of the page."""

    text: str
    anchor: str
    cls: str = ""


@dataclass
class _Block:
    kind: str  # "h", "p", "table", "figure", "pre", "list"
    data: tuple


_RESULT_CLASSES = {"pass": "pass", "FAIL": "fail"}


_MINUS_RE = re.compile(r"(?<![\w.)\]])-(?=\.?\d)|(?<=\d[eE])-(?=\d)")


def prose(text: str) -> str:
    """Typography of numbers in running text: a minus sign before a digit as U+2212, ``+-`` as
    ``±``, ``->`` as ``→`` (so a page has one minus sign; copying turns it back to ASCII)."""
    text = text.replace("+-", "±").replace("->", "→")
    return _MINUS_RE.sub(MINUS, text)


def anchor_of(text: str) -> str:
    """A stable HTML id for a heading: lower case, runs of other characters as '-'."""
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-") or "section"


@dataclass
class Report:
    """An ordered list of blocks; ``render`` gives ``(markdown, html)``.

    ``meta`` (label → text) is printed under the title (generation time, commit, version)."""

    title: str
    meta: dict[str, str] = field(default_factory=dict)
    blocks: list[_Block] = field(default_factory=list)
    _ids: set[str] = field(default_factory=set, repr=False)

    def heading(self, text: str, level: int = 2, anchor: str | None = None, cls: str = "") -> str:
        """Add a heading; returns its anchor (unique within the page)."""
        base = anchor or anchor_of(text)
        aid, k = base, 2
        while aid in self._ids:
            aid, k = f"{base}-{k}", k + 1
        self._ids.add(aid)
        self.blocks.append(_Block("h", (level, text, aid, cls)))
        return aid

    def paragraph(self, text: str, cls: str = "") -> None:
        self.blocks.append(_Block("p", (prose(text), cls)))

    def bullets(self, items: list[str | Link]) -> None:
        self.blocks.append(_Block("list", (list(items),)))

    def preformatted(self, text: str) -> None:
        self.blocks.append(_Block("pre", (text,)))

    def table(
        self,
        headers: list[str],
        rows: list[list[object]],
        *,
        row_classes: list[str] | None = None,
        stack: bool = False,
        caption: str = "",
        cls: str = "",
        table_id: str = "",
    ) -> None:
        """A table; cells are text, :class:`Num`, :class:`Link`, or numbers (shown as
        :class:`Num`). ``stack``: on a narrow screen each row becomes a block of label: value
        lines (for the summary). ``row_classes``: a CSS class per row ("fail" highlights)."""
        cells = [[_cell(c) for c in r] for r in rows]
        rc = list(row_classes) if row_classes is not None else [""] * len(rows)
        self.blocks.append(
            _Block("table", (list(headers), cells, rc, stack, caption, cls, table_id))
        )

    def figure(self, png: bytes, caption: str, name: str, size: tuple[int, int]) -> None:
        """A PNG figure: its bytes, caption, file name (for the Markdown page's optional files)
        and pixel size (shown at half of it: the PNGs are drawn at twice screen resolution)."""
        self.blocks.append(_Block("figure", (png, caption, name, size)))

    def figures(self) -> list[tuple[str, bytes]]:
        """(file name, PNG bytes) of every figure."""
        return [(b.data[2], b.data[0]) for b in self.blocks if b.kind == "figure"]

    # ------------------------------------------------------------------ Markdown
    def markdown(self, figure_files: bool = False) -> str:
        # a link goes to its heading as Markdown renderers name it (GitHub's slug of the text)
        slugs = {b.data[2]: _md_slug(b.data[1]) for b in self.blocks if b.kind == "h"}

        def cell(c: object) -> str:
            if isinstance(c, Link):
                return f"[{c.text}](#{slugs.get(c.anchor, c.anchor)})"
            return _md_cell(c)

        out = [f"# {self.title}", ""]
        if self.meta:
            out += ["  ".join(f"{k}: {v}" for k, v in self.meta.items()), ""]
        for b in self.blocks:
            if b.kind == "h":
                level, text, aid, _ = b.data
                out += ["#" * level + " " + text, ""]
            elif b.kind == "p":
                out += [b.data[0], ""]
            elif b.kind == "list":
                out += [f"- {cell(i)}" for i in b.data[0]] + [""]
            elif b.kind == "pre":
                out += ["```", b.data[0].rstrip("\n"), "```", ""]
            elif b.kind == "table":
                headers, rows, _, _, caption, _, _ = b.data
                if caption:
                    out += [f"*{caption}*", ""]
                out.append("| " + " | ".join(h.replace("|", "\\|") for h in headers) + " |")
                out.append(
                    "|"
                    + "".join(
                        "---:|" if _numeric_col(rows, i) else "---|" for i in range(len(headers))
                    )
                )
                for r in rows:
                    out.append("| " + " | ".join(cell(c).replace("|", "\\|") for c in r) + " |")
                out.append("")
            elif b.kind == "figure":
                _, caption, name, _ = b.data
                if figure_files:
                    out += [f"![{caption}]({name})", "", f"*{caption}*", ""]
                else:
                    out += [f"*Figure: {caption} (in the HTML report).*", ""]
        return "\n".join(out)

    # ------------------------------------------------------------------ HTML
    def html(self) -> str:
        esc = html.escape
        parts = [
            "<!doctype html>",
            "<html lang='en'><head><meta charset='utf-8'>",
            "<meta name='viewport' content='width=device-width, initial-scale=1'>",
            f"<title>{esc(self.title)}</title>",
            f"<style>{_CSS}</style>",
            "</head><body>",
            f"<h1>{esc(self.title)}</h1>",
        ]
        if self.meta:
            parts.append(
                "<p class='meta'>"
                + " · ".join(
                    f"<span>{esc(k)}: <span class='v'>{esc(v)}</span></span>"
                    for k, v in self.meta.items()
                )
                + "</p>"
            )
        for b in self.blocks:
            if b.kind == "h":
                level, text, aid, cls = b.data
                c = f" class='{cls}'" if cls else ""
                parts.append(f"<h{level} id='{aid}'{c}>{esc(text)}</h{level}>")
            elif b.kind == "p":
                text, cls = b.data
                c = f" class='{cls}'" if cls else ""
                parts.append(f"<p{c}>{esc(text)}</p>")
            elif b.kind == "list":
                parts.append(
                    "<ul>" + "".join(f"<li>{_html_inline(i)}</li>" for i in b.data[0]) + "</ul>"
                )
            elif b.kind == "pre":
                parts.append(f"<pre>{esc(b.data[0])}</pre>")
            elif b.kind == "table":
                parts.append(_html_table(*b.data))
            elif b.kind == "figure":
                png, caption, name, (w, h) = b.data
                data = base64.b64encode(png).decode("ascii")
                parts.append(
                    f"<figure><img alt='{esc(caption)}' width='{w // 2}' height='{h // 2}' "
                    f"src='data:image/png;base64,{data}'>"
                    f"<figcaption>{esc(caption)}</figcaption></figure>"
                )
        parts.append(f"<script>{_COPY_SCRIPT}</script>")
        parts.append("</body></html>")
        return "\n".join(parts)


# ---------------------------------------------------------------------- cells


def _cell(value: object) -> object:
    if isinstance(value, (Num, Link)):
        return value
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, (int, float, complex)):
        return Num(value)
    if value is None:
        return "—"
    return prose(str(value))


def _numeric_col(rows: list[list[object]], i: int) -> bool:
    vals = [r[i] for r in rows if i < len(r) and r[i] not in ("", "—")]
    return bool(vals) and all(isinstance(v, Num) for v in vals)


def _md_cell(c: object) -> str:
    if isinstance(c, Num):
        return c.text(ascii_minus=True)
    if isinstance(c, Link):
        return f"[{c.text}](#{c.anchor})"
    return str(c)


def _md_slug(text: str) -> str:
    """A heading's anchor as GitHub-flavoured Markdown derives it: lower case, punctuation other
    than '-' and '_' dropped, spaces as '-'."""
    return re.sub(r"[^\w\- ]", "", text.lower()).replace(" ", "-")


def _html_inline(c: object) -> str:
    if isinstance(c, Link):
        cls = f" class='{c.cls}'" if c.cls else ""
        return f"<a href='#{c.anchor}'{cls}>{html.escape(c.text)}</a>"
    return html.escape(str(c))


def _html_table(headers, rows, row_classes, stack, caption, cls, table_id) -> str:
    esc = html.escape
    classes = " ".join(x for x in ("stack" if stack else "", cls) if x)
    attrs = (f" id='{esc(table_id)}'" if table_id else "") + (
        f" class='{classes}'" if classes else ""
    )
    out = [f"<div class='tw'><table{attrs}>"]
    if caption:
        out.append(f"<caption>{esc(caption)}</caption>")
    numeric = [_numeric_col(rows, i) for i in range(len(headers))]
    out.append(
        "<thead><tr>"
        + "".join(
            f"<th{' class=' + chr(39) + 'n' + chr(39) if numeric[i] else ''}>{esc(h)}</th>"
            for i, h in enumerate(headers)
        )
        + "</tr></thead><tbody>"
    )
    for r, rcls in zip(rows, row_classes, strict=True):
        tds = []
        for i, c in enumerate(r):
            label = f" data-label='{esc(headers[i])}'" if stack and i < len(headers) else ""
            if isinstance(c, Num):
                tds.append(
                    f"<td class='n'{label} data-value='{esc(c.data())}'>{esc(c.text())}</td>"
                )
            elif isinstance(c, Link):
                tds.append(f"<td{label}>{_html_inline(c)}</td>")
            else:
                k = _RESULT_CLASSES.get(str(c), "") or ("n" if numeric[i] else "")
                kc = f" class='{k}'" if k else ""
                tds.append(f"<td{kc}{label}>{esc(str(c))}</td>")
        rc = f" class='{rcls}'" if rcls else ""
        out.append(f"<tr{rc}>" + "".join(tds) + "</tr>")
    out.append("</tbody></table></div>")
    return "".join(out)


_CSS = (
    "body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;max-width:1180px;"
    "margin:1.5em auto;padding:0 1em;line-height:1.4;color:#222}"
    "h1{margin-bottom:.2em}h2{margin-top:2em;border-bottom:1px solid #ccc;padding-bottom:.2em}"
    "h2.fail{color:#a00;border-bottom-color:#d66}"
    ".meta{color:#555;font-size:13px}.meta .v{font-family:ui-monospace,monospace}"
    ".tw{overflow-x:auto;max-width:100%;margin:1em 0}"
    "table{border-collapse:collapse}caption{text-align:left;font-size:13px;color:#555;"
    "padding:2px 0}"
    "td,th{border:1px solid #bbb;padding:3px 8px;font-size:13px;text-align:left;"
    "vertical-align:top}th{background:#eee}"
    "td.n{text-align:right;white-space:nowrap;font-variant-numeric:tabular-nums;"
    "font-family:ui-monospace,'DejaVu Sans Mono',monospace}th.n{text-align:right}"
    "table.stack td{white-space:nowrap}"
    "td.fail{color:#a00;font-weight:bold}td.pass{color:#070}"
    "tr.fail td{background:#fde8e8}tr.note td{color:#555}"
    "p.fail{background:#fde8e8;border-left:4px solid #a00;padding:6px 10px}"
    "figure{margin:1em 0}img{max-width:100%;height:auto}"
    "figcaption{font-size:13px;color:#555}pre{background:#f6f6f6;padding:8px;overflow-x:auto}"
    "a{color:#0650a8}"
    "@media (max-width:900px){body{padding:0 .5em}"
    "table.stack,table.stack tbody,table.stack tr,table.stack td{display:block;width:auto}"
    "table.stack thead{display:none}table.stack tr{border:1px solid #bbb;margin:0 0 .6em 0}"
    "table.stack td{border:none;border-bottom:1px solid #eee;text-align:left;"
    "white-space:normal}"
    "table.stack td::before{content:attr(data-label);display:inline-block;min-width:11.5em;"
    "color:#555;font-family:system-ui,sans-serif}"
    "table.stack td.n{text-align:left}}"
)

# Copying from the page gives ASCII minus signs, so a pasted number parses (float(), complex()).
_COPY_SCRIPT = (
    "document.addEventListener('copy',function(e){var s=String(window.getSelection());"
    "if(s.indexOf('\\u2212')<0)return;e.clipboardData.setData('text/plain',"
    "s.replace(/\\u2212/g,'-'));e.preventDefault();});"
)
