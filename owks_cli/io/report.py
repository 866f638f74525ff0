"""The evaluation report's text: one list of blocks, rendered as Markdown (``report.md``) and as one
self-contained HTML page (``report.html``: pictures embedded as ``data:`` URIs, inline CSS, no script, nothing
fetched).

``stages/evaluate.py`` and ``stages/report.py`` compute the numbers and draw the pictures; this module only lays
them out. Text is of two kinds: owks' own (``str``: headings, sentences, numbers, descriptor names; backticks mark
code), and :class:`Name`, text that came from the user's files (class and mesh names, messages quoting them),
which both renderings show as written and never as markup (:mod:`owks_cli.io.markup` for Markdown,
:func:`html.escape` for HTML).
"""

from __future__ import annotations

import base64
import html
import re
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import quote

from owks_cli.errors import ArtefactError
from owks_cli.io.markup import md, md_link


@dataclass(frozen=True)
class Name:
    """Text from the user's files: escaped in both renderings, no backtick read as code."""

    text: str


@dataclass(frozen=True)
class Link:
    """A table cell naming a picture of the report's folder: a link to the file in Markdown, to the embedded
    picture in HTML (plain text where the page does not embed it)."""

    label: str | Name
    file: str


@dataclass(frozen=True)
class Value:
    """A score cell: ``mean`` and, where known, its interval ``[lo, hi]``; ``mean`` None prints '-'."""

    mean: float | None
    lo: float | None = None
    hi: float | None = None

    def text(self) -> str:
        if self.mean is None:
            return "-"
        return f"{self.mean:.3f}" if self.lo is None else f"{self.mean:.3f} [{self.lo:.3f}, {self.hi:.3f}]"


Inline = str | Name
Cell = str | Name | Link | Value


@dataclass(frozen=True)
class Heading:
    text: str
    level: int = 2


@dataclass(frozen=True)
class Para:
    parts: tuple[Inline, ...]


@dataclass(frozen=True)
class Bullets:
    """A list, after the line ``intro``."""

    intro: str
    items: tuple[tuple[Inline, ...], ...]


@dataclass(frozen=True)
class Image:
    """A picture of the report's folder, ``file`` its name there."""

    alt: str
    file: str


@dataclass(frozen=True)
class Gallery:
    """Pictures that the Markdown only links from a table (:class:`Link`) and the HTML page shows folded."""

    title: str
    images: tuple[Image, ...]


#: What a row's standing cell says (:attr:`Table.marks`).
BEST, TIED = "best", "tied with the best"


@dataclass(frozen=True)
class Table:
    """Rows of cells under ``head``; ``kind`` names the table for the page's readers (its HTML class); ``marks``,
    when given, one per row (:data:`BEST`, :data:`TIED` or ""), add a last column headed ``mark_head``."""

    head: tuple[str, ...]
    rows: tuple[tuple[Cell, ...], ...]
    kind: str = ""
    marks: tuple[str, ...] = ()
    mark_head: str = "standing"


Block = Heading | Para | Bullets | Image | Gallery | Table


# --- Markdown -------------------------------------------------------------------------------------------------


def _md_inline(parts) -> str:
    return "".join(md(p.text) if isinstance(p, Name) else p for p in parts)


def _md_cell(cell: Cell) -> str:
    if isinstance(cell, Link):
        return md_link(cell.label.text if isinstance(cell.label, Name) else cell.label, cell.file)
    if isinstance(cell, Value):
        return cell.text()
    return _md_inline((cell,))


def _md_block(block: Block) -> str:
    if isinstance(block, Heading):
        return f"{'#' * block.level} {block.text}"
    if isinstance(block, Para):
        return _md_inline(block.parts)
    if isinstance(block, Bullets):
        return "\n".join(([block.intro] if block.intro else []) + [f"- {_md_inline(i)}" for i in block.items])
    if isinstance(block, Image):
        return f"![{md(block.alt)}]({quote(block.file)})"
    if isinstance(block, Gallery):
        return ""
    head = block.head + ((block.mark_head,) if block.marks else ())
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for k, row in enumerate(block.rows):
        cells = [_md_cell(c) for c in row] + ([block.marks[k] or "-"] if block.marks else [])
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def render_md(blocks: list[Block]) -> str:
    """The blocks as Markdown, one blank line between blocks; image links relative to the report's folder."""
    return "\n\n".join(text for text in map(_md_block, blocks) if text) + "\n"


# --- HTML -----------------------------------------------------------------------------------------------------

_CSS = """
body { font: 15px/1.45 system-ui, sans-serif; color: #1b1b1b; margin: 0; background: #fafafa; }
main { max-width: 1180px; margin: 0 auto; padding: 1.5em 2em 4em; background: #fff; }
h1 { font-size: 1.6em; margin-top: 0.2em; } h2 { border-bottom: 1px solid #ddd; padding-bottom: 0.2em; }
nav ol { columns: 2; font-size: 0.92em; }
table { border-collapse: collapse; margin: 0.8em 0 1.2em; font-size: 0.9em; }
th, td { border: 1px solid #d6d6d6; padding: 0.25em 0.55em; text-align: left; vertical-align: top; }
th { background: #f0f2f5; } tbody tr:nth-child(even) { background: #fafbfc; }
td { font-variant-numeric: tabular-nums; }
.ci { color: #666; font-size: 0.88em; white-space: nowrap; }
tr.best td:first-child { font-weight: bold; }
.badge { display: inline-block; padding: 0 0.45em; border-radius: 0.7em; font-size: 0.82em; white-space: nowrap; }
.badge.best { background: #1f6f3f; color: #fff; } .badge.tied { background: #dcefe3; color: #1f4f2f; }
figure { margin: 1em 0; } figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption { color: #555; font-size: 0.88em; }
code { background: #f2f2f2; padding: 0 0.2em; border-radius: 3px; }
details summary { cursor: pointer; font-weight: 600; margin: 0.6em 0; }
"""

#: Nothing but the page's own styles and embedded pictures is loaded, even were a name to slip past the escaping.
_POLICY = "default-src 'none'; img-src data:; style-src 'unsafe-inline'"

_CODE = re.compile(r"`([^`]+)`")


def _html_inline(parts) -> str:
    out = []
    for p in parts:
        text = html.escape(p.text if isinstance(p, Name) else p)
        out.append(text if isinstance(p, Name) else _CODE.sub(r"<code>\1</code>", text))
    return "".join(out)


class _Page:
    """One HTML rendering: the pictures embedded so far and their anchors."""

    def __init__(self, folder: Path, blocks: list[Block]):
        self.folder = folder
        images = [b for b in blocks if isinstance(b, Image)]
        images += [i for b in blocks if isinstance(b, Gallery) for i in b.images]
        self.anchors = {image.file: f"fig-{k}" for k, image in enumerate(images)}

    def cell(self, cell: Cell) -> str:
        if isinstance(cell, Link):
            label = _html_inline((cell.label,))
            anchor = self.anchors.get(cell.file)
            return f'<a href="#{anchor}">{label}</a>' if anchor else label
        if isinstance(cell, Value):
            if cell.lo is None or cell.mean is None:
                return cell.text()
            return f'{cell.mean:.3f} <span class="ci">[{cell.lo:.3f}, {cell.hi:.3f}]</span>'
        return _html_inline((cell,))

    def figure(self, image: Image) -> str:
        path = self.folder / image.file
        try:
            data = base64.b64encode(path.read_bytes()).decode("ascii")
        except OSError as exc:
            raise ArtefactError(f"{path}: cannot read the picture for report.html ({exc.strerror or exc})") from None
        alt = html.escape(image.alt)
        return (f'<figure id="{self.anchors[image.file]}"><img src="data:image/png;base64,{data}" alt="{alt}">'
                f"<figcaption>{alt}</figcaption></figure>")

    def table(self, t: Table) -> str:
        head = t.head + ((t.mark_head,) if t.marks else ())
        rows = []
        for k, row in enumerate(t.rows):
            mark = t.marks[k] if t.marks else ""
            cells = [self.cell(c) for c in row]
            if t.marks:
                kind = "best" if mark == BEST else "tied"
                cells.append(f'<span class="badge {kind}">{html.escape(mark)}</span>' if mark else "")
            css = ' class="best"' if mark == BEST else ' class="tied"' if mark == TIED else ""
            rows.append(f"<tr{css}>" + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
        kind = f' class="{html.escape(t.kind)}"' if t.kind else ""
        return (f"<table{kind}><thead><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head)
                + "</tr></thead><tbody>" + "".join(rows) + "</tbody></table>")

    def block(self, block: Block, section: int) -> str:
        if isinstance(block, Heading):
            anchor = f' id="sec-{section}"' if block.level == 2 else ""
            return f"<h{block.level}{anchor}>{_html_inline((block.text,))}</h{block.level}>"
        if isinstance(block, Para):
            return f"<p>{_html_inline(block.parts)}</p>"
        if isinstance(block, Bullets):
            items = "".join(f"<li>{_html_inline(i)}</li>" for i in block.items)
            return (f"<p>{_html_inline((block.intro,))}</p>" if block.intro else "") + f"<ul>{items}</ul>"
        if isinstance(block, Image):
            return self.figure(block)
        if isinstance(block, Gallery):
            if not block.images:
                return ""
            return (f"<details><summary>{_html_inline((block.title,))}</summary>"
                    + "".join(map(self.figure, block.images)) + "</details>")
        return self.table(block)


def render_html(blocks: list[Block], folder: Path, title: str) -> str:
    """The blocks as one HTML page, the pictures they name read from ``folder`` and embedded as base64 PNGs, with a
    table of contents of the level-2 headings.

    Raises
    ------
    ArtefactError
        A picture named cannot be read.
    """
    page = _Page(Path(folder), blocks)
    body, toc, section = [], [], 0
    for block in blocks:
        if isinstance(block, Heading) and block.level == 2:
            section += 1
            toc.append(f'<li><a href="#sec-{section}">{_html_inline((block.text,))}</a></li>')
        body.append(page.block(block, section))
    first = 1 if blocks and isinstance(blocks[0], Heading) and blocks[0].level == 1 else 0  # the title, then the toc
    parts = body[:first] + ([f"<nav><ol>{''.join(toc)}</ol></nav>"] if toc else []) + body[first:]
    return ("<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f'<meta http-equiv="Content-Security-Policy" content="{_POLICY}">'
            '<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>{html.escape(title)}</title><style>{_CSS}</style></head>\n<body><main>\n"
            + "\n".join(p for p in parts if p) + "\n</main></body></html>\n")
