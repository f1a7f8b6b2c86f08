"""Memory of long runs: resident memory of processes, and compact per-reading rows.

`rss_mb` / `total_rss_mb` read the resident memory of this process and its
worker processes (Linux /proc), in MB: the runner samples it at every map
exchange to show that memory stays flat. `anon_rss_mb` is its anonymous part
(heap, arrays): resident file pages (shared libraries, mapped code) come and go
with the kernel's page reclaim and with code first run late, so RSS moves by
tens of MB between identical runs, while a leak shows in the anonymous part.
Where /proc is absent the figures are NaN, never invented.

`RowBuffer` keeps what legitimately grows with the readings (a time, a pose per
reading) as float64 rows in fixed-size blocks, 8 bytes a number, instead of a
list of small arrays (about 150 bytes of Python objects per row).
"""

from __future__ import annotations

import os
from typing import Iterable

import numpy as np

_PAGE_MB = os.sysconf("SC_PAGE_SIZE") / 1e6 if hasattr(os, "sysconf") else 4096 / 1e6


def rss_mb(pid: int | None = None) -> float:
    """Current resident set size of `pid` (default: this process), MB; NaN if unknown."""
    path = f"/proc/{pid or os.getpid()}/statm"
    try:
        with open(path) as f:
            return int(f.read().split()[1]) * _PAGE_MB
    except (OSError, ValueError, IndexError):
        return float("nan")


def anon_rss_mb(pid: int | None = None) -> float:
    """Resident anonymous memory (RssAnon) of `pid` (default: this process), MB; NaN if unknown."""
    path = f"/proc/{pid or os.getpid()}/status"
    try:
        with open(path) as f:
            for line in f:
                if line.startswith("RssAnon:"):
                    return int(line.split()[1]) * 1024 / 1e6
    except (OSError, ValueError, IndexError):
        pass
    return float("nan")


def total_rss_mb(pids: Iterable[int], measure=rss_mb) -> float:
    """This process plus the given worker processes (dead ones count 0).

    Args:
        pids: the worker processes.
        measure: `rss_mb` (default) or `anon_rss_mb`.
    """
    total = measure()
    for pid in pids:
        r = measure(pid)
        if r == r:  # not NaN: the process still exists
            total += r
    return total


class RowBuffer:
    """Rows of `width` numbers appended one at a time, O(1) each.

    Rows go into fixed-size blocks that are never moved or freed while the
    buffer lives: memory grows by exactly one block every `block_rows` rows.
    (A doubling array would copy everything at each doubling and leave the
    freed old copy in the allocator's heap: in the long run each doubling
    showed as a step of about three times the buffer's growth in RSS.)

    Args:
        width: numbers per row (0: a 1-D buffer of scalars).
        block_rows: rows per block.
        dtype: the numbers' type.

    Raises:
        ValueError: a negative width or block_rows below 1.
    """

    def __init__(self, width: int = 0, block_rows: int = 4096, dtype=np.float64) -> None:
        if width < 0 or block_rows < 1:
            raise ValueError(f"RowBuffer: width must be >= 0 and block_rows >= 1, got {width}, {block_rows}")
        self._shape = (width,) if width else ()
        self._dtype = np.dtype(dtype)
        self._block_rows = int(block_rows)
        self._blocks: list[np.ndarray] = []
        self._n = 0

    def __len__(self) -> int:
        return self._n

    def append(self, row) -> None:
        """Append one row (a scalar when width is 0)."""
        k, i = divmod(self._n, self._block_rows)
        if k == len(self._blocks):
            self._blocks.append(np.empty((self._block_rows, *self._shape), dtype=self._dtype))
        self._blocks[k][i] = row
        self._n += 1

    def array(self) -> np.ndarray:
        """A copy of the rows, (n,) or (n, width)."""
        if not self._blocks:
            return np.empty((0, *self._shape), dtype=self._dtype)
        k, i = divmod(self._n, self._block_rows)
        parts = self._blocks[:k] + ([self._blocks[k][:i]] if i else [])
        return np.concatenate(parts, axis=0) if parts else np.empty((0, *self._shape), dtype=self._dtype)

    @property
    def nbytes(self) -> int:
        """Bytes allocated (whole blocks, not only the rows in use)."""
        return sum(int(b.nbytes) for b in self._blocks)
