"""Odometry motion model with GMapping's four noise terms, vectorised over particles.

The odometry increment between two readings, expressed in the frame of the older
odometry pose, is perturbed per particle with independent Gaussians:

    dx'     = dx     + N(0, srr*|dx| + str*|dth| + sxy*|dy|)
    dy'     = dy     + N(0, srr*|dy| + str*|dth| + sxy*|dx|)
    dth'    = dth    + N(0, stt*|dth| + srt*sqrt(dx^2 + dy^2))

with sxy = 0.3 * srr (GMapping's choice), and composed onto each particle's pose.
The arguments of N are standard deviations.
"""

from __future__ import annotations

import numpy as np

from cslam.config import MotionConfig


def wrap(a: np.ndarray | float) -> np.ndarray | float:
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a (+) b for poses (..., 3): b expressed in a's frame, put in a's parent frame."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    out = np.empty(np.broadcast(a, b).shape)
    out[..., 0] = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    out[..., 1] = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    out[..., 2] = wrap(a[..., 2] + b[..., 2])
    return out


def relative(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a^-1 (+) b: pose b expressed in the frame of pose a (..., 3)."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx = b[..., 0] - a[..., 0]
    dy = b[..., 1] - a[..., 1]
    out = np.empty(np.broadcast(a, b).shape)
    out[..., 0] = c * dx + s * dy
    out[..., 1] = -s * dx + c * dy
    out[..., 2] = wrap(b[..., 2] - a[..., 2])
    return out


class OdometryMotionModel:
    """Samples particle poses after an odometry increment.

    Args:
        config: the four noise terms.
        rng: the model's own generator.
    """

    def __init__(self, config: MotionConfig, rng: np.random.Generator) -> None:
        self.config = config
        self.rng = rng

    def noise_std(self, delta: np.ndarray) -> np.ndarray:
        """Std of (dx, dy, dth) for an increment `delta` (3,) in the old odometry frame."""
        c = self.config
        dx, dy, dth = np.abs(np.asarray(delta, dtype=np.float64))
        sxy = 0.3 * c.srr
        return np.array(
            [
                c.srr * dx + c.str * dth + sxy * dy,
                c.srr * dy + c.str * dth + sxy * dx,
                c.stt * dth + c.srt * np.hypot(dx, dy),
            ]
        )

    def sample(self, poses: np.ndarray, odom_old: np.ndarray, odom_new: np.ndarray) -> np.ndarray:
        """Move every particle by the odometry increment plus noise.

        Args:
            poses: (N, 3) particle poses.
            odom_old, odom_new: (3,) consecutive odometry poses.
        Returns:
            (N, 3) new poses (a new array).
        """
        delta = relative(np.asarray(odom_old, float), np.asarray(odom_new, float))
        std = self.noise_std(delta)
        n = poses.shape[0]
        noisy = delta[None, :] + self.rng.standard_normal((n, 3)) * std[None, :]
        return compose(poses, noisy)
