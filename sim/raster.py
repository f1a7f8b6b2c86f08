"""Exact geometry of a world: the distance from points to the nearest obstacle and
ground-truth occupancy rasters (a cell is occupied where any obstacle covers part
of it with positive area)."""

from __future__ import annotations

import math

import numpy as np

from sim.errors import SimInputError
from sim.worldspec import MIN_HEIGHT_M, Box, Cylinder, WorldSpec
from sim.yamlfields import is_number

_EPS = 1e-7


def distance_to_obstacles(spec: WorldSpec, xy: np.ndarray, *, min_height_m: float = 0.0) -> np.ndarray:
    """Exact distance from each point to the nearest obstacle (negative inside one).

    Args:
        spec: the world.
        xy: (N, 2) world points.
        min_height_m: ignore obstacles lower than this.

    Returns:
        float64 (N,); +inf where the world has no obstacles.
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    best = np.full(len(xy), np.inf)
    boxes = [b for b in spec.boxes if b.height >= min_height_m]
    if boxes:
        prm = np.array([[b.x, b.y, b.sx / 2, b.sy / 2, math.cos(b.yaw), math.sin(b.yaw)] for b in boxes])
        chunk = max(1, 2_000_000 // len(boxes))
        for i in range(0, len(xy), chunk):
            p = xy[i:i + chunk]
            dx = p[:, 0:1] - prm[:, 0]
            dy = p[:, 1:2] - prm[:, 1]
            # point in each box's frame, folded into the first quadrant
            u = np.abs(dx * prm[:, 4] + dy * prm[:, 5]) - prm[:, 2]
            v = np.abs(-dx * prm[:, 5] + dy * prm[:, 4]) - prm[:, 3]
            outside = np.hypot(np.maximum(u, 0), np.maximum(v, 0))
            inside = np.minimum(np.maximum(u, v), 0)
            best[i:i + chunk] = np.minimum(best[i:i + chunk], (outside + inside).min(axis=1))
    cyl = [c for c in spec.cylinders if c.height >= min_height_m]
    if cyl:
        prm = np.array([[c.x, c.y, c.radius] for c in cyl])
        d = np.hypot(xy[:, 0:1] - prm[:, 0], xy[:, 1:2] - prm[:, 1]) - prm[:, 2]
        best = np.minimum(best, d.min(axis=1))
    return best


def rasterize(
    spec: WorldSpec,
    resolution_m: float,
    origin_xy: tuple[float, float] | None = None,
    shape: tuple[int, int] | None = None,
    *,
    min_height_m: float = MIN_HEIGHT_M,
) -> tuple[np.ndarray, tuple[float, float]]:
    """Ground-truth occupancy raster: every cell that any obstacle covers (area > 0).

    Args:
        spec: the world.
        resolution_m: cell size (m).
        origin_xy: world (x, y) of the lower-left corner of cell [0, 0]; default the
            lower-left corner of `spec.bounds`.
        shape: (ny, nx); default: enough cells to reach the upper-right of the bounds.
        min_height_m: obstacles lower than this are left out (default 0.2 m: what the
            laser, about 0.18 m above the floor, sees).

    Returns:
        (occ bool [ny, nx] with row = y from the lower-left, origin_xy).

    Raises:
        SimInputError: resolution not > 0 or a bad shape.
    """
    if not (is_number(resolution_m) and math.isfinite(resolution_m) and resolution_m > 0):
        raise SimInputError(f"rasterize: resolution_m must be > 0, got {resolution_m!r}")
    res = float(resolution_m)
    xmin, ymin, xmax, ymax = spec.bounds
    ox, oy = (xmin, ymin) if origin_xy is None else (float(origin_xy[0]), float(origin_xy[1]))
    if shape is None:
        shape = (max(1, int(math.ceil((ymax - oy) / res - 1e-9))), max(1, int(math.ceil((xmax - ox) / res - 1e-9))))
    ny, nx = int(shape[0]), int(shape[1])
    if ny < 1 or nx < 1:
        raise SimInputError(f"rasterize: shape must be positive, got {shape!r}")
    occ = np.zeros((ny, nx), dtype=bool)
    for b in spec.boxes:
        if b.height >= min_height_m:
            _raster_box(occ, b, res, ox, oy)
    for c in spec.cylinders:
        if c.height >= min_height_m:
            _raster_cylinder(occ, c, res, ox, oy)
    return occ, (ox, oy)


def _index_range(lo: float, hi: float, o: float, res: float, n: int) -> tuple[int, int]:
    """Cells [i0, i1) whose interval overlaps (lo, hi) with positive length."""
    i0 = max(0, int(math.floor((lo - o) / res + 1e-9)))
    i1 = min(n, int(math.ceil((hi - o) / res - 1e-9)))
    return i0, i1


def _raster_box(occ: np.ndarray, b: Box, res: float, ox: float, oy: float) -> None:
    ny, nx = occ.shape
    c, s = math.cos(b.yaw), math.sin(b.yaw)
    hx, hy = b.sx / 2, b.sy / 2
    ex = hx * abs(c) + hy * abs(s)  # half extent of the box along world x
    ey = hx * abs(s) + hy * abs(c)
    ix0, ix1 = _index_range(b.x - ex, b.x + ex, ox, res, nx)
    iy0, iy1 = _index_range(b.y - ey, b.y + ey, oy, res, ny)
    if ix0 >= ix1 or iy0 >= iy1:
        return
    if min(abs(c), abs(s)) < 1e-12:  # axis-aligned: the bounding range is exact
        occ[iy0:iy1, ix0:ix1] = True
        return
    # separating axis test of each cell square against the rotated rectangle
    cx = ox + (np.arange(ix0, ix1) + 0.5) * res
    cy = oy + (np.arange(iy0, iy1) + 0.5) * res
    dx = cx[None, :] - b.x
    dy = cy[:, None] - b.y
    half_cell = res / 2 * (abs(c) + abs(s))
    gap_u = np.abs(dx * c + dy * s) - (hx + half_cell)
    gap_v = np.abs(-dx * s + dy * c) - (hy + half_cell)
    occ[iy0:iy1, ix0:ix1] |= (gap_u < -_EPS) & (gap_v < -_EPS)


def _raster_cylinder(occ: np.ndarray, cyl: Cylinder, res: float, ox: float, oy: float) -> None:
    ny, nx = occ.shape
    ix0, ix1 = _index_range(cyl.x - cyl.radius, cyl.x + cyl.radius, ox, res, nx)
    iy0, iy1 = _index_range(cyl.y - cyl.radius, cyl.y + cyl.radius, oy, res, ny)
    if ix0 >= ix1 or iy0 >= iy1:
        return
    x0 = ox + np.arange(ix0, ix1) * res
    y0 = oy + np.arange(iy0, iy1) * res
    # nearest point of each cell square to the centre
    qx = np.clip(cyl.x, x0, x0 + res)
    qy = np.clip(cyl.y, y0, y0 + res)
    d2 = (qx[None, :] - cyl.x) ** 2 + (qy[:, None] - cyl.y) ** 2
    occ[iy0:iy1, ix0:ix1] |= d2 < (cyl.radius - _EPS) ** 2
