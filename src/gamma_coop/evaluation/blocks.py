"""The report's document model: blocks (headings, paragraphs, tables, figures) rendered to one self-contained
HTML file (figures as data URIs; no JS, no external references) or to Markdown with its PNGs beside it, so the
two formats never drift apart."""

from __future__ import annotations

import base64
import dataclasses
import html
import math
import mimetypes
import os
from pathlib import Path

CSS = """body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.5em}th,td{border:1px solid #ccc;padding:3px 8px;text-align:right}
th{background:#f2f2f2}td:first-child,th:first-child{text-align:left}img{max-width:100%}
figure{margin:1em 0}figcaption{font-size:0.9em;color:#555}.note{color:#a33}"""


@dataclasses.dataclass(frozen=True)
class Heading:
    level: int
    text: str


@dataclasses.dataclass(frozen=True)
class Paragraph:
    text: str
    note: bool = False       # something missing from the report
    link: str | None = None  # a relative path, shown as a link after the text


@dataclasses.dataclass(frozen=True)
class Cell:
    text: str
    bold: bool = False


@dataclasses.dataclass(frozen=True)
class Table:
    headers: list[str]
    rows: list[list[Cell]]


@dataclasses.dataclass(frozen=True)
class Figure:
    title: str
    path: Path               # an existing image file


Block = Heading | Paragraph | Table | Figure


def num(x: float, spec: str) -> str:
    return "n/a" if math.isnan(x) else format(x, spec)


def mean_se_text(mean: float, se: float, spec: str) -> str:
    return "n/a" if math.isnan(mean) else f"{format(mean, spec)} ± {num(se, spec)}"


def render_html(title: str, blocks: list[Block]) -> str:
    """The blocks as one HTML page."""
    body = "\n".join(html_block(b) for b in blocks)
    return (f'<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n<title>{html.escape(title)}</title>'
            f"\n<style>{CSS}</style>\n</head>\n<body>\n{body}\n</body>\n</html>\n")


def html_block(block: Block) -> str:
    e = html.escape
    if isinstance(block, Heading):
        return f"<h{block.level}>{e(block.text)}</h{block.level}>"
    if isinstance(block, Paragraph):
        # every report.md has its report.html beside it: the HTML links to the HTML
        href = block.link.removesuffix(".md") + ".html" if block.link and block.link.endswith(".md") else block.link
        text = e(block.text) + (f' <a href="{e(href)}">{e(href)}</a>' if block.link else "")
        return f'<p class="note">{text}</p>' if block.note else f"<p>{text}</p>"
    if isinstance(block, Table):
        head = "".join(f"<th>{e(h)}</th>" for h in block.headers)
        rows = "\n".join("<tr>" + "".join(f"<td><b>{e(c.text)}</b></td>" if c.bold else f"<td>{e(c.text)}</td>"
                                          for c in row) + "</tr>" for row in block.rows)
        return f"<table>\n<tr>{head}</tr>\n{rows}\n</table>"
    mime = mimetypes.guess_type(block.path.name)[0] or "application/octet-stream"
    data = base64.b64encode(block.path.read_bytes()).decode("ascii")
    return (f'<figure><img alt="{e(block.title)}" src="data:{mime};base64,{data}">'
            f"<figcaption>{e(block.title)}</figcaption></figure>")


def render_markdown(blocks: list[Block], out: Path) -> str:
    """The blocks as Markdown, figures linked relative to `out`."""
    return "\n\n".join(markdown_block(b, out) for b in blocks) + "\n"


def markdown_block(block: Block, out: Path) -> str:
    if isinstance(block, Heading):
        return f"{'#' * block.level} {block.text}"
    if isinstance(block, Paragraph):
        text = f"*{block.text}*" if block.note else block.text
        return text + (f" [{block.link}]({block.link})" if block.link else "")
    if isinstance(block, Table):
        lines = ["| " + " | ".join(md_text(h) for h in block.headers) + " |", "|---" * len(block.headers) + "|"]
        lines += ["| " + " | ".join(f"**{md_text(c.text)}**" if c.bold and c.text else md_text(c.text)
                                    for c in row) + " |" for row in block.rows]
        return "\n".join(lines)
    return f"![{md_text(block.title)}]({Path(os.path.relpath(block.path, out)).as_posix()})"


def md_text(text: str) -> str:
    return text.replace("|", "\\|")
