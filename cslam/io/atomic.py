"""Files written whole or not at all: a temporary file beside the target, renamed onto it.

A crash or a kill while writing (a checkpoint of a long run, a row of a sweep)
then leaves the previous file intact, never half of one. The temporary file
is flushed to disk before the rename and removed if writing fails.
"""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Iterator


@contextmanager
def atomic_file(path: str | Path, mode: str = "w") -> Iterator[IO]:
    """Open a temporary file beside `path`; on leaving the block without an error
    it replaces `path`, on an error it is removed.

    Args:
        path: the file to write.
        mode: "w" (text, UTF-8) or "wb".
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o644)  # mkstemp makes 0600; an output is an ordinary, shareable file
        with os.fdopen(fd, mode, **({} if "b" in mode else {"encoding": "utf-8"})) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def atomic_write(path: str | Path, payload: bytes) -> None:
    """Write `payload` to `path` whole or not at all (`atomic_file`)."""
    with atomic_file(path, "wb") as f:
        f.write(payload)
