"""A pose for every laser reading, from the filter's poses at the processed ones.

GMapping updates only when the robot has moved enough; a TUM trajectory (one row
per reading of the input) fills the readings in between by composing the last
processed pose with the odometry travelled since.
"""

from __future__ import annotations

import numpy as np

from cslam.metrics import compose, inverse


def poses_at_readings(
    odom_all: np.ndarray,
    processed_idx: np.ndarray,
    poses_processed: np.ndarray,
) -> np.ndarray:
    """Fill in a pose for every reading.

    Args:
        odom_all: [N, 3] odometry pose of every reading.
        processed_idx: [K] increasing indices into `odom_all` of the processed readings.
        poses_processed: [K, 3] the filter's poses at those readings (map frame).

    Returns:
        [N, 3] poses in the map frame. Readings before the first processed one
        are expressed relative to it through odometry as well.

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
    # For each reading, the processed reading it hangs off: the last one at or before it
    # (or the first one, for readings before any processed reading).
    anchor = np.searchsorted(idx, np.arange(n), side="right") - 1
    anchor = np.clip(anchor, 0, len(idx) - 1)
    a_odom = odom_all[idx[anchor]]
    a_pose = poses_processed[anchor]
    delta = compose(inverse(a_odom), odom_all)
    return compose(a_pose, delta)
