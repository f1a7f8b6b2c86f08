"""A pose for every laser reading, from the filter's poses at the processed ones.

GMapping updates only when the robot has moved enough; a TUM trajectory (one row
per reading of the input) fills the readings in between with the odometry: each
takes the pose of the processed reading nearest to it in time, composed with the
odometry between the two (forward from the one before, backward from the one
after). Why the nearest and not always the one before: odometry error grows with
the distance travelled since the anchor, so a reading just before a processed
one is better placed from that one. On fr079 (30 particles, seed 1) the relation
error goes from 0.062 to 0.055 m and its largest from 0.46 to 0.30 m (BENCHMARKS.md).
"""

from __future__ import annotations

import numpy as np

from cslam.metrics import compose, inverse


def poses_at_readings(
    odom_all: np.ndarray,
    processed_idx: np.ndarray,
    poses_processed: np.ndarray,
    t_all: np.ndarray | None = None,
) -> np.ndarray:
    """Fill in a pose for every reading.

    Args:
        odom_all: [N, 3] odometry pose of every reading.
        processed_idx: [K] increasing indices into `odom_all` of the processed readings.
        poses_processed: [K, 3] the filter's poses at those readings (map frame).
        t_all: [N] time stamps of the readings, to find the nearest processed one;
            None: nearest by index. A tie goes to the processed reading before.

    Returns:
        [N, 3] poses in the map frame: the processed readings' own, the others
        the nearest processed pose composed with the odometry in between.

    Raises:
        ValueError: on mismatched lengths or unsorted indices.
    """
    odom_all = np.asarray(odom_all, dtype=np.float64)
    idx = np.asarray(processed_idx, dtype=np.int64)
    poses_processed = np.asarray(poses_processed, dtype=np.float64)
    if idx.shape[0] != poses_processed.shape[0]:
        raise ValueError("poses_at_readings: processed_idx and poses_processed differ in length")
    n = len(odom_all)
    if n == 0:
        return np.zeros((0, 3))
    if idx.size == 0:
        raise ValueError("poses_at_readings: no processed reading to anchor the trajectory")
    if np.any(np.diff(idx) <= 0) or idx[0] < 0 or idx[-1] >= n:
        raise ValueError("poses_at_readings: processed_idx must be increasing and within range")
    tt = np.arange(n, dtype=np.float64) if t_all is None else np.asarray(t_all, dtype=np.float64)
    if tt.shape != (n,):
        raise ValueError(f"poses_at_readings: t_all must hold one time per reading ({n}), got {tt.shape}")
    # For each reading, the processed reading it hangs off: the nearer of the last one
    # at or before it and the first one after it.
    i = np.arange(n)
    before = np.searchsorted(idx, i, side="right") - 1
    after = np.minimum(before + 1, len(idx) - 1)
    before_c = np.maximum(before, 0)
    take_after = (before < 0) | ((after > before) & (tt[idx[after]] - tt < tt - tt[idx[before_c]]))
    anchor = np.where(take_after, after, before_c)
    a_odom = odom_all[idx[anchor]]
    a_pose = poses_processed[anchor]
    delta = compose(inverse(a_odom), odom_all)
    return compose(a_pose, delta)
