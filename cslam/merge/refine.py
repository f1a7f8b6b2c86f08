"""Sub-cell refinement of a merge hypothesis on the occupied cells.

`IcpRefiner`: point-to-plane ICP with surface-side compatibility and a
shrinking correspondence gate (3 cells down to 1). Correspondences come from
A's own grid, not a k-d tree: each of B's points takes the nearest compatible
occupied cell of A in the window the gate spans (numba; a k-d tree's k
nearest may all be the wall's other face, and its queries were half the
merge's time). A Gauss-Newton fit to a
smoothed occupancy field was tried first and dropped: robot maps hold wall
surfaces, not whole walls, and the smooth field pulls a surface onto the
other face of a thick wall (it measured 2-3x worse than this ICP).
"""

from __future__ import annotations

import copy

import numba
import numpy as np

from cslam.maps import nonzero_cells


@numba.njit(cache=True)
def _nearest_compatible(moved, nb, gate, index_a, pts_a, na, ox, oy, res):  # pragma: no cover - compiled
    """Per row of `moved`, the index of the nearest occupied cell of A within
    `gate` whose normal is compatible with the row's normal `nb` (dot > 0.3, or
    either normal zero), or -1. `index_a` maps A's cells to point rows (-1 free)."""
    ny, nx = index_a.shape
    reach = int(np.ceil(gate / res))
    gate2 = gate * gate
    out = np.full(moved.shape[0], -1, np.int64)
    for i in range(moved.shape[0]):
        px, py = moved[i, 0], moved[i, 1]
        cx = int(np.floor((px - ox) / res))
        cy = int(np.floor((py - oy) / res))
        bx, by = nb[i, 0], nb[i, 1]
        b_none = bx == 0.0 and by == 0.0
        best = gate2
        # unsigned cell indices: numba adds a negative-index wrap to every signed one
        for y in range(np.uint64(max(0, cy - reach)), np.uint64(max(0, min(ny, cy + reach + 1)))):
            # A's cells of one row share their centre's y (`IcpRefiner`): a row farther
            # than the best so far holds no nearer cell (margin: a tie still wins).
            ry = (np.float64(y) + 0.5) * res + oy - py
            if ry * ry > best * (1.0 + 1e-9):
                continue
            for x in range(np.uint64(max(0, cx - reach)), np.uint64(max(0, min(nx, cx + reach + 1)))):
                j = index_a[y, x]
                if j < 0:
                    continue
                dx, dy = pts_a[j, 0] - px, pts_a[j, 1] - py
                d2 = dx * dx + dy * dy
                if d2 > best:
                    continue
                ax, ay = na[j, 0], na[j, 1]
                if b_none or (ax == 0.0 and ay == 0.0) or ax * bx + ay * by > 0.3:
                    best = d2
                    out[i] = j
    return out


@numba.njit(cache=True)
def _normal_equations(src, dst, normal):  # pragma: no cover - compiled
    """Normal equations (A^T A, A^T b) of the linearised step about the centroid
    `c` of `src`: a point-to-plane row where A's point has a normal, point-to-point
    rows (x and y) where it has none. Returns (ata, atb, c)."""
    n = src.shape[0]
    c = np.zeros(2)
    for i in range(n):
        c[0] += src[i, 0]
        c[1] += src[i, 1]
    c /= n
    ata = np.zeros((3, 3))
    atb = np.zeros(3)
    row = np.zeros(3)
    for i in range(n):
        sx, sy = src[i, 0] - c[0], src[i, 1] - c[1]
        ex, ey = dst[i, 0] - src[i, 0], dst[i, 1] - src[i, 1]
        nx, ny = normal[i, 0], normal[i, 1]
        if nx != 0.0 or ny != 0.0:
            row[0], row[1], row[2] = nx, ny, -nx * sy + ny * sx
            rhs = nx * ex + ny * ey
            for a in range(3):
                atb[a] += row[a] * rhs
                for b in range(3):
                    ata[a, b] += row[a] * row[b]
        else:
            row[0], row[1], row[2] = 1.0, 0.0, -sy
            for a in range(3):
                atb[a] += row[a] * ex
                for b in range(3):
                    ata[a, b] += row[a] * row[b]
            row[0], row[1], row[2] = 0.0, 1.0, sx
            for a in range(3):
                atb[a] += row[a] * ey
                for b in range(3):
                    ata[a, b] += row[a] * row[b]
    return ata, atb, c


@numba.njit(cache=True)
def _icp_pass(t0, pts_b, nb_all, index_a, pts_a, na, ox, oy, res, iters, gate_first, gate_last):  # pragma: no cover - compiled
    """One pass of the shrinking-gate ICP (`IcpRefiner._one_pass`), all of it
    compiled: per iteration the Python version spent more in small numpy calls
    (moving the points, gathering rows, composing) than in the matching itself.
    Returns (t, fraction matched in the last iteration that matched)."""
    t = t0.copy()
    n = pts_b.shape[0]
    frac = 0.0
    moved = np.empty((n, 2))
    nb = np.empty((n, 2))
    for k in range(iters):
        gate = res * (gate_first + (gate_last - gate_first) * min(1.0, k / max(1, iters // 2)))
        c, s = np.cos(t[2]), np.sin(t[2])
        for i in range(n):
            x, y = pts_b[i, 0], pts_b[i, 1]
            moved[i, 0] = x * c - y * s + t[0]
            moved[i, 1] = x * s + y * c + t[1]
            bx, by = nb_all[i, 0], nb_all[i, 1]
            nb[i, 0] = bx * c - by * s
            nb[i, 1] = bx * s + by * c
        j = _nearest_compatible(moved, nb, gate, index_a, pts_a, na, ox, oy, res)
        m = 0
        for i in range(n):
            if j[i] >= 0:
                m += 1
        if m < 6:
            break
        frac = m / n
        src = np.empty((m, 2))
        dst = np.empty((m, 2))
        nrm = np.empty((m, 2))
        r = 0
        for i in range(n):
            if j[i] >= 0:
                src[r, 0], src[r, 1] = moved[i, 0], moved[i, 1]
                dst[r, 0], dst[r, 1] = pts_a[j[i], 0], pts_a[j[i], 1]
                nrm[r, 0], nrm[r, 1] = na[j[i], 0], na[j[i], 1]
                r += 1
        ata, atb, cen = _normal_equations(src, dst, nrm)
        for a in range(3):
            ata[a, a] += 1e-9
        x = np.linalg.solve(ata, atb)
        # the step rotates about the points' centroid
        cs, sn = np.cos(x[2]), np.sin(x[2])
        sx = cen[0] + x[0] - (cs * cen[0] - sn * cen[1])
        sy = cen[1] + x[1] - (sn * cen[0] + cs * cen[1])
        # t = step o t
        tx = cs * t[0] - sn * t[1] + sx
        ty = sn * t[0] + cs * t[1] + sy
        t[0], t[1] = tx, ty
        t[2] = (x[2] + t[2] + np.pi) % (2.0 * np.pi) - np.pi
        if abs(x[2]) < 1e-6 and np.hypot(sx, sy) < 1e-4 * res and k > iters // 2:
            break
    t[2] = (t[2] + np.pi) % (2.0 * np.pi) - np.pi
    return t, frac


def surface_normals(occ: np.ndarray, free: np.ndarray, sigma_cells: float = 1.5) -> np.ndarray:
    """Per occupied cell (in np.nonzero order), the unit direction towards the
    free space it was seen from; (0, 0) where both sides or none are free."""
    import cv2

    f = cv2.GaussianBlur(free.astype(np.float32), (0, 0), sigma_cells)
    gy, gx = np.gradient(f)
    iy, ix = nonzero_cells(occ)
    g = np.stack([gx[iy, ix], gy[iy, ix]], axis=1).astype(np.float64)
    mag = np.linalg.norm(g, axis=1)
    out = np.zeros_like(g)
    ok = mag > 0.02
    out[ok] = g[ok] / mag[ok, None]
    return out


class IcpRefiner:
    """Point-to-plane ICP of B's occupied cells onto A's, with a shrinking gate
    and surface-side compatibility: a robot map holds wall surfaces, and the two
    faces of one wall (a wall thickness apart) must not be matched together.
    """

    def __init__(self, occ_a: np.ndarray, grid_a_origin: tuple[float, float], occ_pts_b: np.ndarray, resolution_m: float, normals_a: np.ndarray | None = None, normals_b: np.ndarray | None = None, max_points: int = 2500) -> None:
        self._res = resolution_m
        iy, ix = nonzero_cells(occ_a)
        self._origin = (float(grid_a_origin[0]), float(grid_a_origin[1]))
        self._pts_a = (np.stack([ix, iy], axis=1) + 0.5) * resolution_m + np.asarray(grid_a_origin, dtype=np.float64)
        # int32: half the memory the nearest-cell search's window walks through
        self._index_a = np.full(occ_a.shape, -1, np.int32)
        self._index_a[iy, ix] = np.arange(iy.size)
        na = normals_a if normals_a is not None else np.zeros_like(self._pts_a)
        self._na = np.ascontiguousarray(na, dtype=np.float64)
        self._all_pts_b = occ_pts_b
        self._all_nb = normals_b if normals_b is not None else np.zeros_like(occ_pts_b)
        self._use_b_points(max_points)

    def _use_b_points(self, max_points: int) -> None:
        occ_pts_b, nb = self._all_pts_b, self._all_nb
        if len(occ_pts_b) > max_points:
            # a fixed stride, not random: the same map always refines the same way
            stride = int(np.ceil(len(occ_pts_b) / max_points))
            occ_pts_b, nb = occ_pts_b[::stride], nb[::stride]
        self._pts_b = occ_pts_b
        self._nb = np.asarray(nb, dtype=np.float64)

    def with_max_points(self, max_points: int) -> "IcpRefiner":
        """The same refiner on at most `max_points` of B's points, sharing A's
        arrays (building them again is most of a refiner's set-up)."""
        other = copy.copy(self)
        other._use_b_points(max_points)
        return other

    def refine(self, t0: np.ndarray, iters: int = 14, gate_cells: tuple[float, float] = (3.0, 1.0), passes: int = 2) -> tuple[np.ndarray, float]:
        """Refine `t0` (B -> A), `passes` times over the shrinking-gate schedule
        (a restart re-admits correspondences the first pass gated out too early;
        measured on the benchmark: it halves the pairs that miss 1 deg / 5 cm).

        Returns:
            (transform, fraction of B's points matched within the final gate).
        """
        t = np.asarray(t0, dtype=np.float64)
        frac = 0.0
        for k in range(max(1, passes)):
            # early passes on a third of the points: they only need the basin
            stride = 3 if k < passes - 1 else 1
            t, frac = self._one_pass(t, iters, gate_cells, stride)
        return t, frac

    def _one_pass(self, t0: np.ndarray, iters: int, gate_cells: tuple[float, float], stride: int = 1) -> tuple[np.ndarray, float]:
        t = np.asarray(t0, dtype=np.float64).copy()
        if len(self._pts_a) == 0 or len(self._pts_b[::stride]) < 3:
            return t, 0.0
        pts_b = np.ascontiguousarray(self._pts_b[::stride], dtype=np.float64)
        nb = np.ascontiguousarray(self._nb[::stride], dtype=np.float64)
        t, frac = _icp_pass(t, pts_b, nb, self._index_a, self._pts_a, self._na, self._origin[0], self._origin[1],
                            float(self._res), int(iters), float(gate_cells[0]), float(gate_cells[1]))
        return t, float(frac)
