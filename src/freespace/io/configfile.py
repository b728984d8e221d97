"""Settings files: one reader for every ``--config`` (training recipes, simulator settings), TOML or JSON."""

from __future__ import annotations

import json
import os
import tomllib
from pathlib import Path
from typing import Any

from freespace.core.errors import FreespaceInputError

#: Largest settings file read (a recipe is a few kilobytes).
MAX_CONFIG_BYTES = 1 << 20


def read_config_file(path: str | os.PathLike[str], what: str = "config") -> dict[str, Any]:
    """The table of a ``.toml`` or ``.json`` settings file.

    Args:
        path: the file; its suffix picks the format.
        what: what the file is, for the errors ("training config", "simulator config").

    Raises:
        FreespaceInputError: naming the file and saying it is ``what``: another suffix, missing or unreadable,
            larger than :data:`MAX_CONFIG_BYTES`, not UTF-8, not valid TOML / JSON, or not a table.
    """
    p = Path(path)
    if p.suffix.lower() not in (".toml", ".json"):
        raise FreespaceInputError(f"a {what} is a .toml or .json file", p)
    try:
        if p.is_file() and p.stat().st_size > MAX_CONFIG_BYTES:
            raise FreespaceInputError(f"a {what} of {p.stat().st_size} bytes is larger than {MAX_CONFIG_BYTES}", p)
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FreespaceInputError(f"no such {what} file", p) from None
    except OSError as exc:
        raise FreespaceInputError(f"cannot read the {what} ({exc.strerror or exc})", p) from exc
    except UnicodeDecodeError as exc:
        raise FreespaceInputError(f"the {what} is not UTF-8 text ({exc})", p) from exc
    try:
        data = tomllib.loads(text) if p.suffix.lower() == ".toml" else json.loads(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise FreespaceInputError(f"not valid {p.suffix[1:].upper()}: {exc}", p) from exc
    if not isinstance(data, dict):
        raise FreespaceInputError(f"a {what} must hold a table of settings, got {type(data).__name__}", p)
    return data
