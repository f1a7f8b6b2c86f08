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

A third measure looks nearer the walls, where the two above do not: wall
features (a pilaster, a post against the wall, a doorframe) that one map holds
and the other saw through. Its free cells are counted from one cell off its
walls (the acceptance index's tolerance), and a feature is a solid cluster of
`FEATURE_MIN_M` to `FEATURE_MAX_M` of surface; a merge with `MAX_FEATURES` or
more of them, and one or more per `FEATURE_AREA_M2` of overlap, is refused. A
corridor ring that is nearly the same after a half turn (`loop`: its pilasters
repeat 0.2-0.3 m apart, or on the other wall) is such an alias: its walls agree
at an index of 0.987-0.995, as high as true merges of RBPF maps, and only the
pilasters disagree. Measured (sessions 24-25, with the search's
`free_margin_cells`, the truth given as a prior; EXPERIMENTS.md, session 25) on
the exchanges of `cslam run --world loop` (2 robots, 30 particles, seeds 0-9,
ANN off and on), by overlap: under 30 m2 the true merges held 0 features in 91
of 98, 1 in 5, 2 or more in 2; the aliases 2 or more in 14 of 15. Over 30 m2
the true merges held up to 9 (bent maps misfit a few pilasters), hence the
per-area allowance. The limits were set on those runs. Held out (seeds 10-19,
and 3- and 4-robot `loop` runs: 510 placements) 2 false placements remained,
against 131 on the code before (EXPERIMENTS.md, session 25). Smaller
clusters are a wall a cell or two off; larger ones are bent walls or another
robot seen driving by.
A piece of a straight wall is no feature (`_straight_piece`, session 27): maps
that SLAM bent a little apart leave one map's long wall two cells inside the
other's free space for a stretch, and that stretch falls into pieces of a
feature's size (11 at the truth on the final maps of one thesis-grid run,
`tests/data/loop_bent`). Such a piece is one cell thick and its own wall
carries on along its line past both ends; a pilaster's face or a post ends in
a step or in nothing.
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
FEATURE_MIN_M = 0.25  # 5 cells at 5 cm: a pilaster's face seen through
FEATURE_MAX_M = 0.6
MAX_FEATURES = 2
FEATURE_AREA_M2 = 10.0  # and one or more per this much overlap (bent maps misfit a few on large overlaps)
# a straight wall piece, not a feature (`_straight_piece`): its cells within this
# many cells of its line, and at least _CONTINUES_MIN wall cells on that line
# within _CONTINUES_CELLS cells past each end
_STRAIGHT_TOL_CELLS = 1.0
_CONTINUES_CELLS = 4
_CONTINUES_MIN = 2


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
        # one cell off its walls (diagonal neighbours included): the wall features' test
        self.near_clear = free & (to_wall > 1.5 * res) & (to_unknown > edge_m)
        self.occ_pts = render.points_of(occ, grid)


@dataclass(frozen=True)
class Contradicted:
    """The largest obstacle of either map in the other's clear free space (m of surface)."""

    joined_m: float  # cells up to two apart join (an outline seen with gaps)
    solid_m: float  # 8-connected cells only (a dotted trail splits into its dots)
    features: int = 0  # wall features of either map the other saw through (both ways summed)

    def refused_size_m(self) -> float | None:
        """The size that reaches its limit (joined first: `MAX_CONTRADICTED_M`, then
        solid: `MAX_SOLID_M`), or None when neither does."""
        if self.joined_m >= MAX_CONTRADICTED_M:
            return self.joined_m
        if self.solid_m >= MAX_SOLID_M:
            return self.solid_m
        return None

    def refuses_features(self, overlap_m2: float) -> bool:
        """True when `MAX_FEATURES` or more wall features were seen through, and at
        least one per `FEATURE_AREA_M2` of the maps' overlap (`overlap_m2`)."""
        return self.features >= MAX_FEATURES and self.features * FEATURE_AREA_M2 >= overlap_m2

    def refuses(self) -> bool:
        """True when either size reaches its limit (the wall features' rule needs
        the overlap: `refuses_features`)."""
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
        # by transform: a merge asks again for the winner's while judging its rivals
        self._measured: dict[bytes, Contradicted] = {}

    def measure(self, t: np.ndarray) -> Contradicted:
        """The largest obstacle of either map lying in the other's clear free
        space (farther than `far_m` from its walls and `edge_m` from its unknown
        cells), under `t`, joined and solid."""
        if self._sides is None:
            self._sides = (_Side(self._grids[0], self._far_m, self._edge_m, self._masks[0]),
                           _Side(self._grids[1], self._far_m, self._edge_m, self._masks[1]))
        a, b = self._sides
        t = np.asarray(t, dtype=np.float64)
        key = t.tobytes()
        if key not in self._measured:
            (j1, s1, f1), (j2, s2, f2) = self._one_way(b, a, t), self._one_way(a, b, tf.invert(t))
            self._measured[key] = Contradicted(max(j1, j2), max(s1, s2), f1 + f2)
        return self._measured[key]

    def _one_way(self, src: _Side, dst: _Side, t: np.ndarray) -> tuple[float, float, int]:
        """Largest cluster (joined, solid) of `src`'s walls moved by `t` into `dst`'s
        far free space, and how many wall features of `src` `dst` saw through."""
        if src.occ_pts.shape[0] == 0:
            return 0.0, 0.0, 0
        ix, iy = dst.grid.cell_of(tf.apply(t, src.occ_pts)).T
        ny, nx = dst.clear.shape
        inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        ix, iy = ix[inside], iy[inside]
        res = dst.grid.resolution_m
        near = dst.near_clear[iy, ix]
        features = _wall_features(ix, iy, near, res) if near.any() else 0
        seen_through = dst.clear[iy, ix]
        if not seen_through.any():
            return 0.0, 0.0, features
        ix, iy = ix[seen_through], iy[seen_through]
        mask, hit = _window(ix, iy)
        n, labels = cv2.connectedComponents(cv2.dilate(mask, _JOIN), connectivity=8)
        joined = np.bincount(labels[hit], minlength=n)[1:]
        solid = _solid_sizes(ix, iy)
        return float(joined.max()) * res, float(solid.max()) * res, features


def _wall_features(ix: np.ndarray, iy: np.ndarray, near: np.ndarray, res: float) -> int:
    """How many wall features of one map (its wall cells (ix, iy) in the other's
    grid) the other saw through (`near`: the cells in its free space one cell off
    its walls): solid clusters of `FEATURE_MIN_M` to `FEATURE_MAX_M` of surface,
    less those that are a piece of a straight wall (`_straight_piece`)."""
    fx, fy = ix[near], iy[near]
    mask, hit = _window(fx, fy)
    n, labels = cv2.connectedComponents(mask, connectivity=8)
    hy, hx = np.nonzero(hit)
    hit_labels = labels[hy, hx]
    sizes = np.bincount(hit_labels, minlength=n) * res
    candidates = np.flatnonzero((sizes >= FEATURE_MIN_M - 1e-9) & (sizes <= FEATURE_MAX_M + 1e-9))
    candidates = candidates[candidates > 0]
    if candidates.size == 0:
        return 0
    walls = np.unique(np.stack([ix, iy], axis=1), axis=0).astype(np.float64)
    # `_window`'s one-cell margin: mask index = cell - min + 1
    x0, y0 = int(fx.min()) - 1, int(fy.min()) - 1
    count = 0
    for k in candidates:
        mine = hit_labels == k
        count += not _straight_piece(walls, hx[mine] + x0, hy[mine] + y0)
    return count


def _straight_piece(walls: np.ndarray, cx: np.ndarray, cy: np.ndarray) -> bool:
    """Whether the cluster of cells (cx, cy) is a piece of a straight wall: one
    cell thick along its own line, with wall cells of its map (`walls`, (N, 2)
    cells) on that line past both of its ends.

    Two maps of one place that SLAM bent a little apart cannot be laid on each
    other everywhere by one rigid transform: along a long wall, one map's wall
    runs two cells off the other's for a stretch, in its free space, and that
    stretch splits into pieces of a feature's size (`loop`, 30 particles, ANN,
    seed 5, final maps: 11 pieces at the true alignment, the merge refused).
    A pilaster's face or a post seen through ends in a step (the pilaster's side,
    the wall behind it) or in nothing.
    """
    pts = np.stack([cx, cy], axis=1).astype(np.float64)
    centre = pts.mean(axis=0)
    _, vecs = np.linalg.eigh((pts - centre).T @ (pts - centre))
    along_dir, across_dir = vecs[:, 1], vecs[:, 0]
    if np.abs((pts - centre) @ across_dir).max() > _STRAIGHT_TOL_CELLS:
        return False
    along = (pts - centre) @ along_dir
    rel = walls - centre
    w_along, w_across = rel @ along_dir, rel @ across_dir
    on_line = np.abs(w_across) <= _STRAIGHT_TOL_CELLS
    lo, hi = along.min(), along.max()
    before = on_line & (w_along < lo - 0.5) & (w_along >= lo - _CONTINUES_CELLS)
    after = on_line & (w_along > hi + 0.5) & (w_along <= hi + _CONTINUES_CELLS)
    return bool(np.count_nonzero(before) >= _CONTINUES_MIN and np.count_nonzero(after) >= _CONTINUES_MIN)


def _window(ix: np.ndarray, iy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The cells (ix, iy) as a uint8 mask over a window around them only (the map
    can be large), with a one-cell margin, and the same as bool."""
    x0, y0 = int(ix.min()), int(iy.min())
    mask = np.zeros((int(iy.max()) - y0 + 3, int(ix.max()) - x0 + 3), np.uint8)
    mask[iy - y0 + 1, ix - x0 + 1] = 1
    return mask, mask.astype(bool)


def _solid_sizes(ix: np.ndarray, iy: np.ndarray) -> np.ndarray:
    """Cell counts of the 8-connected clusters of the (distinct) cells (ix, iy)."""
    mask, hit = _window(ix, iy)
    n, labels = cv2.connectedComponents(mask, connectivity=8)
    return np.bincount(labels[hit], minlength=n)[1:]
