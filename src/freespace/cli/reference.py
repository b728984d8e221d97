"""The command-line reference, ``docs/cli.md``, written from the argument parsers themselves.

``python -m freespace.cli.reference > docs/cli.md`` remakes it; ``tests/cli/test_reference.py`` fails when the
file and the parsers disagree. The output does not depend on the terminal: every help text is wrapped at
:data:`WIDTH` columns, whatever ``COLUMNS`` says.
"""

from __future__ import annotations

import argparse
import functools
import sys
from collections.abc import Iterator, Sequence

#: Columns every help text is wrapped at (argparse would otherwise ask the terminal).
WIDTH = 100

#: The command that remakes the reference; the test's failure message names it.
REGENERATE = "python -m freespace.cli.reference > docs/cli.md"


def walk_parsers(
    parser: argparse.ArgumentParser, summary: str | None = None
) -> Iterator[tuple[argparse.ArgumentParser, str | None]]:
    """Every parser of the tree, depth first in the order the commands were registered.

    Args:
        parser: the root (``freespace.cli.build_parser()``) or any sub-parser.
        summary: the one-line help the parent gave this parser (None for the root).

    Yields:
        ``(parser, summary)`` pairs, the parser itself first, then its sub-commands'.
    """
    yield parser, summary
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {choice.dest: choice.help for choice in action._choices_actions}
            for name, child in action.choices.items():
                yield from walk_parsers(child, helps.get(name))


def fixed_width_help(parser: argparse.ArgumentParser, width: int = WIDTH) -> str:
    """``parser.format_help()`` wrapped at ``width`` columns, without colour, whatever the terminal."""
    original = parser.formatter_class
    parser.formatter_class = functools.partial(original, width=width)  # type: ignore[assignment]
    colour = getattr(parser, "color", None)
    if colour is not None:  # argparse of Python 3.14 colours help on a terminal
        parser.color = False  # type: ignore[attr-defined]
    try:
        return parser.format_help()
    finally:
        parser.formatter_class = original
        if colour is not None:
            parser.color = colour  # type: ignore[attr-defined]


def _anchor(prog: str) -> str:
    """The anchor GitHub gives the heading ``## `prog` ``: lower case, spaces to hyphens."""
    return prog.lower().replace(" ", "-")


def render_reference(parser: argparse.ArgumentParser | None = None) -> str:
    """The Markdown text of ``docs/cli.md``: an index of the commands, then each one's full help.

    Args:
        parser: the parser tree to describe; ``freespace.cli.build_parser()`` when None.

    Returns:
        The reference, ending in one newline; the same text on every machine and terminal.
    """
    if parser is None:
        from freespace.cli import build_parser

        parser = build_parser()
    entries = list(walk_parsers(parser))
    lines = [
        "# Command-line reference",
        "",
        f"Written from the argument parsers by `{REGENERATE}`: do not edit it by hand",
        "(`tests/cli/test_reference.py` fails when it is out of date). Every command exits with 0 when done, 2 on",
        "a user mistake (printed as one line `freespace: error: ...`), 130 after Ctrl-C, 143 after SIGTERM and",
        "141, quietly, when the reader of its output goes away (`freespace ... --json | head`). No command writes",
        "over one of its inputs (a file given, or one of a data set folder given): it refuses, naming the file.",
        "`python -m freespace` is the same command line as `freespace`.",
        "",
    ]
    for sub, summary in entries[1:]:
        depth = sub.prog.count(" ") - 1
        text = f": {summary.replace('%%', '%')}" if summary else ""
        lines.append(f"{'  ' * depth}- [`{sub.prog}`](#{_anchor(sub.prog)}){text}")
    for sub, summary in entries:
        lines += ["", f"## `{sub.prog}`", ""]
        if summary:
            text = summary.replace("%%", "%")  # the help strings are %-formats
            lines += [text[0].upper() + text[1:] + ".", ""]
        lines += ["```text", fixed_width_help(sub).rstrip("\n"), "```"]
    return "\n".join(line.rstrip() for line in lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """Print the reference on stdout (``python -m freespace.cli.reference > docs/cli.md``); returns 0."""
    argparse.ArgumentParser(
        prog="python -m freespace.cli.reference",
        description="Print the command-line reference (Markdown) made from freespace's parsers.",
    ).parse_args(argv)
    sys.stdout.write(render_reference())
    return 0


if __name__ == "__main__":
    sys.exit(main())
