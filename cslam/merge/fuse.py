"""Fusion of aligned maps in log-odds, in the frame of a reference map.

Independent evidence adds in log-odds, so a cell free in one map and occupied
in the other ends up with the sum (a cell-wise max would let one spurious hit
win). A cell no map has seen stays exactly 0 (unknown): each map is sampled
with nearest-neighbour lookup, never interpolated into its unknown border.
"""

from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np

from cslam.maps import OccupancyMap
from cslam.merge import transform as tf

L_CLAMP = 50.0


def fuse(grids: Sequence[OccupancyMap], to_reference: Sequence[np.ndarray | None], reference: int) -> OccupancyMap:
    """Sum the log-odds of `grids` in the reference map's frame.

    Args:
        grids: maps of one resolution.
        to_reference: per map, the transform (3,) from its frame into the
            reference's frame, or None to leave the map out.
        reference: index of the reference map; the output grid is aligned
            with its cells (same resolution, origin shifted by whole cells).

    Returns:
        The fused map, covering every included map.

    Raises:
        ValueError: mixed resolutions, or the reference left out.
    """
    ref = grids[reference]
    res = ref.resolution_m
    if to_reference[reference] is None:
        raise ValueError("fuse: the reference map must be included")
    corners = []
    for g, t in zip(grids, to_reference):
        if t is None:
            continue
        if abs(g.resolution_m - res) > 1e-9 * res:
            raise ValueError("fuse: maps must share one resolution (resample first)")
        ny, nx = g.shape
        c = np.array([[0, 0], [nx, 0], [nx, ny], [0, ny]], float) * res + g.origin_xy
        corners.append(tf.apply(t, c))
    pts = np.concatenate(corners)
    ref_o = np.asarray(ref.origin_xy)
    # a whole-cell tolerance so float noise on an exact cell edge adds no cell
    lo_cells = np.floor((pts.min(axis=0) - ref_o) / res + 1e-6).astype(int)
    hi_cells = np.ceil((pts.max(axis=0) - ref_o) / res - 1e-6).astype(int)
    origin = ref_o + lo_cells * res
    nx, ny = (hi_cells - lo_cells).tolist()
    total = np.zeros((ny, nx), np.float32)
    iy, ix = np.mgrid[0:ny, 0:nx]
    centres = np.stack([ix, iy], axis=-1).reshape(-1, 2).astype(np.float64)
    centres = (centres + 0.5) * res + origin
    for g, t in zip(grids, to_reference):
        if t is None:
            continue
        local = tf.apply(tf.invert(t), centres)
        # cv2 index coordinates: pixel centres at integers
        q = ((local - np.asarray(g.origin_xy)) / res - 0.5).astype(np.float32)
        map_x = q[:, 0].reshape(ny, nx)
        map_y = q[:, 1].reshape(ny, nx)
        total += cv2.remap(g.log_odds, map_x, map_y, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    np.clip(total, -L_CLAMP, L_CLAMP, out=total)
    return OccupancyMap(total, res, (float(origin[0]), float(origin[1])))
