"""Verification of a merge hypothesis on the grids: the acceptance index.

Birk and Carpin's acceptance index is agree / (agree + disagree) over the cells
known in both maps where they overlap. Walls are one or two cells thick and
maps are never perfect, so the comparison tolerates one cell at walls: an
occupied cell agrees with an occupied cell within one cell, and a free cell
next to its own map's wall that meets the other map's wall counts neither way.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cslam.maps import OccupancyMap
from cslam.merge import render
from cslam.merge import transform as tf

# Accepted only above all three: a merge that is wrong is worse than none.
MIN_ACCEPTANCE = 0.98
MIN_OVERLAP_CELLS = 1500
MIN_WALL_AGREE_CELLS = 150

_A_UNKNOWN, _A_FREE, _A_FREE_NEAR, _A_OCC = 0, 1, 2, 3


@dataclass(frozen=True)
class Verification:
    """Agreement of map B, moved by a transform, with map A."""

    acceptance_index: float
    agree_cells: int
    disagree_cells: int
    overlap_cells: int
    overlap_fraction: float  # overlap / known cells of the smaller map
    wall_agree_cells: int

    def passes(
        self,
        min_acceptance: float = MIN_ACCEPTANCE,
        min_overlap_cells: int = MIN_OVERLAP_CELLS,
        min_wall_agree_cells: int = MIN_WALL_AGREE_CELLS,
    ) -> bool:
        return (
            self.acceptance_index >= min_acceptance
            and self.overlap_cells >= min_overlap_cells
            and self.wall_agree_cells >= min_wall_agree_cells
        )

    @property
    def rank(self) -> float:
        """Ordering of competing hypotheses: wall agreement, discounted hard by
        disagreement (a wrong alignment can agree on many cells yet disagree on more)."""
        return float(self.wall_agree_cells * self.acceptance_index**8)


class Verifier:
    """Precomputes both maps' cell classes once; `check(t)` scores one transform
    taking points of B's frame into A's frame."""

    def __init__(self, grid_a: OccupancyMap, grid_b: OccupancyMap) -> None:
        if abs(grid_a.resolution_m - grid_b.resolution_m) > 1e-9 * grid_a.resolution_m:
            raise ValueError("Verifier: maps must share one resolution (resample first)")
        kernel = np.ones((3, 3), np.uint8)
        occ_a, free_a = render.masks(grid_a)
        near_a = cv2.dilate(occ_a.astype(np.uint8), kernel).astype(bool)
        code = np.zeros(grid_a.shape, np.int8)
        code[free_a] = _A_FREE
        code[free_a & near_a] = _A_FREE_NEAR
        code[occ_a] = _A_OCC
        self._code_a = code
        self._grid_a = grid_a
        occ_b, free_b = render.masks(grid_b)
        near_b = cv2.dilate(occ_b.astype(np.uint8), kernel).astype(bool)
        iy, ix = np.nonzero(occ_b | free_b)
        self._pts_b = grid_b.centres_of(np.stack([ix, iy], axis=1))
        cls = np.full(iy.size, 1, np.int8)  # 1 free far from B's walls
        cls[near_b[iy, ix]] = 2  # 2 free next to B's wall
        cls[occ_b[iy, ix]] = 3  # 3 occupied
        self._cls_b = cls
        self._known_min = max(1, min(int(np.count_nonzero(occ_a | free_a)), int(iy.size)))

    def check(self, t: np.ndarray, stride: int = 1) -> Verification:
        """Score transform `t` (B frame -> A frame).

        Args:
            stride: use every `stride`-th of B's known cells (counts are scaled
                back up): a cheap first ranking of many hypotheses.
        """
        pts_b, b = (self._pts_b, self._cls_b) if stride == 1 else (self._pts_b[::stride], self._cls_b[::stride])
        ixy = self._grid_a.cell_of(tf.apply(t, pts_b))
        ny, nx = self._code_a.shape
        inside = (ixy[:, 0] >= 0) & (ixy[:, 0] < nx) & (ixy[:, 1] >= 0) & (ixy[:, 1] < ny)
        a = np.zeros(len(ixy), np.int8)
        a[inside] = self._code_a[ixy[inside, 1], ixy[inside, 0]]
        known = a != _A_UNKNOWN
        b_occ = b == 3
        wall_agree = int(np.count_nonzero(b_occ & (a >= _A_FREE_NEAR)))
        agree = wall_agree + int(np.count_nonzero(~b_occ & known & (a != _A_OCC)))
        disagree = int(np.count_nonzero(b_occ & (a == _A_FREE))) + int(
            np.count_nonzero((b == 1) & (a == _A_OCC))
        )
        overlap = int(np.count_nonzero(known))
        if stride != 1:
            agree, disagree, overlap, wall_agree = (k * stride for k in (agree, disagree, overlap, wall_agree))
        total = agree + disagree
        return Verification(
            acceptance_index=agree / total if total else 0.0,
            agree_cells=agree,
            disagree_cells=disagree,
            overlap_cells=overlap,
            overlap_fraction=overlap / self._known_min,
            wall_agree_cells=wall_agree,
        )
