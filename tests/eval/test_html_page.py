from __future__ import annotations

import re

import numpy as np
import pytest

from freespace.core.errors import FreespaceInputError
from freespace.eval.html_page import Figure, Figures, Gallery, Page, Picture, Section, Table, render_page, write_page
from freespace.io.images import write_png


def _page(*pictures: Picture) -> Page:
    figures = Figures((Figure("IoU <x>", "62.8 %", "overlap & union", "62.8 % (`README`)"),))
    table = Table(("a", "b"), (("1", "2"),), caption="bytes")
    section = Section("Road", ("see `docs/x.md` & more", figures, Gallery(pictures), table), badge="reduced run")
    return Page("demo <page>", ("intro",), (section,))


def test_render_escapes_text_and_sets_backticks_as_code():
    text = render_page(_page(Picture("road/a.png", 'a "quoted" <caption>')))
    assert text.startswith("<!DOCTYPE html>") and text.endswith("</html>\n")
    assert "<title>demo &lt;page&gt;</title>" in text and "IoU &lt;x&gt;" in text and "overlap &amp; union" in text
    assert "see <code>docs/x.md</code> &amp; more" in text and "62.8 % (<code>README</code>)" in text
    assert '<img src="road/a.png" alt="a &quot;quoted&quot; &lt;caption&gt;">' in text
    assert '<span class="badge">reduced run</span>' in text and "<th>a</th>" in text and "<td>2</td>" in text
    assert text.count("<script>") == 1 and "naturalWidth" in text and "http" not in text  # nothing from elsewhere


def test_page_lists_its_pictures_in_order():
    pictures = (Picture("b.png", "b"), Picture("a/c.png", "c"))
    assert tuple(_page(*pictures).pictures()) == pictures


@pytest.mark.parametrize("path", ["/abs/a.png", "../a.png", "a/../../b.png", "a\\\\b.png", ""])
def test_picture_paths_must_stay_inside_the_page_folder(path):
    with pytest.raises(FreespaceInputError, match="relative to the page"):
        render_page(_page(Picture(path, "x")))


def test_write_page_needs_every_picture_and_writes_atomically(tmp_path):
    page = _page(Picture("road/a.png", "a"), Picture("b.png", "b"))
    with pytest.raises(FreespaceInputError, match=re.escape("road/a.png, b.png")):
        write_page(page, tmp_path / "index.html")
    assert not (tmp_path / "index.html").exists()
    for name in ("road/a.png", "b.png"):
        write_png(tmp_path / name, np.zeros((2, 3, 3), dtype=np.uint8))
    assert write_page(page, tmp_path / "index.html") == tmp_path / "index.html"
    assert (tmp_path / "index.html").read_text(encoding="utf-8") == render_page(page)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.png", "index.html", "road"]  # no temporary left


def test_table_rows_must_match_the_header():
    with pytest.raises(FreespaceInputError, match=r"rows \[1\]"):
        Table(("a", "b"), (("1", "2"), ("3",)))


def test_unknown_block_is_refused():
    with pytest.raises(FreespaceInputError, match="got int"):
        render_page(Page("t", (), (Section("s", (3,)),)))  # type: ignore[arg-type]
