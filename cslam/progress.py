"""Progress bars that suit both a terminal and a log file.

On a terminal tqdm redraws one line in place. Redirected to a file (CI, a
`nohup` job, a sweep's log) the same bar would append a carriage-return frame
twice a second, a megabyte an hour of one unreadable line; there it prints a
plain line every `LOG_INTERVAL_S` instead, so the log reads as a time series.
"""

from __future__ import annotations

import sys
from typing import Any, Iterable, TextIO

LOG_INTERVAL_S = 30.0  # seconds between lines when the stream is not a terminal


class _LineStream:
    """A text stream that turns tqdm's in-place redraws into whole lines."""

    def __init__(self, stream: TextIO):
        self._stream = stream

    def write(self, s: str) -> int:
        s = s.replace("\r", "").strip()
        if s:
            self._stream.write(s + "\n")
        return len(s)

    def flush(self) -> None:
        self._stream.flush()


def is_terminal(stream: TextIO) -> bool:
    """True when `stream` is an interactive terminal."""
    isatty = getattr(stream, "isatty", None)
    try:
        return bool(isatty and isatty())
    except ValueError:  # a closed stream
        return False


def progress_bar(iterable: Iterable | None = None, *, total: int | None = None, desc: str = "",
                 unit: str = "it", enabled: bool = True, stream: TextIO | None = None,
                 mininterval_s: float = 0.5, initial: int = 0) -> Any:
    """A tqdm bar on `stream` (default stderr): in place on a terminal, a line per LOG_INTERVAL_S otherwise.

    Args:
        iterable: wrapped like `tqdm(iterable)`; None for a bar updated by hand.
        total: number of steps (taken from `iterable` when it has a length).
        desc, unit: tqdm's label and unit.
        enabled: False gives a bar that prints nothing.
        stream: where to write; default sys.stderr.
        mininterval_s: redraw interval on a terminal.
        initial: steps already done (a resumed run: the bar starts there).
    Returns:
        The tqdm object (use `.update`, `.set_postfix`, `.close` or iterate it).
    """
    from tqdm import tqdm

    out = sys.stderr if stream is None else stream
    if is_terminal(out):
        return tqdm(iterable, total=total, desc=desc, unit=unit, disable=not enabled, leave=False,
                    dynamic_ncols=True, mininterval=mininterval_s, file=out, initial=initial)
    return tqdm(iterable, total=total, desc=desc, unit=unit, disable=not enabled, leave=True, initial=initial,
                ncols=100, ascii=True, mininterval=LOG_INTERVAL_S, maxinterval=LOG_INTERVAL_S,
                file=_LineStream(out))
