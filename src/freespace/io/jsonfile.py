"""JSON files read with their errors named (missing, empty, too large, not UTF-8, not JSON)."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from freespace.core.errors import FreespaceInputError

#: Largest single labels JSON read (the 2018 BDD100K train file is about 1.1 GB; leave room).
MAX_JSON_BYTES = 4 << 30


def read_json(path: str | os.PathLike[str]) -> Any:
    """Read a JSON file.

    Raises:
        FreespaceInputError: naming the file: missing, empty, too large, not UTF-8, or not valid JSON.
    """
    p = Path(path)
    try:
        if not p.is_file():
            raise FreespaceInputError("no such file", p)
        size = p.stat().st_size
        if size == 0:
            raise FreespaceInputError("JSON file is empty", p)
        if size > MAX_JSON_BYTES:
            raise FreespaceInputError(f"JSON file of {size} bytes is larger than {MAX_JSON_BYTES}", p)
        with p.open("rb") as f:
            return json.load(f)
    except FreespaceInputError:
        raise
    except json.JSONDecodeError as exc:
        raise FreespaceInputError(f"not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}", p) from exc
    except UnicodeDecodeError as exc:
        raise FreespaceInputError(f"JSON is not UTF-8 text: {exc.reason}", p) from exc
    except (OSError, ValueError, RecursionError) as exc:
        raise FreespaceInputError(f"cannot read JSON ({type(exc).__name__}: {exc})", p) from exc
