"""Resampling a grid to another resolution before merging.

Coarser target: a target cell is occupied if at least a fifth of it is
occupied (thin walls survive), with the mean log-odds of those occupied cells;
else, if at least half of it is known, it takes the mean log-odds of its known
cells; else it stays unknown. Finer target: nearest cell. The origin is kept.
"""

from __future__ import annotations

import cv2
import numpy as np

from cslam.maps import OccupancyMap

_OCC_FRACTION = 0.2
_KNOWN_FRACTION = 0.5


def resample(grid: OccupancyMap, resolution_m: float) -> OccupancyMap:
    """`grid` at `resolution_m`, covering at least the same area.

    Raises:
        ValueError: a non-positive resolution.
    """
    if not (np.isfinite(resolution_m) and resolution_m > 0):
        raise ValueError(f"resample: resolution must be > 0, got {resolution_m}")
    if abs(resolution_m - grid.resolution_m) <= 1e-9 * grid.resolution_m:
        return grid
    ratio = grid.resolution_m / resolution_m
    ny, nx = grid.shape
    out_shape = (max(1, int(np.ceil(nx * ratio))), max(1, int(np.ceil(ny * ratio))))  # (w, h) for cv2
    lo = grid.log_odds
    if ratio > 1.0:
        out = cv2.resize(lo, out_shape, interpolation=cv2.INTER_NEAREST)
        return OccupancyMap(out, resolution_m, grid.origin_xy)
    occ = grid.occupied().astype(np.float32)
    known = grid.known().astype(np.float32)
    area = cv2.INTER_AREA
    f_occ = cv2.resize(occ, out_shape, interpolation=area)
    f_known = cv2.resize(known, out_shape, interpolation=area)
    s_occ = cv2.resize(lo * occ, out_shape, interpolation=area)
    s_known = cv2.resize(lo * known, out_shape, interpolation=area)
    out = np.zeros(f_occ.shape, np.float32)
    is_occ = f_occ >= _OCC_FRACTION
    is_known = ~is_occ & (f_known >= _KNOWN_FRACTION)
    out[is_occ] = s_occ[is_occ] / f_occ[is_occ]
    out[is_known] = s_known[is_known] / f_known[is_known]
    return OccupancyMap(out, resolution_m, grid.origin_xy)
