"""A self-contained HTML page of measured figures, tables and pictures (the demo's ``index.html``).

The page is one file beside its PNG pictures, which it names by paths relative to its own folder (so the folder
can be moved or served as it is); it loads nothing from elsewhere: no style sheet, font or script. Text is
escaped; a span between backticks is set as code.

A short inline script marks every picture once the page has loaded: ``data-loaded="yes"`` on an ``<img>`` that
decoded (natural width above 0), ``"no"`` on one that did not, and on ``<body>`` the attribute ``data-images``
``"N loaded, M broken"``. A headless browser's DOM dump shows whether every picture loaded
(``tests/cli/test_demo_page.py``).
"""

from __future__ import annotations

import html
import os
import re
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath

from freespace.core.atomic import atomic_write
from freespace.core.errors import FreespaceInputError

PathLike = str | os.PathLike[str]


@dataclass(frozen=True)
class Picture:
    """One picture of the page.

    Attributes:
        path: the PNG file, relative to the page's folder, with forward slashes (``road/bdd_0001.png``).
        caption: what it shows (plain text).
    """

    path: str
    caption: str


@dataclass(frozen=True)
class Gallery:
    """Pictures side by side (wrapping), each with its caption below it.

    Attributes:
        pictures: the pictures, in order.
        wide: one picture a row, at the page's width (for wide pictures), instead of two or three.
    """

    pictures: tuple[Picture, ...]
    wide: bool = False


@dataclass(frozen=True)
class Figure:
    """One measured figure, what it means and the figure of the full evaluation it compares with.

    Attributes:
        name: what was measured, on what (``"drivable IoU, 7 BDD100K frames"``).
        value: the figure this run measured (``"62.8 %"``).
        meaning: a sentence on what the figure means.
        reference: the figure of the full evaluation and where it comes from (``"62.8 % (README, results)"``).
    """

    name: str
    value: str
    meaning: str
    reference: str


@dataclass(frozen=True)
class Figures:
    """A table of :class:`Figure` rows (columns: figure, this run, what it means, full evaluation)."""

    rows: tuple[Figure, ...]


@dataclass(frozen=True)
class Table:
    """A plain table of text cells.

    Attributes:
        header: column titles.
        rows: rows of cells, each as long as ``header``.
        caption: a line above the table (optional).
    """

    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    caption: str = ""

    def __post_init__(self) -> None:
        bad = [i for i, row in enumerate(self.rows) if len(row) != len(self.header)]
        if bad:
            raise FreespaceInputError(f"table rows {bad} do not have the header's {len(self.header)} cells")


#: What a section holds, in order: a paragraph (a str), a gallery, a figures table or a plain table.
Block = str | Gallery | Figures | Table


@dataclass(frozen=True)
class Section:
    """One section of the page.

    Attributes:
        title: its heading.
        blocks: its paragraphs, galleries and tables, in order.
        badge: a short label set beside the heading (``"reduced run"``), or "".
    """

    title: str
    blocks: tuple[Block, ...]
    badge: str = ""


@dataclass(frozen=True)
class Page:
    """A whole page.

    Attributes:
        title: the page's title and top heading.
        intro: paragraphs under the top heading.
        sections: the sections, in order.
    """

    title: str
    intro: tuple[str, ...]
    sections: tuple[Section, ...]

    def pictures(self) -> Iterator[Picture]:
        """Every picture of the page, in order."""
        for section in self.sections:
            for block in section.blocks:
                if isinstance(block, Gallery):
                    yield from block.pictures


_STYLE = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em; color: #222;
       line-height: 1.45; }
h1 { font-size: 1.7em; } h2 { font-size: 1.3em; margin-top: 2em; border-bottom: 1px solid #ccc; }
.badge { font-size: 0.7em; background: #f3d36b; border-radius: 4px; padding: 0.1em 0.5em; margin-left: 0.6em;
         vertical-align: middle; }
code { background: #f2f2f2; padding: 0 0.25em; border-radius: 3px; font-size: 0.92em; }
table { border-collapse: collapse; margin: 1em 0; font-size: 0.93em; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.6em; text-align: left; vertical-align: top; }
th { background: #f5f5f5; }
td.value { font-weight: bold; white-space: nowrap; }
.gallery { display: flex; flex-wrap: wrap; gap: 1em; margin: 1em 0; }
figure { margin: 0; flex: 1 1 300px; max-width: 48%; }
.wide figure { max-width: 100%; flex-basis: 100%; }
figure img { width: 100%; height: auto; border: 1px solid #ddd; }
figcaption { font-size: 0.88em; color: #444; }
"""

#: Marks each picture loaded or broken after the load event (module docstring).
_SCRIPT = """
window.addEventListener("load", function () {
  var images = document.images, loaded = 0, broken = 0;
  for (var i = 0; i < images.length; i++) {
    var ok = images[i].complete && images[i].naturalWidth > 0;
    images[i].setAttribute("data-loaded", ok ? "yes" : "no");
    if (ok) { loaded++; } else { broken++; }
  }
  document.body.setAttribute("data-images", loaded + " loaded, " + broken + " broken");
});
"""

_CODE = re.compile(r"`([^`]+)`")


def _text(text: str) -> str:
    """``text`` escaped for HTML, spans between backticks as ``<code>``."""
    return _CODE.sub(lambda m: f"<code>{m.group(1)}</code>", html.escape(text, quote=True))


def _check_path(path: str) -> str:
    """A picture path as the page writes it: relative, forward slashes, no ``..``.

    Raises:
        FreespaceInputError: an absolute path, a backslash, an empty one or one that leaves the page's folder.
    """
    p = PurePosixPath(path)
    if not path or "\\" in path or p.is_absolute() or ".." in p.parts:
        raise FreespaceInputError(f"a picture's path must be relative to the page, inside its folder, got {path!r}")
    return path


#: The columns of a :class:`Figures` table.
_FIGURES_HEADER = ("figure", "this run", "what it means", "the full evaluation")


def _table(header: Sequence[str], rows: Iterable[Sequence[str]], value_column: int | None = None) -> str:
    """An HTML table of ``header`` and ``rows`` of cell texts (:func:`_text`); the cells of ``value_column`` in
    class ``value``."""
    head = "<tr>" + "".join(f"<th>{_text(h)}</th>" for h in header) + "</tr>"
    body = "".join("<tr>" + "".join(_cell(c, i == value_column) for i, c in enumerate(row)) + "</tr>" for row in rows)
    return f"<table>{head}{body}</table>"


def _cell(text: str, value: bool) -> str:
    attributes = ' class="value"' if value else ""
    return f"<td{attributes}>{_text(text)}</td>"


def _block(block: Block) -> str:
    if isinstance(block, str):
        return f"<p>{_text(block)}</p>"
    if isinstance(block, Gallery):
        figures = "".join(
            f'<figure><img src="{html.escape(_check_path(p.path), quote=True)}" alt="{html.escape(p.caption)}">'
            f"<figcaption>{_text(p.caption)}</figcaption></figure>"
            for p in block.pictures
        )
        return f'<div class="gallery{" wide" if block.wide else ""}">{figures}</div>'
    if isinstance(block, Figures):
        rows = [(f.name, f.value, f.meaning, f.reference) for f in block.rows]
        return _table(_FIGURES_HEADER, rows, value_column=1)
    if isinstance(block, Table):
        caption = f"<p>{_text(block.caption)}</p>" if block.caption else ""
        return caption + _table(block.header, block.rows)
    raise FreespaceInputError(f"a section block must be a str, Gallery, Figures or Table, got {type(block).__name__}")


def render_page(page: Page) -> str:
    """The page as one HTML document (UTF-8 text)."""
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        '<meta name="viewport" content="width=device-width, initial-scale=1">',
        f"<title>{html.escape(page.title)}</title><style>{_STYLE}</style></head><body>",
        f"<h1>{_text(page.title)}</h1>",
        *(f"<p>{_text(p)}</p>" for p in page.intro),
    ]
    for section in page.sections:
        badge = f'<span class="badge">{_text(section.badge)}</span>' if section.badge else ""
        parts.append(f"<section><h2>{_text(section.title)}{badge}</h2>")
        parts += [_block(b) for b in section.blocks]
        parts.append("</section>")
    parts.append(f"<script>{_SCRIPT}</script></body></html>")
    return "\n".join(parts) + "\n"


def write_page(page: Page, path: PathLike) -> Path:
    """Write ``page`` to ``path`` (under a temporary name, then renamed) once every picture it names exists.

    Raises:
        FreespaceInputError: a picture path that is not relative to the page's folder, or a picture file that
            is not there (all missing ones named).
    """
    final = Path(path)
    missing = [p.path for p in page.pictures() if not (final.parent / _check_path(p.path)).is_file()]
    if missing:
        raise FreespaceInputError(f"the page names pictures that are not there: {', '.join(missing)}", final)
    text = render_page(page)
    final.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(final, suffix=".html") as tmp:
        tmp.write_text(text, encoding="utf-8")
    return final


__all__ = ["Block", "Figure", "Figures", "Gallery", "Page", "Picture", "Section", "Table", "render_page", "write_page"]
