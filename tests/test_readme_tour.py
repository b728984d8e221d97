"""The README's quick tour runs, and every ``freespace`` command the README and the guides show parses.

Which lines run, by a rule rather than by marks in the README:

* the lines of the fenced ``console`` block under ``## Quick tour`` that start with ``$ `` (a trailing ``\\``
  continues a line; ``#`` starts a comment), in order, in a temporary folder standing for a fresh clone: it
  links ``weights/`` and ``configs/`` of this repository, and ``../shared`` beside it when the sample data is
  there;
* every line but the expensive ones (:data:`PARSE_ONLY`: ``freespace demo``), with its sizes shrunk by
  :data:`TINY` (a flag there is set to the tiny value, replacing the README's or appended), so that the whole
  tour takes seconds;
* the lines that read ``../shared/data`` in a second test, which skips without the sample data (and fails
  under ``CI``, through the ``shared_data`` fixture).

``freespace`` lines run in this process through :func:`freespace.cli.main`; ``python -c CODE`` lines run their
code in this process too.
"""

from __future__ import annotations

import os
import re
import shlex
from collections.abc import Iterator
from pathlib import Path

import pytest

from freespace.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[1]
#: The sample data beside the repository (as in conftest.py).
SHARED_DATA = ROOT.parent / "shared" / "data"
README = ROOT / "README.md"
#: Guides and cards whose commands must parse too (the dated records keep the commands as they were run).
GUIDES = [
    ROOT / "docs" / "collision.md",
    ROOT / "docs" / "drivable-space.md",
    ROOT / "docs" / "metres.md",
    ROOT / "docs" / "calibration.md",
    ROOT / "docs" / "formats.md",
    ROOT / "weights" / "README.md",
    ROOT / "checkpoints" / "README.md",
    *sorted((ROOT / "docs" / "models").glob("*.md")),
]

#: Tour commands that only parse here: they take minutes and have their own tests.
PARSE_ONLY = {("demo",)}
#: (command, subcommand) -> flags set to tiny values for the tour test.
TINY: dict[tuple[str, ...], dict[str, list[str]]] = {
    ("barn", "generate"): {"--per-class": ["3"], "--workers": ["1"]},
    ("drive", "generate"): {"--n": ["6"], "--workers": ["1"], "--width": ["320"], "--height": ["180"]},
    ("collision", "train"): {"--epochs": ["1"]},
    ("drive", "train"): {"--iterations": ["2"], "--batch-size": ["2"]},
    ("depth", "train"): {"--iterations": ["2"], "--batch-size": ["2"]},
    ("drive", "eval"): {"--limit": ["2"]},
    ("depth", "eval"): {"--limit": ["2"]},
    ("bench", "cgm"): {"--min-time": ["0.01"]},
}


def _joined(lines: list[str]) -> Iterator[str]:
    """Lines with their ``\\`` continuations joined."""
    pending = ""
    for line in lines:
        if line.rstrip().endswith("\\"):
            pending += line.rstrip()[:-1] + " "
            continue
        yield pending + line
        pending = ""
    if pending:
        yield pending


def tour_commands(readme: Path = README) -> list[list[str]]:
    """The argv of each ``$`` line of the quick tour's console block, comments dropped, in order."""
    text = readme.read_text(encoding="utf-8")
    section = text.split("\n## Quick tour\n", 1)[1].split("\n## ", 1)[0]
    block = section.split("```console\n", 1)[1].split("\n```", 1)[0]
    commands = []
    for line in _joined(block.splitlines()):
        if line.startswith("$ "):
            commands.append(shlex.split(line[2:], comments=True))
    return commands


def shown_freespace_commands(path: Path) -> list[list[str]]:
    """The arguments after ``freespace`` of every command a Markdown file shows: lines of its code blocks (fenced
    or indented by four spaces) and its inline code spans that start with ``freespace``, ``$ freespace``,
    ``python -m freespace`` or ``torchrun ... -m freespace`` (a span of a command's name alone, such as
    ``freespace drive eval``, names it and is not a command)."""
    text = path.read_text(encoding="utf-8")
    candidates: list[str] = []
    code: list[str] = []
    fenced = False
    for line in text.splitlines():
        if line.startswith("```"):
            fenced = not fenced
            continue
        if fenced or line.startswith("    "):
            code.append(line.strip())
    candidates += list(_joined(code))
    prose = re.sub(r"```.*?```", "", text, flags=re.S)
    for span in re.findall(r"`([^`]+)`", prose):
        words = span.split()
        if len(words) > 3 or any(w.startswith("-") for w in words):  # `freespace drive eval` names a command
            candidates.append(" ".join(words))
    found = []
    for line in candidates:
        for part in line.removeprefix("$ ").split(" && "):
            match = re.match(r"(?:freespace|python3? -m freespace|torchrun .*?-m freespace)(?= |$)(.*)", part)
            if match:
                found.append(shlex.split(match.group(1), comments=True))
    return found


def tiny(argv: list[str]) -> list[str]:
    """``argv`` with the flags of :data:`TINY` for its command set to their tiny values."""
    out = list(argv)
    model_is_rule = "--model" in out and out[out.index("--model") + 1] == "rule"
    for flag, values in TINY.get(tuple(out[:2]), {}).items():
        if flag == "--epochs" and model_is_rule:
            continue  # the rule is tuned, not trained for epochs
        if flag in out:
            i = out.index(flag)
            out[i + 1 : i + 1 + len(values)] = values
        else:
            out += [flag, *values]
    return out


def _run(argv: list[str]) -> int:
    """Run one tour line in this process (the working folder is the tour's); its exit code."""
    if argv[:2] == ["python", "-c"]:
        exec(compile(argv[2], "<README tour>", "exec"), {"__name__": "__tour__"})
        return 0
    assert argv[0] == "freespace", f"the tour test runs freespace and python -c lines, not {argv[0]!r}"
    return main(tiny(argv[1:]))


def _reads_shared(argv: list[str]) -> bool:
    return any("../shared" in arg for arg in argv)


def _runnable(argv: list[str]) -> bool:
    return tuple(argv[1:2]) not in PARSE_ONLY


@pytest.fixture(scope="module")
def tour_dir(tmp_path_factory: pytest.TempPathFactory, one_torch_thread: None) -> Iterator[tuple[Path, dict]]:
    """A fresh-clone stand-in where the tour's lines that need no sample data have run; their exit codes."""
    base = tmp_path_factory.mktemp("tour")
    clone = base / "freespace"
    clone.mkdir()
    for name in ("weights", "configs"):
        (clone / name).symlink_to(ROOT / name, target_is_directory=True)
    if SHARED_DATA.is_dir():
        (base / "shared").symlink_to(SHARED_DATA.parent, target_is_directory=True)
    before = Path.cwd()
    os.chdir(clone)
    try:
        codes = {}
        for argv in tour_commands():
            if _runnable(argv) and not _reads_shared(argv):
                codes[shlex.join(argv)] = _run(argv)
        yield clone, codes
    finally:
        os.chdir(before)


def test_the_tour_is_found_and_covers_both_halves():
    commands = tour_commands()
    names = {tuple(argv[1:3]) for argv in commands if argv[0] == "freespace"}
    assert ("barn", "generate") in names and ("collision", "predict") in names
    assert ("drive", "measure") in names and ("depth", "predict") in names and ("demo",) in names
    assert all(argv[0] in ("freespace", "python") for argv in commands)


def test_quick_tour_runs(tour_dir):
    clone, codes = tour_dir
    assert len(codes) >= 15
    failed = [line for line, rc in codes.items() if rc != 0]
    assert not failed, f"README tour lines that failed: {failed}"
    assert (clone / "cgms" / "test_0.cgm.npz").is_file() and (clone / "seg.onnx").is_file()
    assert (clone / "runs" / "cgmnet" / "model.json").is_file()


@pytest.mark.shared
def test_quick_tour_lines_on_the_sample_data(tour_dir, shared_data, capsys):
    clone, _ = tour_dir
    lines = [argv for argv in tour_commands() if _runnable(argv) and _reads_shared(argv)]
    assert len(lines) >= 3
    before = Path.cwd()
    os.chdir(clone)
    try:
        failed = [shlex.join(argv) for argv in lines if _run(argv) != 0]
    finally:
        os.chdir(before)
    assert not failed, f"README tour lines that failed: {failed}"
    assert "free ahead" in capsys.readouterr().out


def test_tiny_sets_and_appends_flags():
    assert tiny(["barn", "generate", "--per-class", "300", "--out", "b"]) == [
        "barn", "generate", "--per-class", "3", "--out", "b", "--workers", "1",
    ]  # fmt: skip
    assert tiny(["collision", "train", "--model", "rule", "--data", "b"]) == [
        "collision", "train", "--model", "rule", "--data", "b",
    ]  # fmt: skip
    assert tiny(["cgm", "info", "x"]) == ["cgm", "info", "x"]


@pytest.mark.parametrize("path", [README, *GUIDES], ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_shown_command_parses(path):
    parser = build_parser()
    commands = shown_freespace_commands(path)
    if path in (README, ROOT / "docs" / "collision.md", ROOT / "docs" / "drivable-space.md"):
        assert len(commands) >= 5, f"{path.name}: commands not found"
    for argv in commands:
        try:
            args = parser.parse_args(argv)
        except SystemExit as exc:
            pytest.fail(f"{path.relative_to(ROOT)}: `freespace {shlex.join(argv)}` does not parse (exit {exc.code})")
        assert callable(args.run)


def test_shown_commands_are_extracted():
    sample = ROOT / "docs" / "formats.md"
    argvs = shown_freespace_commands(sample)
    assert ["cgm", "info", "FILE"] in argvs or any(a[:2] == ["drive", "generate"] for a in argvs)
