"""docs/cli.md is the parsers' own help, written by ``python -m freespace.cli.reference``; these tests keep the
two in step and the text independent of the terminal."""

from __future__ import annotations

import argparse
from pathlib import Path

from freespace.cli import build_parser
from freespace.cli.reference import REGENERATE, fixed_width_help, main, render_reference, walk_parsers

DOCS_CLI = Path(__file__).resolve().parents[2] / "docs" / "cli.md"


def test_docs_cli_md_is_up_to_date():
    expected = render_reference()
    actual = DOCS_CLI.read_text(encoding="utf-8") if DOCS_CLI.is_file() else ""
    assert actual == expected, f"docs/cli.md is out of date with the parsers: run `{REGENERATE}`"


def test_every_command_has_a_section():
    text = render_reference()
    progs = [p.prog for p, _ in walk_parsers(build_parser())]
    assert progs[0] == "freespace" and "freespace drive measure" in progs and "freespace export onnx" in progs
    for prog in progs:
        assert f"## `{prog}`" in text


def test_walk_order_and_summaries():
    root = argparse.ArgumentParser(prog="tool")
    sub = root.add_subparsers()
    b = sub.add_parser("b", help="the b command")
    sub.add_parser("a", help="the a command")
    b.add_subparsers().add_parser("c", help="c under b")
    walked = [(p.prog, s) for p, s in walk_parsers(root)]
    assert walked == [
        ("tool", None),
        ("tool b", "the b command"),
        ("tool b c", "c under b"),
        ("tool a", "the a command"),
    ]


def test_width_does_not_follow_the_terminal(monkeypatch):
    parser = build_parser()
    monkeypatch.setenv("COLUMNS", "40")
    narrow = render_reference(parser)
    monkeypatch.setenv("COLUMNS", "300")
    assert render_reference(parser) == narrow
    assert max(len(line) for line in fixed_width_help(parser).splitlines()) <= 100


def test_percent_signs_are_expanded():
    assert "95 % interval" in render_reference() and "%%" not in render_reference()


def test_main_prints_the_reference(capsys):
    assert main([]) == 0
    assert capsys.readouterr().out == render_reference()
