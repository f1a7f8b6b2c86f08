"""Rigid 2-D transforms as (dx, dy, dyaw): p_out = R(dyaw) p + (dx, dy)."""

from __future__ import annotations

import numpy as np


def wrap_angle(a: float | np.ndarray) -> float | np.ndarray:
    """Wrap to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def rot(yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


def apply(t: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply transform `t` (3,) to points [..., 2]."""
    return np.asarray(pts, dtype=np.float64) @ rot(t[2]).T + t[:2]


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a o b: first b, then a."""
    xy = rot(a[2]) @ b[:2] + a[:2]
    return np.array([xy[0], xy[1], float(wrap_angle(a[2] + b[2]))])


def invert(t: np.ndarray) -> np.ndarray:
    r = rot(t[2])
    xy = -r.T @ t[:2]
    return np.array([xy[0], xy[1], float(wrap_angle(-t[2]))])


def fit_rigid(src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Least-squares rigid transform taking `src` [N,2] onto `dst` [N,2] (2-D Kabsch).

    Raises:
        ValueError: fewer than 2 points.
    """
    if len(src) < 2:
        raise ValueError("fit_rigid needs at least 2 point pairs")
    w = np.ones(len(src)) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    cs = w @ src
    cd = w @ dst
    s = src - cs
    d = dst - cd
    sxx = w @ (s[:, 0] * d[:, 0] + s[:, 1] * d[:, 1])
    sxy = w @ (s[:, 0] * d[:, 1] - s[:, 1] * d[:, 0])
    yaw = float(np.arctan2(sxy, sxx))
    xy = cd - rot(yaw) @ cs
    return np.array([xy[0], xy[1], yaw])


def error(est: np.ndarray, true: np.ndarray, at_xy: np.ndarray) -> tuple[float, float]:
    """(rotation error rad, translation error m at point `at_xy` of the source frame)."""
    drot = abs(float(wrap_angle(est[2] - true[2])))
    dtrans = float(np.linalg.norm(apply(est, at_xy) - apply(true, at_xy)))
    return drot, dtrans
