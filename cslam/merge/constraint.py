"""How well the agreeing walls of an overlap pin down the rigid transform.

A count of agreeing wall cells says nothing about geometry: 150 cells of one
straight corridor leave the slide along it free, 80 cells of an L-corner fix
every direction. Here each agreeing wall cell of B contributes the point-to-line
information of its local wall direction (the normalised structure tensor S of
B's walls: a straight wall gives n n^T, a corner or a post spreads over both
axes; each cell weighs one unit), and the 3x3 information matrix of the rigid
transform is

    H = sum_i [S_i, S_i m_i / L; m_i^T S_i / L, m_i^T S_i m_i / L^2],
    m_i = perp(p_i - c)  (cell i's lever arm about the agreeing cells' centroid c),

with the rotation expressed in metres at lever arm L, by default the agreeing
cells' own RMS radius about c: then the shape of the walls decides, not their
extent, and H is unchanged by turning or moving the pair. Its smallest
eigenvalue is the number of wall cells behind the worst-constrained direction:
about 0 along a corridor, 15 for an L-corner of two 40-cell walls. The same
eigenvalue test detects degeneracy in scan matching (Zhang, Kaess and Singh,
ICRA 2016). A fixed L of 2.86 m (1 deg weighs as 5 cm, the success box) was
tried first: it makes rotation the weak direction of every small overlap
(a 5 m room's crops: 0.07-0.5 m) and says more about size than shape.
"""

from __future__ import annotations

import cv2
import numba
import numpy as np

from cslam.maps import nonzero_cells


def wall_tensors(occ: np.ndarray, sigma_cells: float = 1.0, rho_cells: float = 2.0) -> np.ndarray:
    """Per occupied cell (np.nonzero order) the local wall-direction tensor.

    Args:
        occ: occupied mask.
        sigma_cells: blur before the gradients (rastered walls are stair-cased).
        rho_cells: integration scale of the tensor (a thick wall's interior
            takes its faces' direction).

    Returns:
        [K, 3] rows (Sxx, Sxy, Syy) with trace 1 in map axes (x = column,
        y = row); rows of zeros where there is no gradient at all.
    """
    img = cv2.GaussianBlur(occ.astype(np.float32), (0, 0), sigma_cells)
    gx = cv2.Sobel(img, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(img, cv2.CV_32F, 0, 1, ksize=3)
    sxx = cv2.GaussianBlur(gx * gx, (0, 0), rho_cells)
    sxy = cv2.GaussianBlur(gx * gy, (0, 0), rho_cells)
    syy = cv2.GaussianBlur(gy * gy, (0, 0), rho_cells)
    iy, ix = nonzero_cells(occ)
    out = np.stack([sxx[iy, ix], sxy[iy, ix], syy[iy, ix]], axis=1).astype(np.float64)
    tr = out[:, 0] + out[:, 2]
    ok = tr > 1e-12
    out[ok] /= tr[ok, None]
    out[~ok] = 0.0
    return out


@numba.njit(cache=True)
def _information(pts_b, tens_b, code_a, ox, oy, res, c, s, tx, ty, lever):  # pragma: no cover - compiled
    """(H, agreeing cell count) for B's wall cells moved by (c, s, tx, ty) that
    agree with A's walls as the verifier counts them (A code >= 2: on or next to one)."""

    ny, nx = code_a.shape
    n = pts_b.shape[0]
    moved = np.empty((n, 2))
    hit = np.zeros(n, np.bool_)
    cx = 0.0
    cy = 0.0
    k = 0
    for i in range(n):
        x = pts_b[i, 0] * c - pts_b[i, 1] * s + tx
        y = pts_b[i, 0] * s + pts_b[i, 1] * c + ty
        ix = int(np.floor((x - ox) / res))
        iy = int(np.floor((y - oy) / res))
        if ix < 0 or ix >= nx or iy < 0 or iy >= ny or code_a[iy, ix] < 2:
            continue
        moved[i, 0], moved[i, 1] = x, y
        hit[i] = True
        cx += x
        cy += y
        k += 1
    h = np.zeros((3, 3))
    if k == 0:
        return h, 0
    cx /= k
    cy /= k
    if lever <= 0.0:  # the agreeing walls' own RMS radius: shape, not size, decides
        r2 = 0.0
        for i in range(n):
            if hit[i]:
                r2 += (moved[i, 0] - cx) ** 2 + (moved[i, 1] - cy) ** 2
        lever = max(np.sqrt(r2 / k), 0.5 * res)
    for i in range(n):
        if not hit[i]:
            continue
        # the tensor turned into A's frame: R S R^T
        a, b, d = tens_b[i, 0], tens_b[i, 1], tens_b[i, 2]
        r00 = c * c * a - 2 * c * s * b + s * s * d
        r01 = c * s * (a - d) + (c * c - s * s) * b
        r11 = s * s * a + 2 * c * s * b + c * c * d
        mx = -(moved[i, 1] - cy) / lever
        my = (moved[i, 0] - cx) / lever
        smx = r00 * mx + r01 * my
        smy = r01 * mx + r11 * my
        h[0, 0] += r00
        h[0, 1] += r01
        h[1, 1] += r11
        h[0, 2] += smx
        h[1, 2] += smy
        h[2, 2] += mx * smx + my * smy
    h[1, 0] = h[0, 1]
    h[2, 0] = h[0, 2]
    h[2, 1] = h[1, 2]
    return h, k


def information(pts_b: np.ndarray, tens_b: np.ndarray, code_a: np.ndarray, origin_a: tuple[float, float], res_m: float, t: np.ndarray, lever_m: float = 0.0) -> tuple[np.ndarray, int]:
    """The information matrix of transform `t` (B -> A) from B's agreeing walls.

    Args:
        pts_b: [K, 2] B's occupied cell centres (B's frame).
        tens_b: [K, 3] their wall tensors (`wall_tensors`).
        code_a: A's cell classes (`verify`: >= 2 on or next to a wall).
        origin_a, res_m: A's grid origin and resolution.
        t: (dx, dy, dyaw).
        lever_m: metres at which a rotation is measured; <= 0: the agreeing
            cells' RMS radius about their centroid.

    Returns:
        (H [3, 3] over (x m, y m, yaw as metres at the lever arm), agreeing
        cells); H is zero when no wall cell agrees.
    """
    t = np.asarray(t, dtype=np.float64)
    return _information(
        pts_b, tens_b, code_a, float(origin_a[0]), float(origin_a[1]), float(res_m),
        float(np.cos(t[2])), float(np.sin(t[2])), float(t[0]), float(t[1]), float(lever_m),
    )


def weakest(h: np.ndarray) -> float:
    """Smallest eigenvalue of an information matrix: the cell count behind its worst direction."""
    return float(np.linalg.eigvalsh(h)[0])
