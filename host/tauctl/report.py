"""Report builder: one document, written as Markdown and as a self-contained HTML page.

Content is added as paragraphs, tables and figures (PNG files beside the report). The same
content renders to both formats, so the two pages never disagree.
"""

from __future__ import annotations

import base64
import html
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["Report"]


@dataclass
class _Block:
    kind: str  # "h", "p", "table", "figure", "pre"
    data: tuple


@dataclass
class Report:
    """An ordered list of blocks; ``write(dir, stem)`` renders ``stem.md`` and ``stem.html``."""

    title: str
    blocks: list[_Block] = field(default_factory=list)

    def heading(self, text: str, level: int = 2) -> None:
        self.blocks.append(_Block("h", (level, text)))

    def paragraph(self, text: str) -> None:
        self.blocks.append(_Block("p", (text,)))

    def preformatted(self, text: str) -> None:
        self.blocks.append(_Block("pre", (text,)))

    def table(self, headers: list[str], rows: list[list[object]]) -> None:
        self.blocks.append(_Block("table", (list(headers), [list(map(_cell, r)) for r in rows])))

    def figure(self, path: Path, caption: str) -> None:
        self.blocks.append(_Block("figure", (Path(path), caption)))

    # ------------------------------------------------------------------ rendering
    def markdown(self, base: Path) -> str:
        out = [f"# {self.title}", ""]
        for b in self.blocks:
            if b.kind == "h":
                level, text = b.data
                out += ["#" * level + " " + text, ""]
            elif b.kind == "p":
                out += [b.data[0], ""]
            elif b.kind == "pre":
                out += ["```", b.data[0].rstrip("\n"), "```", ""]
            elif b.kind == "table":
                headers, rows = b.data
                out.append("| " + " | ".join(headers) + " |")
                out.append("|" + "---|" * len(headers))
                for r in rows:
                    out.append("| " + " | ".join(c.replace("|", "\\|") for c in r) + " |")
                out.append("")
            elif b.kind == "figure":
                path, caption = b.data
                rel = _relative(path, base)
                out += [f"![{caption}]({rel})", "", f"*{caption}*", ""]
        return "\n".join(out)

    def html(self) -> str:
        esc = html.escape
        parts = [
            "<!doctype html><html><head><meta charset='utf-8'>",
            f"<title>{esc(self.title)}</title>",
            "<style>body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em}"
            "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;"
            "padding:3px 8px;font-size:13px}th{background:#eee}.fail{color:#b00;font-weight:bold}"
            ".pass{color:#070}img{max-width:100%}pre{background:#f6f6f6;padding:8px}</style>",
            "</head><body>",
            f"<h1>{esc(self.title)}</h1>",
        ]
        for b in self.blocks:
            if b.kind == "h":
                level, text = b.data
                parts.append(f"<h{level}>{esc(text)}</h{level}>")
            elif b.kind == "p":
                parts.append(f"<p>{esc(b.data[0])}</p>")
            elif b.kind == "pre":
                parts.append(f"<pre>{esc(b.data[0])}</pre>")
            elif b.kind == "table":
                headers, rows = b.data
                parts.append("<table><tr>" + "".join(f"<th>{esc(h)}</th>" for h in headers))
                for r in rows:
                    cells = []
                    for c in r:
                        cls = (
                            " class='fail'"
                            if c == "FAIL"
                            else (" class='pass'" if c == "pass" else "")
                        )
                        cells.append(f"<td{cls}>{esc(c)}</td>")
                    parts.append("<tr>" + "".join(cells) + "</tr>")
                parts.append("</table>")
            elif b.kind == "figure":
                path, caption = b.data
                data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
                parts.append(
                    f"<figure><img alt='{esc(caption)}' src='data:image/png;base64,{data}'>"
                    f"<figcaption>{esc(caption)}</figcaption></figure>"
                )
        parts.append("</body></html>")
        return "\n".join(parts)

    def write(self, directory: Path, stem: str = "report") -> tuple[Path, Path]:
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        md, page = directory / f"{stem}.md", directory / f"{stem}.html"
        md.write_text(self.markdown(directory))
        page.write_text(self.html())
        return md, page


def _cell(value: object) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, complex):
        sign = "+" if value.imag >= 0 else "−"
        return f"{value.real:.6g} {sign} {abs(value.imag):.6g}j"
    return str(value)


def _relative(path: Path, base: Path) -> str:
    try:
        return str(Path(path).resolve().relative_to(Path(base).resolve()))
    except ValueError:
        return str(path)
