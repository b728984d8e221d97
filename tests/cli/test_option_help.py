"""Every option of every command has help that states its default (or says it is required), its placeholder in
the one style (upper-case words: FILE, DIR, N, METRES...), and every argument that names files says whether it
is read or written (so that no output may replace an input)."""

from __future__ import annotations

import argparse
import re

import pytest

from freespace.cli import build_parser
from freespace.cli.options import PATH_ROLES
from freespace.cli.reference import walk_parsers

#: A placeholder: upper-case words of letters and digits joined by underscores (FILE, RUN_DIR, PRESET_OR_FILE),
#: or N for a count; no other single letter (S was a seed, seconds and a slope; M metres and a mean).
METAVAR = re.compile(r"N|[A-Z][A-Z0-9]+(_[A-Z0-9]+)*")
#: The placeholder of options that several commands share: the same word everywhere.
SAME_EVERYWHERE = {"--seed": "SEED", "--workers": "N", "--threads": "N", "--device": "DEVICE", "--config": "FILE"}
#: Placeholders of arguments that name files or folders.
PATH_METAVARS = frozenset({"FILE", "DIR", "PATH", "RUN_DIR", "INPUT", "IMAGE", "PRESET_OR_FILE"})
#: Actions that take no value: nothing to default but off.
FLAGS = (argparse._StoreTrueAction, argparse._StoreFalseAction, argparse._StoreConstAction, argparse._CountAction)
SKIPPED = (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction)


def _help_text(parser: argparse.ArgumentParser, action: argparse.Action) -> str:
    """The help as printed (``%(default)s`` and the like filled in), on one line."""
    return " ".join(parser._get_formatter()._expand_help(action).split())


def _words(text: str) -> set[str]:
    return {w.rstrip(".") for w in re.findall(r"[^\s,;:()\[\]]+", text)}


def _is_number(word: str, value: float) -> bool:
    try:
        return float(word.replace("_", "")) == value
    except ValueError:
        return False


def _default_stated(text: str, default: object) -> bool:
    """Whether ``text`` names the value ``default``: each item of a list, or the items joined by x (320x180); a
    number in any spelling (0.0001, 1e-4)."""
    words = _words(text)
    items = list(default) if isinstance(default, list | tuple) else [default]
    if len(items) > 1 and "x".join(map(str, items)) in words:
        return True
    for item in items:
        if isinstance(item, int | float) and not isinstance(item, bool):
            if not any(_is_number(w, item) for w in words):
                return False
        elif str(item) not in words:
            return False
    return True


def problems(parser: argparse.ArgumentParser) -> list[str]:
    """What is wrong with the arguments of every command of ``parser`` (an empty list: nothing)."""
    found: list[str] = []
    for sub, _ in walk_parsers(parser):
        for action in sub._actions:
            where = f"{sub.prog} {'/'.join(action.option_strings) or action.dest}"
            if isinstance(action, argparse._SubParsersAction):
                found += [f"{sub.prog} {c.dest}: no help" for c in action._choices_actions if not c.help]
            if isinstance(action, SKIPPED):
                continue
            if not action.help or action.help == argparse.SUPPRESS:
                found.append(f"{where}: no help")
                continue
            text = _help_text(sub, action)
            takes_value = not isinstance(action, FLAGS) and action.nargs != 0
            metavars = action.metavar if isinstance(action.metavar, tuple) else (action.metavar,)
            if takes_value and not isinstance(action, argparse.BooleanOptionalAction):
                if action.metavar is None and action.choices is None:
                    found.append(f"{where}: no metavar (argparse would show {action.dest.upper()!r})")
                for m in metavars:
                    if m is not None and not METAVAR.fullmatch(m):
                        found.append(f"{where}: metavar {m!r} is not upper-case words (FILE, DIR, N, ...)")
                same = {SAME_EVERYWHERE[o] for o in action.option_strings if o in SAME_EVERYWHERE}
                if same and action.metavar not in same:
                    found.append(f"{where}: metavar {action.metavar!r}, where every command says {same.pop()!r}")
            if not action.option_strings:  # a positional: no default, but it names files
                if getattr(action, "path_role", None) not in PATH_ROLES:
                    found.append(f"{where}: a positional without path_roles (input or output?)")
                continue
            if any(m in PATH_METAVARS for m in metavars) and getattr(action, "path_role", None) not in PATH_ROLES:
                found.append(f"{where}: names a file or folder but has no path_roles (input or output?)")
            if action.required:
                if "required" not in text.lower():
                    found.append(f"{where}: required, and its help does not say so")
            elif isinstance(action, argparse.BooleanOptionalAction) or takes_value:
                if "default" not in text.lower():
                    found.append(f"{where}: the help states no default: {text!r}")
                elif action.default not in (None, argparse.SUPPRESS) and not _default_stated(text, action.default):
                    found.append(f"{where}: the default {action.default!r} is not in the help: {text!r}")
    return found


def test_every_option_has_help_a_default_and_a_placeholder_in_style():
    found = problems(build_parser())
    assert not found, f"{len(found)} arguments to fix:\n" + "\n".join(found)


def _toy() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="toy")
    p.add_argument("--ok", type=int, default=3, metavar="N", help="three of them (default 3)")
    p.add_argument("--flag", action="store_true", help="a switch")
    return p


@pytest.mark.parametrize(
    ("add", "needle"),
    [
        (lambda p: p.add_argument("--seed", type=int, default=0), "no help"),
        (lambda p: p.add_argument("--seed", type=int, default=0, metavar="SEED", help="the seed"), "no default"),
        (lambda p: p.add_argument("--seed", type=int, default=7, metavar="SEED", help="the seed (default 0)"), "7"),
        (lambda p: p.add_argument("--lr", type=float, help="rate (default: the config's)"), "no metavar"),
        (lambda p: p.add_argument("--size", metavar="WxH", help="size (default: the image's)"), "upper-case"),
        (lambda p: p.add_argument("--step", type=float, metavar="M", help="metres (default: 1)"), "upper-case"),
        (lambda p: p.add_argument("--seed", type=int, metavar="NUMBER", help="the seed (default: random)"), "SEED"),
        (lambda p: p.add_argument("--out", required=True, metavar="N", help="where"), "does not say so"),
        (lambda p: p.add_argument("--data", metavar="DIR", help="a folder (default: none)"), "path_roles"),
        (lambda p: p.add_argument("files", nargs="+", metavar="FILE", help="files"), "positional"),
    ],
)
def test_the_walker_finds_each_kind_of_mistake(add, needle):
    parser = _toy()
    assert problems(parser) == []
    add(parser)
    (found,) = problems(parser)
    assert needle in found
