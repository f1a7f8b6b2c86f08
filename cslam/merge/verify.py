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
import numba
import numpy as np
from scipy.special import betainc

from cslam.maps import OccupancyMap, nonzero_cells
from cslam.merge import constraint, render

# Accepted only above all of these: a merge that is wrong is worse than none.
MIN_ACCEPTANCE = 0.98
MIN_OVERLAP_CELLS = 1500
# How well the agreeing walls pin the transform down (`constraint`): metres of
# wall behind the worst-constrained direction. Fixed from geometry, not from
# the benchmark's answers: an L-corner of two 2 m walls (80 cells at 5 cm)
# holds 0.745 m and must pass; one straight wall or corridor holds ~0 (it
# leaves the slide along it free) and must not. It replaces a plain count of
# agreeing wall cells (150), which refused small well-shaped overlaps and let
# long corridors through.
MIN_WALL_INFORMATION_M = 0.7
# kept as an optional extra floor (default off): a count, not geometry
MIN_WALL_AGREE_CELLS = 0

_A_UNKNOWN, _A_FREE, _A_FREE_NEAR, _A_OCC = 0, 1, 2, 3


@numba.njit(cache=True)
def _count(pts_b, cls_b, code_a, ox, oy, res, c, s, tx, ty, stride):  # pragma: no cover - compiled
    """(wall agree, other agree, disagree, overlap) of every `stride`-th of B's
    cells moved by the rotation (c, s) and shift (tx, ty): one pass, no temporaries
    (the numpy version spent most of its time allocating them)."""
    ny, nx = code_a.shape
    wall = 0
    agree = 0
    disagree = 0
    overlap = 0
    for i in range(0, pts_b.shape[0], stride):
        x, y = pts_b[i, 0], pts_b[i, 1]
        ix = int(np.floor((x * c - y * s + tx - ox) / res))
        iy = int(np.floor((x * s + y * c + ty - oy) / res))
        if ix < 0 or ix >= nx or iy < 0 or iy >= ny:
            continue
        a = code_a[iy, ix]
        if a == 0:  # unknown in A
            continue
        overlap += 1
        b = cls_b[i]
        if b == 3:
            if a >= 2:
                wall += 1
            elif a == 1:
                disagree += 1
        elif a != 3:
            agree += 1
        elif b == 1:
            disagree += 1
    return wall, agree, disagree, overlap


@numba.njit(cache=True)
def _count_many(pts_b, cls_b, code_a, ox, oy, res, cs, sn, tx, ty, stride):  # pragma: no cover - compiled
    """`_count` for every transform i (cs[i], sn[i], tx[i], ty[i]): [N, 4] counts."""
    out = np.empty((cs.shape[0], 4), np.int64)
    for k in range(cs.shape[0]):
        w, a, d, o = _count(pts_b, cls_b, code_a, ox, oy, res, cs[k], sn[k], tx[k], ty[k], stride)
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = w, a, d, o
    return out


@dataclass(frozen=True)
class Verification:
    """Agreement of map B, moved by a transform, with map A."""

    acceptance_index: float
    agree_cells: int
    disagree_cells: int
    overlap_cells: int
    overlap_fraction: float  # overlap / known cells of the smaller map
    wall_agree_cells: int
    # smallest eigenvalue of the agreeing walls' information matrix (`constraint`)
    # times the cell size: metres of wall behind the worst-constrained direction;
    # NaN on a strided check (which therefore never passes)
    wall_information_m: float = float("nan")

    def passes(
        self,
        min_acceptance: float = MIN_ACCEPTANCE,
        min_overlap_cells: int = MIN_OVERLAP_CELLS,
        min_wall_agree_cells: int = MIN_WALL_AGREE_CELLS,
        min_wall_information_m: float = MIN_WALL_INFORMATION_M,
    ) -> bool:
        """Whether this alignment is an acceptable merge on its own (before rivals)."""
        return bool(
            self.acceptance_index >= min_acceptance
            and self.overlap_cells >= min_overlap_cells
            and self.wall_agree_cells >= min_wall_agree_cells
            and self.wall_information_m >= min_wall_information_m
        )

    @property
    def contact_only(self) -> bool:
        """Whether the maps only touch: fewer free cells of B meet free cells of
        A than walls meet walls. Two robots that saw the same place share the
        free space they saw its walls from (at least the strip in front of
        each wall); B's wall laid on A's from the far side, B's free space in
        A's unknown beyond it, shares none. Such a contact explains walls but
        no overlap: it is no merge."""
        return bool(self.agree_cells - self.wall_agree_cells < self.wall_agree_cells)

    @property
    def rank(self) -> float:
        """Ordering of competing hypotheses: wall agreement, discounted hard by
        disagreement (a wrong alignment can agree on many cells yet disagree on more)."""
        return float(self.wall_agree_cells * self.acceptance_index**8)


def clearly_more_disagreement(worse: Verification, better: Verification, alpha: float = 1e-3) -> bool:
    """Whether `worse` disagrees at a significantly higher rate than `better`.

    Under a correct alignment disagreements are sensor noise at one rate; if
    both verifications shared that rate, then given the total count D of
    disagreeing cells, those of `worse` would be Binomial(D, n_w / (n_w + n_b))
    with n the compared (agree + disagree) cells. The exact one-sided test of
    that (the conditional test of two Poisson rates) at level `alpha`.
    Counts of a strided check are scaled up and overstate the evidence: use
    full checks.

    Returns:
        True when P(X >= disagree of `worse`) < alpha.
    """
    n_w = worse.agree_cells + worse.disagree_cells
    n_b = better.agree_cells + better.disagree_cells
    total = worse.disagree_cells + better.disagree_cells
    k = worse.disagree_cells
    if k == 0 or n_w == 0 or n_b == 0:
        return False
    # P(X >= k) for X ~ Binomial(total, q) is the regularised incomplete beta
    # I_q(k, total - k + 1) (scipy.stats would cost a second to import)
    return bool(betainc(k, total - k + 1, n_w / (n_w + n_b)) < alpha)


class Verifier:
    """Precomputes both maps' cell classes once; `check(t)` scores one transform
    taking points of B's frame into A's frame."""

    def __init__(self, grid_a: OccupancyMap, grid_b: OccupancyMap, *,
                 masks: tuple[render.Masks, render.Masks] | None = None) -> None:
        """Args:
            masks: both maps' `render.masks`, when the caller has them already.
        """
        if abs(grid_a.resolution_m - grid_b.resolution_m) > 1e-9 * grid_a.resolution_m:
            raise ValueError("Verifier: maps must share one resolution (resample first)")
        kernel = np.ones((3, 3), np.uint8)
        (occ_a, free_a), (occ_b, free_b) = render.pair_masks(grid_a, grid_b, masks)
        near_a = cv2.dilate(occ_a.astype(np.uint8), kernel).astype(bool)
        code = np.zeros(grid_a.shape, np.int8)
        code[free_a] = _A_FREE
        code[free_a & near_a] = _A_FREE_NEAR
        code[occ_a] = _A_OCC
        self._code_a = code
        self._grid_a = grid_a
        near_b = cv2.dilate(occ_b.astype(np.uint8), kernel).astype(bool)
        iy, ix = nonzero_cells(occ_b | free_b)
        self._pts_b = grid_b.centres_of(np.stack([ix, iy], axis=1))
        cls = np.full(iy.size, 1, np.int8)  # 1 free far from B's walls
        cls[near_b[iy, ix]] = 2  # 2 free next to B's wall
        cls[occ_b[iy, ix]] = 3  # 3 occupied
        self._cls_b = cls
        self._known_min = max(1, min(int(np.count_nonzero(occ_a | free_a)), int(iy.size)))
        wall_rows = cls == 3
        self._wall_pts_b = np.ascontiguousarray(self._pts_b[wall_rows])
        self._occ_b = occ_b
        self._wall_tens_cache: np.ndarray | None = None

    @property
    def _wall_tens_b(self) -> np.ndarray:
        """B's wall tensors, made on first use (the m-explore path never needs them)."""
        if self._wall_tens_cache is None:
            # np.nonzero(occ_b) lists B's walls in the order of the rows kept above
            self._wall_tens_cache = constraint.wall_tensors(self._occ_b)
        return self._wall_tens_cache

    def information(self, t: np.ndarray) -> tuple[np.ndarray, int]:
        """The 3x3 information matrix of `t` from B's walls agreeing with A's
        (`constraint.information`), and how many wall cells agree."""
        return constraint.information(self._wall_pts_b, self._wall_tens_b, self._code_a, self._grid_a.origin_xy, self._grid_a.resolution_m, t)

    def check(self, t: np.ndarray, stride: int = 1) -> Verification:
        """Score transform `t` (B frame -> A frame).

        Args:
            stride: use every `stride`-th of B's known cells (counts are scaled
                back up): a cheap first ranking of many hypotheses.
        """
        t = np.asarray(t, dtype=np.float64)
        ox, oy = self._grid_a.origin_xy
        c, sn = np.cos(t[2]), np.sin(t[2])
        counts = _count(
            self._pts_b, self._cls_b, self._code_a, float(ox), float(oy), float(self._grid_a.resolution_m),
            float(c), float(sn), float(t[0]), float(t[1]), int(stride),
        )
        info_m = constraint.weakest(self.information(t)[0]) * self._grid_a.resolution_m if stride == 1 else float("nan")
        return self._verification(counts, stride, info_m)

    def check_many(self, ts: np.ndarray, stride: int) -> list[Verification]:
        """`check(t, stride)` of every row of `ts` [N, 3] in one compiled pass
        (the rival search scores a few hundred transforms per pair; one call each
        spent more time in Python than counting). Strided checks only: a full
        check also measures wall information."""
        if stride == 1:
            raise ValueError("Verifier.check_many: strided checks only (stride > 1)")
        ts = np.asarray(ts, dtype=np.float64).reshape(-1, 3)
        ox, oy = self._grid_a.origin_xy
        counts = _count_many(
            self._pts_b, self._cls_b, self._code_a, float(ox), float(oy), float(self._grid_a.resolution_m),
            np.cos(ts[:, 2]), np.sin(ts[:, 2]), np.ascontiguousarray(ts[:, 0]), np.ascontiguousarray(ts[:, 1]),
            int(stride),
        )
        return [self._verification(tuple(int(k) for k in row), stride, float("nan")) for row in counts]

    def _verification(self, counts: tuple[int, int, int, int], stride: int, info_m: float) -> Verification:
        wall_agree, other_agree, disagree, overlap = counts
        agree = wall_agree + other_agree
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
            wall_information_m=info_m,
        )
