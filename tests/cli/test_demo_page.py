"""The demo at a tiny size: its page in a real headless browser (every picture loads), its figures, and the
reference figures it quotes against the docs they come from."""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import shlex
import shutil
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import pytest

from freespace.cli import build_parser, main
from freespace.cli.demo import REFERENCES
from freespace.eval.html_page import Gallery, Page, Picture, Section, render_page

ROOT = Path(__file__).resolve().parents[2]
#: A demo of seconds: 2 + 2 barn frames, 1 epoch, 1 simulated road frame, 1 real frame of each sample folder,
#: 3 training road frames at 48 x 32 and 1 step of batch 2.
TINY = [
    "--per-class", "2", "--epochs", "1", "--workers", "1", "--road-frames", "1", "--real-frames", "1",
    "--drive-frames", "3", "--drive-size", "48x32", "--drive-iterations", "1", "--drive-batch", "2",
]  # fmt: skip
#: Browsers the page test looks for, in order (Debian's package chromium-headless-shell first).
BROWSERS = ("chromium-headless-shell", "chromium", "chromium-browser", "google-chrome")


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory) -> tuple[Path, str]:
    """One tiny demo run (with the sample data when it is beside the project): its folder and its stdout."""
    out = tmp_path_factory.mktemp("demo") / "demo_out"
    stdout = io.StringIO()
    with contextlib.redirect_stdout(stdout):
        assert main(["demo", "--out", str(out), "--seed", "1", *TINY]) == 0
    return out, stdout.getvalue()


def _browser() -> str:
    """A headless Chromium's path: skips without one, fails where env CI is set (CI installs it)."""
    for name in BROWSERS:
        path = shutil.which(name)
        if path:
            return path
    message = f"no headless Chromium found (looked for {', '.join(BROWSERS)}; Debian: chromium-headless-shell)"
    if os.environ.get("CI"):
        pytest.fail(f"CI is set but {message}")
    pytest.skip(message)


class _Images(HTMLParser):
    """The ``<img>`` tags of a DOM dump (their attributes) and ``<body>``'s ``data-images``."""

    def __init__(self) -> None:
        super().__init__()
        self.images: list[dict[str, str | None]] = []
        self.summary: str | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag == "img":
            self.images.append(dict(attrs))
        elif tag == "body":
            self.summary = dict(attrs).get("data-images")


def _loaded_dom(page: Path, profile: Path) -> _Images:
    """The page's DOM after its load event, as headless Chromium dumps it, parsed."""
    browser = _browser()
    command = [browser, "--no-sandbox", "--disable-gpu", f"--user-data-dir={profile}"]
    if "headless-shell" not in Path(browser).name:
        command.append("--headless")
    command += ["--virtual-time-budget=5000", "--dump-dom", page.resolve().as_uri()]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    parsed = _Images()
    parsed.feed(done.stdout)
    return parsed


def test_every_picture_of_the_demo_page_loads_in_a_browser(demo_run, tmp_path) -> None:
    out, _ = demo_run
    page = out / "index.html"
    text = page.read_text(encoding="utf-8")
    sources = re.findall(r'<img src="([^"]+)"', text)
    assert len(sources) >= 10  # road, collision and training pictures
    assert not [s for s in sources if s.startswith(("/", "file:", "http")) or ".." in s]  # relative, inside
    assert "<link" not in text and 'src="http' not in text  # nothing from elsewhere
    dom = _loaded_dom(page, tmp_path / "profile")
    assert [img["src"] for img in dom.images] == sources
    broken = [img["src"] for img in dom.images if img.get("data-loaded") != "yes"]
    assert not broken, f"pictures that did not load: {broken}"
    assert dom.summary == f"{len(sources)} loaded, 0 broken"


def test_the_browser_check_sees_a_broken_picture(tmp_path) -> None:
    import numpy as np

    from freespace.io.images import write_png

    write_png(tmp_path / "good.png", np.full((3, 4, 3), 200, dtype=np.uint8))
    (tmp_path / "bad.png").write_bytes(b"not a png")
    page = Page("t", (), (Section("s", (Gallery((Picture("good.png", "a"), Picture("bad.png", "b"))),)),))
    (tmp_path / "index.html").write_text(render_page(page), encoding="utf-8")
    dom = _loaded_dom(tmp_path / "index.html", tmp_path / "profile")
    assert [img.get("data-loaded") for img in dom.images] == ["yes", "no"]
    assert dom.summary == "1 loaded, 1 broken"


@pytest.mark.shared
def test_demo_page_shows_the_shipped_models_on_real_and_built_in_frames(demo_run, shared_data) -> None:
    out, stdout = demo_run
    summary = json.loads((out / "summary.json").read_text())
    assert summary["sample_data"] is not None
    road, collision, training = summary["road"], summary["collision"], summary["training"]
    assert road["model"] == "drive/default" and collision["model"] == "collision/default"
    assert road["bdd100k"]["frames"] == 1 and road["simulated"]["frames"] == 1
    (bdd,) = road["bdd100k"]["measurements"]
    assert bdd["bottom_ignore_rows"] == 180 and 0 <= bdd["binary_drivable_iou"] <= 1  # 25 % of 720 rows
    assert "free_ahead_m" in bdd["prediction"] and "free_ahead_m" in bdd["labels"]
    assert collision["barn_test"]["n"] == 2 and len(collision["realsense_cow"]["p_collision"]) == 1
    assert training["collision_reduced"]["cgmnet"]["epochs"] == 1
    assert training["road_reduced"]["iterations"] == 1
    text = (out / "index.html").read_text(encoding="utf-8")
    for needle in (
        "drive/default",
        "collision/default",
        "binary drivable IoU, 1 of the 7 real BDD100K frames",
        REFERENCES["bdd_iou"].figure,
        REFERENCES["collision_classic"].figure,
        "2 training frames of classic scenes, 1 epoch:",
        "reduced runs",
        REFERENCES["shipped_recipe"].command,
        REFERENCES["light_full"].figure,
        "Table 1",
    ):
        assert needle in text, needle
    assert "not found" not in text
    for picture in ("road/bdd_", "road/sim_", "collision/real_cow.png", "collision/real_tum.png"):
        assert f'src="{picture}' in text, picture
    assert "binary drivable IoU, 1 of the 7 real BDD100K frames" in stdout and "demo done in" in stdout


def test_every_reference_figure_is_in_the_docs_it_names() -> None:
    for key, ref in REFERENCES.items():
        files = re.findall(r"docs/[\w/.-]+\.md", ref.source) + (["README.md"] if "README" in ref.source else [])
        assert files, f"{key}: {ref.source!r} names no document"
        for name in files:
            text = (ROOT / name).read_text(encoding="utf-8")
            assert ref.figure in text, f"{key}: {ref.figure} not in {name}"
            if ref.row:  # on the shipped model's row, not only on an earlier model's
                lines = [line for line in text.splitlines() if ref.figure in line]
                assert any(r in line for line in lines for r in ref.row), f"{key}: {ref.figure} not on {ref.row}"
        if ref.command.startswith("freespace "):
            build_parser().parse_args(shlex.split(ref.command)[1:])  # the command still parses
        elif ref.command:
            assert (ROOT / shlex.split(ref.command)[1]).is_file(), ref.command
