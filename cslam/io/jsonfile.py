"""Reading a JSON file the project's way: bad content is an InputError naming the file."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from cslam.errors import InputError


def read_json(path: str | Path) -> Any:
    """The decoded content of a JSON file.

    Raises:
        InputError: `path: not valid JSON (...)` for bad JSON or bytes that are not UTF-8.
        OSError: the file cannot be read (callers word their own message).
    """
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not valid JSON ({exc})") from None
