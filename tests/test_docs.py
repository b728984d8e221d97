"""The documentation holds together: links resolve, every shipped weight has a model card, and no text of the
product speaks of how it was developed (the numbered steps of the work, the machines it ran on, work promised for
later)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [
    ROOT / "README.md",
    ROOT / "weights" / "README.md",
    ROOT / "checkpoints" / "README.md",
    *sorted((ROOT / "docs").glob("*.md")),
    *sorted((ROOT / "docs" / "models").glob("*.md")),
]
#: Words that tell the story of the work instead of the product: a CPU class ("2 cores of an AMD EPYC") is fine.
#: Each alternative is split across two string pieces, so that this file passes its own scan.
HISTORY = re.compile(
    "|".join(
        (
            r"\bsess" r"ions? \d",
            r"\bsitt" r"ings?\b",
            r"\bthe V" r"M\b",
            r"\bV" r"Ms?\b",
            r"\blater " r"issues?\b",
            r"\bissue " r"\d",
            r"\b(?:another|earlier) " r"machine\b",
        )
    ),
    re.IGNORECASE,
)
#: Where the product's own text lives (the shipped weights are binary and left out).
PRODUCT_TEXT = [
    *DOCS,
    *sorted((ROOT / "configs").rglob("*.toml")),
    *sorted((ROOT / "src").rglob("*.py")),
    *sorted((ROOT / "src").rglob("*.cpp")),
    *sorted((ROOT / "benchmarks").glob("*.py")),
    *sorted((ROOT / "tests").rglob("*.py")),
]


def github_anchor(heading: str) -> str:
    """The anchor GitHub gives a Markdown heading: lower case, punctuation dropped, spaces to hyphens."""
    text = heading.strip().lower().replace("`", "")
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", path.read_text(encoding="utf-8"), flags=re.S)
    return {github_anchor(m) for m in re.findall(r"^#+ (.+)$", text, flags=re.M)}


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_relative_links_resolve(path):
    text = re.sub(r"```.*?```", "", path.read_text(encoding="utf-8"), flags=re.S)
    for target in re.findall(r"\]\(([^)\s]+)\)", text):
        if re.match(r"[a-z]+://", target):
            continue
        file_part, _, anchor = target.partition("#")
        linked = (path.parent / file_part).resolve() if file_part else path
        assert linked.exists(), f"{path.relative_to(ROOT)} links to {target}, which does not exist"
        if anchor and linked.is_file():
            assert anchor in _anchors(linked), f"{path.relative_to(ROOT)} links to {target}: no such heading"


def test_every_shipped_weight_has_a_model_card():
    index = (ROOT / "weights" / "README.md").read_text(encoding="utf-8")
    folders = sorted(p.parent for p in (ROOT / "weights").glob("*/*/model.json"))
    assert folders
    for folder in folders:
        card = ROOT / "docs" / "models" / f"{folder.parent.name}-{folder.name}.md"
        assert card.is_file(), f"no model card {card.relative_to(ROOT)} for weights/{folder.parent.name}/{folder.name}"
        text = card.read_text(encoding="utf-8")
        for part in ("license terms", "## Metrics", "freespace "):
            assert part in text, f"{card.name} lacks {part!r}"
        assert f"(../docs/models/{card.name})" in index, f"weights/README.md does not link {card.name}"


def test_the_readme_is_a_page_a_user_reads():
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert 120 <= len(lines) <= 220, f"README.md has {len(lines)} lines"


@pytest.mark.parametrize("path", PRODUCT_TEXT, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_no_text_speaks_of_how_it_was_developed(path):
    for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        match = HISTORY.search(line)
        assert not match, f"{path.relative_to(ROOT)}:{number}: {match.group(0)!r} speaks of the work, not the product"


def test_the_anchor_rule():
    assert github_anchor("The road simulator's data sets") == "the-road-simulators-data-sets"
    assert github_anchor("`freespace drive measure`") == "freespace-drive-measure"
