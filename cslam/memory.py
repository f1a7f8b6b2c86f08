"""Resident memory of this process and its worker processes (Linux /proc), in MB.

Used by long runs to show that memory stays flat: the runner samples it at
every map exchange. Where /proc is absent the figures are NaN, never invented.
"""

from __future__ import annotations

import os
from typing import Iterable

_PAGE_MB = os.sysconf("SC_PAGE_SIZE") / 1e6 if hasattr(os, "sysconf") else 4096 / 1e6


def rss_mb(pid: int | None = None) -> float:
    """Current resident set size of `pid` (default: this process), MB; NaN if unknown."""
    path = f"/proc/{pid or os.getpid()}/statm"
    try:
        with open(path) as f:
            return int(f.read().split()[1]) * _PAGE_MB
    except (OSError, ValueError, IndexError):
        return float("nan")


def total_rss_mb(pids: Iterable[int]) -> float:
    """This process plus the given worker processes (dead ones count 0)."""
    total = rss_mb()
    for pid in pids:
        r = rss_mb(pid)
        if r == r:  # not NaN: the process still exists
            total += r
    return total
