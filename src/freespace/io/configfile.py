"""Settings files: one reader for every ``--config`` (training recipes, simulator settings), TOML or JSON.

A file is checked as a whole before any field is read (:func:`freespace.core.validate.check_tree`): nesting at
most :data:`~freespace.core.validate.MAX_NESTING` deep, no NaN or infinity (JSON's ``NaN`` literals, TOML's
``nan`` / ``inf``), integers within 64 bits. The fields' own ranges are the configs' to check.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Any

from freespace.core import validate
from freespace.core.errors import FreespaceInputError
from freespace.io.jsonfile import parse_settings

#: Largest settings file read (a recipe is a few kilobytes).
MAX_CONFIG_BYTES = 1 << 20


def read_config_file(path: str | os.PathLike[str], what: str = "config") -> dict[str, Any]:
    """The table of a ``.toml`` or ``.json`` settings file.

    Args:
        path: the file; its suffix picks the format.
        what: what the file is, for the errors ("training config", "simulator config").

    Raises:
        FreespaceInputError: naming the file and saying it is ``what``: another suffix, missing or unreadable,
            larger than :data:`MAX_CONFIG_BYTES`, not UTF-8, not valid TOML / JSON, nested too deep, a NaN, an
            infinity or an integer beyond 64 bits anywhere in it, or not a table.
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
    if p.suffix.lower() == ".json":
        data = parse_settings(text, p, what=what)
    else:
        try:
            data = tomllib.loads(text)
            validate.check_tree(data)
        except FreespaceInputError as exc:
            raise FreespaceInputError(exc.reason, p) from None
        except RecursionError:
            raise FreespaceInputError(
                f"not valid TOML: nested deeper than {validate.MAX_NESTING} levels (MAX_NESTING)", p
            ) from None
        except (tomllib.TOMLDecodeError, ValueError) as exc:  # ValueError: an integer of over 4300 digits
            raise FreespaceInputError(f"not valid TOML: {str(exc)[:200]}", p) from None
    if not isinstance(data, dict):
        raise FreespaceInputError(f"a {what} must hold a table of settings, got {type(data).__name__}", p)
    return data
