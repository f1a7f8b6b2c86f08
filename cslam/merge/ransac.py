"""RANSAC for a rigid 2-D transform (rotation + translation, no scale).

Minimal samples are two correspondences; pairs whose point distance differs
between the maps by more than twice the inlier threshold are skipped (a rigid
motion keeps distances). Hypotheses are scored in batches with numpy, and the
winner is refitted on its inliers.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cslam.merge import transform as tf


@dataclass(frozen=True)
class RansacResult:
    transform: np.ndarray  # (3,) src -> dst
    inliers: np.ndarray  # bool [N]

    @property
    def n_inliers(self) -> int:
        return int(np.count_nonzero(self.inliers))


def ransac_rigid(
    src: np.ndarray,
    dst: np.ndarray,
    thresh_m: float,
    rng: np.random.Generator,
    *,
    iterations: int = 400,
    min_inliers: int = 4,
) -> RansacResult | None:
    """Robust rigid fit of `dst ~ R src + t`.

    Args:
        src, dst: matched points [N, 2] in metres.
        thresh_m: inlier distance threshold in metres.
        rng: the caller's seeded generator.
        iterations: number of two-point samples.
        min_inliers: fewer inliers than this means no result.

    Returns:
        The best transform and its inlier mask, or None.
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    n = len(src)
    if n < max(2, min_inliers):
        return None
    i = rng.integers(0, n, iterations)
    j = rng.integers(0, n, iterations)
    ds = src[j] - src[i]
    dd = dst[j] - dst[i]
    ls, ld = np.linalg.norm(ds, axis=1), np.linalg.norm(dd, axis=1)
    ok = (i != j) & (ls > 4 * thresh_m) & (np.abs(ls - ld) < 2 * thresh_m)
    if not ok.any():
        return None
    i, j, ds, dd = i[ok], j[ok], ds[ok], dd[ok]
    yaw = np.arctan2(dd[:, 1], dd[:, 0]) - np.arctan2(ds[:, 1], ds[:, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    mid_s = 0.5 * (src[i] + src[j])
    mid_d = 0.5 * (dst[i] + dst[j])
    tx = mid_d[:, 0] - (c * mid_s[:, 0] - s * mid_s[:, 1])
    ty = mid_d[:, 1] - (s * mid_s[:, 0] + c * mid_s[:, 1])
    # [H, N] residuals of every hypothesis on every correspondence
    px = c[:, None] * src[None, :, 0] - s[:, None] * src[None, :, 1] + tx[:, None]
    py = s[:, None] * src[None, :, 0] + c[:, None] * src[None, :, 1] + ty[:, None]
    err2 = (px - dst[None, :, 0]) ** 2 + (py - dst[None, :, 1]) ** 2
    counts = (err2 < thresh_m**2).sum(axis=1)
    best = int(np.argmax(counts))
    inliers = err2[best] < thresh_m**2
    if np.count_nonzero(inliers) < min_inliers:
        return None
    t = np.array([tx[best], ty[best], yaw[best]])
    for _ in range(2):  # refit on inliers, then re-collect them
        t = tf.fit_rigid(src[inliers], dst[inliers])
        inliers = np.linalg.norm(tf.apply(t, src) - dst, axis=1) < thresh_m
        if np.count_nonzero(inliers) < min_inliers:
            return None
    t[2] = float(tf.wrap_angle(t[2]))
    return RansacResult(t, inliers)
