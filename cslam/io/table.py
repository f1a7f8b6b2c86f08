"""Whitespace-separated numeric text tables (TUM trajectories, relation files).

One reader for the shared rules: `#` comments and blank lines skipped, a fixed
number of fields per line, plain ASCII decimal numbers only (Python's float
also takes `1_0` and Unicode digits, which strtod-based tools such as evo would
misread), finite values. Errors name `file:line`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cslam.errors import InputError


def read_rows(path: str | Path, n_fields: int, layout: str, what: str = "line") -> list[tuple[int, list[float]]]:
    """(line number, values) for every data line of a numeric table.

    Args:
        path: the text file.
        n_fields: fields each data line must have.
        layout: the fields' names for messages, e.g. "t x y z qx qy qz qw".
        what: what a line is, for messages ("TUM line", "relation").

    Raises:
        InputError: unreadable file, wrong field count, non-number, non-finite value.
    """
    path = Path(path)
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {exc.strerror or exc}") from None
    rows: list[tuple[int, list[float]]] = []
    for lineno, line in enumerate(lines, start=1):
        tok = line.split()
        if not tok or tok[0].startswith("#"):
            continue
        if len(tok) != n_fields:
            raise InputError(f"{path}:{lineno}: {what} expects {n_fields} fields ({layout}), got {len(tok)}")
        row = []
        for k, x in enumerate(tok):
            try:
                if not x.isascii() or "_" in x:
                    raise ValueError(x)
                row.append(float(x))
            except ValueError:
                raise InputError(f"{path}:{lineno}: field {k + 1} ({x[:20]!r}) is not a number") from None
        if not all(np.isfinite(row)):
            raise InputError(f"{path}:{lineno}: non-finite value")
        rows.append((lineno, row))
    return rows
