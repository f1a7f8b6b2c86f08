"""Obstacles one map saw and the other saw through: the look-alike-room check.

The acceptance index counts agreeing and disagreeing cells over the whole
overlap, so it cannot see *where* the disagreement is. Under a true alignment
two maps disagree in scattered cells next to walls (a wall a cell off, a
doubled wall, sensor noise). Laid onto a look-alike place instead (two rooms
built to one plan, with other furniture), they agree on the copied walls
and disagree in whole objects: B's cupboard stands where A's robot drove and
saw free floor, far from any wall of A. Two such rooms score an index of
0.98, as high as a true merge, and the index cannot tell them apart.

This check measures that: B's occupied cells moved into A that land in A's
free space farther than `FAR_M` from every occupied cell of A (and `EDGE_M`
from A's unknown cells), grouped into clusters, and the same from A into B.
Two cluster sizes are measured, in metres of obstacle surface (cells times the
resolution):
- joined: 8-connected with cells up to two apart joining (an outline seen with
  gaps is one obstacle); a merge with a joined cluster of `MAX_CONTRADICTED_M`
  or more is refused;
- solid: 8-connected cells only; a merge with a solid cluster of
  `MAX_SOLID_M` or more is refused. A robot or person passing in front of the
  laser leaves a dotted trail, one return every processed scan, which the join
  counts as one long obstacle; an object's outline is solid. At the true
  alignments measured, trails were the largest contradictions, so the solid
  limit can be lower.

Thresholds (fixed on measured maps, see BENCHMARKS.md "The `office` twin rooms"
and "Solid obstacles"): joined, true merges of RBPF maps from simulation reach 0.85 m (a
dotted streak: another robot seen driving by), of the synthetic and
world-raster sets 0.15 m, of the two halves of the real fr079 log 0.55-0.6 m;
the office twin-room aliases of `cslam run` reach 3.3-4.45 m, and 46 of 63
look-alike aliases of the benchmark's twin set (seeds 0-2) 1.5 m or more.
Solid, true merges reach 0.25 m in simulation (the benchmark's accepted merges
and the truth of every overlapping pair at seed 0, 36 robot pairs of `cslam
run`) and 0.6 m on the fr079 halves (people standing, or the building changed
between the halves), so `MAX_SOLID_M` is 1.0 m; 12 of the 22 twin-set aliases
the joined limit lets through (seeds 0-4) are solid at 1.0 m or more.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cslam.maps import OccupancyMap
from cslam.merge import render
from cslam.merge import transform as tf

FAR_M = 0.3
# a map's free cells next to its unknown ones are not trusted: there, rays that
# grazed a long corridor's wall carve free space past the wall they missed
# (fr079's two halves: 1.45 m of contradicted wall at the true alignment, 0.55 m
# without those cells)
EDGE_M = 0.15
MAX_CONTRADICTED_M = 1.5
MAX_SOLID_M = 1.0
_JOIN = np.ones((3, 3), np.uint8)  # cells two apart (one unseen between) are one obstacle


class _Side:
    """One map's occupied points and where it saw clearly through: free cells
    more than `far_m` from its walls and `edge_m` from its unknown cells."""

    def __init__(self, grid: OccupancyMap, far_m: float, edge_m: float, masks: render.Masks | None = None) -> None:
        occ, free = render.masks(grid) if masks is None else masks
        res = grid.resolution_m
        self.grid = grid
        # distance (m) from each cell to the nearest occupied / unknown cell
        to_wall = cv2.distanceTransform((~occ).astype(np.uint8), cv2.DIST_L2, 5) * res
        to_unknown = cv2.distanceTransform((grid.log_odds != 0).astype(np.uint8), cv2.DIST_L2, 5) * res
        self.clear = free & (to_wall > far_m) & (to_unknown > edge_m)
        self.occ_pts = render.points_of(occ, grid)


@dataclass(frozen=True)
class Contradicted:
    """The largest obstacle of either map in the other's clear free space (m of surface)."""

    joined_m: float  # cells up to two apart join (an outline seen with gaps)
    solid_m: float  # 8-connected cells only (a dotted trail splits into its dots)

    def refused_size_m(self) -> float | None:
        """The size that reaches its limit (joined first: `MAX_CONTRADICTED_M`, then
        solid: `MAX_SOLID_M`), or None when neither does."""
        if self.joined_m >= MAX_CONTRADICTED_M:
            return self.joined_m
        if self.solid_m >= MAX_SOLID_M:
            return self.solid_m
        return None

    def refuses(self) -> bool:
        """True when either size reaches its limit."""
        return self.refused_size_m() is not None


class ContradictionCheck:
    """Prepares both maps on first use (most pairs are refused before it is
    needed); `measure(t)` scores one transform (B -> A)."""

    def __init__(self, grid_a: OccupancyMap, grid_b: OccupancyMap, far_m: float = FAR_M, edge_m: float = EDGE_M, *,
                 masks: tuple[render.Masks, render.Masks] | None = None) -> None:
        """Args:
            masks: both maps' `render.masks`, when the caller has them already.
        """
        if abs(grid_a.resolution_m - grid_b.resolution_m) > 1e-9 * grid_a.resolution_m:
            raise ValueError("ContradictionCheck: maps must share one resolution (resample first)")
        self._grids = (grid_a, grid_b)
        self._masks = masks if masks is not None else (None, None)
        self._sides: tuple[_Side, _Side] | None = None
        self._far_m, self._edge_m = float(far_m), float(edge_m)

    def measure(self, t: np.ndarray) -> Contradicted:
        """The largest obstacle of either map lying in the other's clear free
        space (farther than `far_m` from its walls and `edge_m` from its unknown
        cells), under `t`, joined and solid."""
        if self._sides is None:
            self._sides = (_Side(self._grids[0], self._far_m, self._edge_m, self._masks[0]),
                           _Side(self._grids[1], self._far_m, self._edge_m, self._masks[1]))
        a, b = self._sides
        t = np.asarray(t, dtype=np.float64)
        (j1, s1), (j2, s2) = self._one_way(b, a, t), self._one_way(a, b, tf.invert(t))
        return Contradicted(max(j1, j2), max(s1, s2))

    def _one_way(self, src: _Side, dst: _Side, t: np.ndarray) -> tuple[float, float]:
        """Largest cluster (joined, solid) of `src`'s walls moved by `t` into `dst`'s far free space."""
        if src.occ_pts.shape[0] == 0:
            return 0.0, 0.0
        ix, iy = dst.grid.cell_of(tf.apply(t, src.occ_pts)).T
        ny, nx = dst.clear.shape
        inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        ix, iy = ix[inside], iy[inside]
        seen_through = dst.clear[iy, ix]
        if not seen_through.any():
            return 0.0, 0.0
        ix, iy = ix[seen_through], iy[seen_through]
        # cluster in a window around the hits only: the map can be large
        x0, y0 = int(ix.min()), int(iy.min())
        mask = np.zeros((int(iy.max()) - y0 + 3, int(ix.max()) - x0 + 3), np.uint8)
        mask[iy - y0 + 1, ix - x0 + 1] = 1
        hit = mask.astype(bool)
        n, labels = cv2.connectedComponents(cv2.dilate(mask, _JOIN), connectivity=8)
        joined = np.bincount(labels[hit], minlength=n)[1:]
        n, labels = cv2.connectedComponents(mask, connectivity=8)
        solid = np.bincount(labels[hit], minlength=n)[1:]
        res = dst.grid.resolution_m
        return float(joined.max()) * res, float(solid.max()) * res
