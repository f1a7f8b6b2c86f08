"""Renderings of an occupancy grid for feature detection and correlation.

The unknown/free border is not a wall: it moves with every scan and is the
strongest edge of a naive rendering, so features found on it match nothing
stable. Here unknown and free cells render alike (black) and only occupied
cells (white, smoothed) carry structure. Images keep the grid's layout
(row = iy from the bottom), so a rotation in image coordinates is a CCW
rotation in the map frame.
"""

from __future__ import annotations

import cv2
import numpy as np

from cslam.maps import FREE_THRESH, OCCUPIED_THRESH, OccupancyMap


_L_OCC = float(np.log(OCCUPIED_THRESH / (1 - OCCUPIED_THRESH)))
_L_FREE = float(np.log(FREE_THRESH / (1 - FREE_THRESH)))


Masks = tuple[np.ndarray, np.ndarray]  # (occupied, free), bool, the grid's shape


def masks(grid: OccupancyMap) -> Masks:
    """(occupied, free) bool masks with map_server's thresholds, compared in
    log-odds (the same classes as `OccupancyMap.occupied/free`, without exp)."""
    lo = grid.log_odds
    return lo > _L_OCC, (lo < _L_FREE) & (lo != 0)


def pair_masks(grid_a: OccupancyMap, grid_b: OccupancyMap, given: tuple[Masks, Masks] | None = None) -> tuple[Masks, Masks]:
    """Both maps' masks: `given` when the caller has them already, else made here."""
    return given if given is not None else (masks(grid_a), masks(grid_b))


def points_of(mask: np.ndarray, grid: OccupancyMap) -> np.ndarray:
    """Cell centres [K, 2] (metres, map frame) of the True cells of `mask`."""
    return grid.mask_centres(mask)


def feature_image(grid: OccupancyMap, sigma_cells: float = 1.0, *, occ: np.ndarray | None = None) -> np.ndarray:
    """uint8 image: occupied cells 255 smoothed by a Gaussian, free and unknown 0
    (`occ`: the grid's occupied mask, when the caller has it already)."""
    occ = (masks(grid)[0] if occ is None else occ).astype(np.float32)
    if sigma_cells > 0:
        occ = cv2.GaussianBlur(occ, (0, 0), sigma_cells)
        occ = occ / max(float(occ.max()), 1e-6)
    return np.clip(occ * 255.0, 0, 255).astype(np.uint8)


def coarse_layers(occ: np.ndarray, free: np.ndarray, factor: int, sigma: float = 1.0, *,
                  free_in_wall_blocks: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Area-downsampled (occupied, free) float32 layers; occupied smoothed so that
    walls a cell apart still correlate.

    Args:
        occ, free: bool masks at full resolution.
        factor: integer downsampling factor (1 keeps the resolution).
        sigma: Gaussian sigma in coarse cells applied to the occupied layer.
        free_in_wall_blocks: False counts no free space in a block that holds a
            wall. A wall one cell thick leaves (factor - 1) / factor of its own
            block free, so on large factors a block with a wall is mostly "free"
            and two maps' walls meeting there cost the correlation nearly what
            they earn.
    """
    if factor > 1:
        ny, nx = occ.shape
        py, px = (-ny) % factor, (-nx) % factor
        if py or px:
            occ = np.pad(occ, ((0, py), (0, px)))
            free = np.pad(free, ((0, py), (0, px)))
        # block max and mean as sums of strided views: no reshape temporaries
        ob = np.zeros((occ.shape[0] // factor, occ.shape[1] // factor), bool)
        fs = np.zeros(ob.shape, np.float32)
        for dy in range(factor):
            for dx in range(factor):
                ob |= occ[dy::factor, dx::factor]
                fs += free[dy::factor, dx::factor]
        o = ob.astype(np.float32)
        f = fs / np.float32(factor * factor)
        if not free_in_wall_blocks:
            f[ob] = 0.0
    else:
        o = occ.astype(np.float32)
        f = free.astype(np.float32)
    if sigma > 0:
        o = cv2.GaussianBlur(o, (0, 0), sigma)
    return o, f


def mexplore_image(grid: OccupancyMap) -> np.ndarray:
    """m-explore's rendering: the int8 OccupancyGrid data read as uint8
    (unknown -1 -> 255, free 0, occupied 100)."""
    return grid.trinary().view(np.uint8).copy()
