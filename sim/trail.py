"""The recent driven positions of one robot, for drawing its trail.

A flat float64 buffer of twice the kept length: appending is O(1), and when it
is full the newest `max_points` rows move to the front (amortised O(1) per
point). A list of small arrays cost ~120 B a point and dropped its head by
O(n) deletion every step once full; this costs 16-32 B a point, bounded.
"""

from __future__ import annotations

import numpy as np


class Trail:
    """Up to `max_points` most recent (x, y) positions.

    Args:
        max_points: how many of the newest points are kept.

    Raises:
        ValueError: max_points below 1.
    """

    def __init__(self, max_points: int = 20000) -> None:
        if max_points < 1:
            raise ValueError(f"Trail: max_points must be >= 1, got {max_points}")
        self.max_points = int(max_points)
        self._xy = np.empty((2 * self.max_points, 2))
        self._n = 0

    def __len__(self) -> int:
        return min(self._n, self.max_points)

    def append(self, xy) -> None:
        """Add one position (copied)."""
        if self._n == self._xy.shape[0]:
            keep = self.max_points
            self._xy[:keep] = self._xy[self._n - keep:self._n]
            self._n = keep
        self._xy[self._n] = np.asarray(xy, dtype=np.float64)[:2]
        self._n += 1

    def points(self) -> np.ndarray:
        """(len, 2) copy of the kept positions, oldest first."""
        return self._xy[max(0, self._n - self.max_points):self._n].copy()
