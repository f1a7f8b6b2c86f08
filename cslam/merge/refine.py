"""Sub-cell refinement of a merge hypothesis on the occupied cells.

`IcpRefiner`: point-to-plane ICP with surface-side compatibility and a
shrinking correspondence gate (3 cells down to 1). A Gauss-Newton fit to a
smoothed occupancy field was tried first and dropped: robot maps hold wall
surfaces, not whole walls, and the smooth field pulls a surface onto the
other face of a thick wall (it measured 2-3x worse than this ICP).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from cslam.merge import transform as tf


def surface_normals(occ: np.ndarray, free: np.ndarray, sigma_cells: float = 1.5) -> np.ndarray:
    """Per occupied cell (in np.nonzero order), the unit direction towards the
    free space it was seen from; (0, 0) where both sides or none are free."""
    import cv2

    f = cv2.GaussianBlur(free.astype(np.float32), (0, 0), sigma_cells)
    gy, gx = np.gradient(f)
    iy, ix = np.nonzero(occ)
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
        iy, ix = np.nonzero(occ_a)
        self._pts_a = (np.stack([ix, iy], axis=1) + 0.5) * resolution_m + np.asarray(grid_a_origin, dtype=np.float64)
        self._tree = cKDTree(self._pts_a) if len(self._pts_a) else None
        na = normals_a if normals_a is not None else np.zeros_like(self._pts_a)
        self._na = np.vstack([na, np.zeros((1, 2))])  # row len(A) = "no neighbour"
        self._na_none = np.abs(self._na).sum(axis=1) == 0
        nb = normals_b if normals_b is not None else np.zeros_like(occ_pts_b)
        if len(occ_pts_b) > max_points:
            # a fixed stride, not random: the same map always refines the same way
            stride = int(np.ceil(len(occ_pts_b) / max_points))
            occ_pts_b, nb = occ_pts_b[::stride], nb[::stride]
        self._pts_b = occ_pts_b
        self._nb = nb
        self._nb_none = np.abs(nb).sum(axis=1) == 0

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

    def _match(self, moved: np.ndarray, nb: np.ndarray, gate: float, stride: int) -> tuple[np.ndarray, np.ndarray]:
        """Rows of `moved` with a compatible A point within `gate` (nearest of 3), and its index."""
        _, idx = self._tree.query(moved, k=3, distance_upper_bound=gate)  # missing -> len(A)
        na = self._na[idx]  # [N, 3, 2]
        dots = na[..., 0] * nb[:, None, 0] + na[..., 1] * nb[:, None, 1]
        ok = (idx < len(self._pts_a)) & ((dots > 0.3) | self._na_none[idx] | self._nb_none[::stride, None])
        has = ok.any(axis=1)
        rows = np.nonzero(has)[0]
        return rows, idx[rows, ok[rows].argmax(axis=1)]

    def _one_pass(self, t0: np.ndarray, iters: int, gate_cells: tuple[float, float], stride: int = 1) -> tuple[np.ndarray, float]:
        t = np.asarray(t0, dtype=np.float64).copy()
        pts_b, nb_all = self._pts_b[::stride], self._nb[::stride]
        if self._tree is None or len(pts_b) < 3:
            return t, 0.0
        frac = 0.0
        for k in range(iters):
            gate = self._res * (gate_cells[0] + (gate_cells[1] - gate_cells[0]) * min(1.0, k / max(1, iters // 2)))
            moved = tf.apply(t, pts_b)
            nb = nb_all @ tf.rot(t[2]).T
            rows, j = self._match(moved, nb, gate, stride)
            if len(rows) < 6:
                break
            src = moved[rows]
            dst = self._pts_a[j]
            normal = self._na[j]
            plane = np.abs(normal).sum(axis=1) > 0
            frac = len(rows) / len(moved)
            # point-to-plane rows where A has a normal, point-to-point (x and y) elsewhere
            c = src.mean(axis=0)
            sc = src - c
            n_p = normal[plane]
            a_rows = [np.column_stack([n_p, -n_p[:, 0] * sc[plane, 1] + n_p[:, 1] * sc[plane, 0]])]
            b_rows = [np.einsum("nd,nd->n", n_p, dst[plane] - src[plane])]
            q = ~plane
            if q.any():
                ones, zeros = np.ones(q.sum()), np.zeros(q.sum())
                a_rows += [np.column_stack([ones, zeros, -sc[q, 1]]), np.column_stack([zeros, ones, sc[q, 0]])]
                b_rows += [dst[q, 0] - src[q, 0], dst[q, 1] - src[q, 1]]
            a_mat = np.concatenate(a_rows)
            b_vec = np.concatenate(b_rows)
            x = np.linalg.solve(a_mat.T @ a_mat + np.eye(3) * 1e-9, a_mat.T @ b_vec)
            # the step rotates about the points' centroid c
            step_xy = c + x[:2] - tf.rot(x[2]) @ c
            step = np.array([step_xy[0], step_xy[1], x[2]])
            t = tf.compose(step, t)
            if abs(step[2]) < 1e-6 and np.hypot(step[0], step[1]) < 1e-4 * self._res and k > iters // 2:
                break
        t[2] = float(tf.wrap_angle(t[2]))
        return t, frac
