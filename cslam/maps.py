"""The occupancy map that crosses between SLAM, merging, metrics and files.

Conventions (the same in `sim` ground-truth rasters):
- `log_odds[iy, ix]`: row index is y, column index is x, so `log_odds[0, 0]` is
  the cell at the lower-left corner. map_server PGM files store the top row first;
  `cslam.io.mapserver` flips on read and write.
- `origin_xy` is the world position of the lower-left corner of cell [0, 0];
  the centre of cell [iy, ix] is `origin + (ix + 0.5, iy + 0.5) * resolution_m`.
- `log_odds == 0` means unknown (never observed, or evidence that cancelled out);
  positive is occupied, negative free.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# map_server's defaults (ROS map_server / nav2_map_server).
OCCUPIED_THRESH = 0.65
FREE_THRESH = 0.196


def nonzero_cells(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(iy, ix) of the True cells of a 2-D mask: the arrays of `np.nonzero(mask)`,
    in the same row-major order, from the flat indices. numpy's 2-D nonzero took
    0.66 ms on a 400 x 400 map mask against 0.06 ms this way (a merge calls it
    about nine times per pair)."""
    if mask.ndim != 2 or mask.shape[1] == 0:
        return np.nonzero(mask)
    return np.divmod(np.flatnonzero(mask), mask.shape[1])


@dataclass
class OccupancyMap:
    """A 2-D occupancy grid in log-odds.

    Attributes:
        log_odds: float32 [ny, nx]; 0 = unknown.
        resolution_m: cell size in metres.
        origin_xy: world (x, y) of the lower-left corner of cell [0, 0].
    """

    log_odds: np.ndarray
    resolution_m: float
    origin_xy: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        self.log_odds = np.asarray(self.log_odds, dtype=np.float32)
        if self.log_odds.ndim != 2:
            raise ValueError("OccupancyMap.log_odds must be 2-D")
        if not (np.isfinite(self.resolution_m) and self.resolution_m > 0):
            raise ValueError(f"OccupancyMap.resolution_m must be > 0, got {self.resolution_m}")
        self.origin_xy = (float(self.origin_xy[0]), float(self.origin_xy[1]))

    @property
    def shape(self) -> tuple[int, int]:
        return self.log_odds.shape  # type: ignore[return-value]

    def probability(self) -> np.ndarray:
        """Occupancy probability per cell (0.5 where unknown)."""
        return 1.0 / (1.0 + np.exp(-self.log_odds.astype(np.float64)))

    def known(self) -> np.ndarray:
        return self.log_odds != 0

    def occupied(self, thresh: float = OCCUPIED_THRESH) -> np.ndarray:
        return self.probability() > thresh

    def free(self, thresh: float = FREE_THRESH) -> np.ndarray:
        return self.known() & (self.probability() < thresh)

    def trinary(self) -> np.ndarray:
        """int8 cells as a ROS OccupancyGrid: -1 unknown, 0 free, 100 occupied."""
        out = np.full(self.shape, -1, dtype=np.int8)
        out[self.free()] = 0
        out[self.occupied()] = 100
        return out

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        """Integer (ix, iy) of world points `xy` [..., 2] (may lie outside the grid)."""
        xy = np.asarray(xy, dtype=np.float64)
        return np.floor((xy - np.asarray(self.origin_xy)) / self.resolution_m).astype(np.int64)

    def centres_of(self, ixy: np.ndarray) -> np.ndarray:
        """World (x, y) of the centres of cells `ixy` [..., 2] given as (ix, iy)."""
        return (np.asarray(ixy, dtype=np.float64) + 0.5) * self.resolution_m + np.asarray(self.origin_xy)

    def mask_centres(self, mask: np.ndarray) -> np.ndarray:
        """World (x, y) of the centres of the True cells of `mask` (this map's
        shape), [K, 2], in `np.nonzero` order."""
        iy, ix = nonzero_cells(mask)
        return self.centres_of(np.stack([ix, iy], axis=1))

    def known_centroid(self) -> np.ndarray:
        """World (x, y) of the mean of the known cells' centres (where merge errors are measured); NaN if none."""
        return self.mask_centres(self.known()).mean(axis=0)

    def occupied_points(self, thresh: float = OCCUPIED_THRESH) -> np.ndarray:
        """World (x, y) of the centres of all occupied cells, shape [K, 2]."""
        return self.mask_centres(self.occupied(thresh))
