"""8-connected A* on a boolean grid with per-cell step costs, in numba.

A Python heap managed only ~100k cells per second, too slow for a 50 x 50 m floor
plan at 0.05 m. The kernels compile on first use and are cached next to this file
(`cache=True`; numba falls back to its user-wide cache dir where that is not
writable). `astar_grid` hands the kernel one fixed set of argument types, so a
process compiles (or loads from the cache) exactly one specialisation.
"""

from __future__ import annotations

import numba
import numpy as np

from sim.errors import SimInputError


def astar_grid(region: np.ndarray, cost: np.ndarray, start_ixy: np.ndarray, goal_ixy: np.ndarray) -> np.ndarray:
    """The cheapest 8-connected path of cells from `start_ixy` to `goal_ixy` within `region`.

    Args:
        region: bool [ny, nx], True where a path may go.
        cost: float [ny, nx], >= 1; a step costs its length (1 or sqrt 2 cells)
            times the mean cost of the two cells.
        start_ixy, goal_ixy: cells (ix, iy), both inside the grid.

    Returns:
        int64 (K, 2) cells (ix, iy) from start to goal; (0, 2) when the goal cannot
        be reached.

    Raises:
        SimInputError: shapes that differ, or a start or goal outside the grid.
    """
    region = np.ascontiguousarray(region, dtype=np.bool_)
    cost = np.ascontiguousarray(cost, dtype=np.float64)
    if region.ndim != 2 or cost.shape != region.shape:
        raise SimInputError(f"astar_grid: region {region.shape} and cost {cost.shape} must be the same 2-D shape")
    ny, nx = region.shape
    sx, sy, gx, gy = (int(v) for v in (start_ixy[0], start_ixy[1], goal_ixy[0], goal_ixy[1]))
    for name, x, y in (("start", sx, sy), ("goal", gx, gy)):
        if not (0 <= x < nx and 0 <= y < ny):
            raise SimInputError(f"astar_grid: {name} cell ({x}, {y}) lies outside the {nx} x {ny} grid")
    return _astar_grid(region, cost, np.int64(sx), np.int64(sy), np.int64(gx), np.int64(gy))


_DX = np.array([1, -1, 0, 0, 1, 1, -1, -1], dtype=np.int64)
_DY = np.array([0, 0, 1, -1, 1, -1, 1, -1], dtype=np.int64)


@numba.njit(cache=True)
def _heap_push(hf, hi, size, f, i):
    if size == hf.size:  # grow by doubling
        nf = np.empty(2 * size, dtype=hf.dtype)
        ni = np.empty(2 * size, dtype=hi.dtype)
        nf[:size] = hf
        ni[:size] = hi
        hf, hi = nf, ni
    k = size
    hf[k] = f
    hi[k] = i
    while k > 0:
        parent = (k - 1) // 2
        if hf[parent] <= hf[k]:
            break
        hf[parent], hf[k] = hf[k], hf[parent]
        hi[parent], hi[k] = hi[k], hi[parent]
        k = parent
    return hf, hi, size + 1


@numba.njit(cache=True)
def _heap_pop(hf, hi, size):
    top = hi[0]
    size -= 1
    hf[0] = hf[size]
    hi[0] = hi[size]
    k = 0
    while True:
        left = 2 * k + 1
        if left >= size:
            break
        child = left
        if left + 1 < size and hf[left + 1] < hf[left]:
            child = left + 1
        if hf[k] <= hf[child]:
            break
        hf[child], hf[k] = hf[k], hf[child]
        hi[child], hi[k] = hi[k], hi[child]
        k = child
    return top, size


@numba.njit(cache=True)
def _astar_grid(region, cost, sx, sy, gx, gy):
    """Cells (ix, iy) of the cheapest 8-connected path; empty (0, 2) when there is none.

    Step cost: step length times the mean of the two cells' `cost` (>= 1), so the
    octile distance is an admissible heuristic.
    """
    ny, nx = region.shape
    n = ny * nx
    g = np.full(n, np.inf)
    came = np.full(n, -1, dtype=np.int64)
    closed = np.zeros(n, dtype=np.bool_)
    start = sy * nx + sx
    goal = gy * nx + gx
    sqrt2 = np.sqrt(2.0)
    hf = np.empty(1024, dtype=np.float64)
    hi = np.empty(1024, dtype=np.int64)
    g[start] = 0.0
    came[start] = start
    hf, hi, size = _heap_push(hf, hi, 0, 0.0, start)
    while size > 0:
        cur, size = _heap_pop(hf, hi, size)
        if closed[cur]:
            continue
        if cur == goal:
            break
        closed[cur] = True
        cy = cur // nx
        cx = cur - cy * nx
        for k in range(8):
            x = cx + _DX[k]
            y = cy + _DY[k]
            if x < 0 or y < 0 or x >= nx or y >= ny or not region[y, x]:
                continue
            nxt = y * nx + x
            if closed[nxt]:
                continue
            step = sqrt2 if k >= 4 else 1.0
            ng = g[cur] + step * 0.5 * (cost[cy, cx] + cost[y, x])
            if ng < g[nxt]:
                g[nxt] = ng
                came[nxt] = cur
                ddx = abs(x - gx)
                ddy = abs(y - gy)
                h = max(ddx, ddy) + (sqrt2 - 1.0) * min(ddx, ddy)
                hf, hi, size = _heap_push(hf, hi, size, ng + h, nxt)
    if came[goal] < 0:
        return np.empty((0, 2), dtype=np.int64)
    count = 1
    c = goal
    while c != start:
        c = came[c]
        count += 1
    out = np.empty((count, 2), dtype=np.int64)
    c = goal
    for k in range(count - 1, -1, -1):
        out[k, 0] = c % nx
        out[k, 1] = c // nx
        c = came[c]
    return out
