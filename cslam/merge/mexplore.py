"""The m-explore (multirobot_map_merge) baseline, as its estimator works:
the raw OccupancyGrid bytes as an image, AKAZE features where the installed
OpenCV has them (else ORB, m-explore's other option), best-of-2 nearest
matching (match_conf 0.3, i.e. ratio 0.7, both directions), partial-affine
RANSAC with cv2.estimateAffinePartial2D, and confidence
inliers / (8 + 0.3 * matches), accepted at >= 1.0 (its default
estimation_confidence). The similarity's scale is dropped to report a rigid
transform."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cslam.maps import OccupancyMap
from cslam.merge import features, render

CONFIDENCE_THRESHOLD = 1.0
MATCH_CONF = 0.3
MIN_MATCHES = 6  # cv::detail matchers give up below num_matches_thresh1 = 6


@dataclass(frozen=True)
class MexploreEstimate:
    transform: np.ndarray | None  # (3,) B -> A in metres, or None
    confidence: float
    n_matches: int
    n_inliers: int
    scale: float


def _finder() -> tuple[cv2.Feature2D, str]:
    if features.available("akaze"):
        return cv2.AKAZE_create(), "akaze"
    return cv2.ORB_create(), "orb"


def estimate(grid_a: OccupancyMap, grid_b: OccupancyMap) -> MexploreEstimate:
    """m-explore's transform estimate of B into A's frame (same resolution)."""
    finder, _ = _finder()
    kpa, da = finder.detectAndCompute(render.mexplore_image(grid_a), None)
    kpb, db = finder.detectAndCompute(render.mexplore_image(grid_b), None)
    none = MexploreEstimate(None, 0.0, 0, 0, 1.0)
    if da is None or db is None or len(kpa) < 2 or len(kpb) < 2:
        return none
    bf = cv2.BFMatcher(cv2.NORM_HAMMING)
    pairs: set[tuple[int, int]] = set()
    for q, t, flip in ((db, da, False), (da, db, True)):
        for m in bf.knnMatch(q, t, k=2):
            if len(m) == 2 and m[0].distance < (1.0 - MATCH_CONF) * m[1].distance:
                pairs.add((m[0].trainIdx, m[0].queryIdx) if flip else (m[0].queryIdx, m[0].trainIdx))
    if len(pairs) < MIN_MATCHES:
        return MexploreEstimate(None, 0.0, len(pairs), 0, 1.0)
    ib, ia = (np.array(v) for v in zip(*sorted(pairs)))
    src = np.array([kpb[k].pt for k in ib], np.float32)
    dst = np.array([kpa[k].pt for k in ia], np.float32)
    h, mask = cv2.estimateAffinePartial2D(src, dst, method=cv2.RANSAC)
    if h is None:
        return MexploreEstimate(None, 0.0, len(pairs), 0, 1.0)
    n_in = int(mask.sum())
    conf = n_in / (8.0 + 0.3 * len(pairs))
    scale = float(np.hypot(h[0, 0], h[1, 0]))
    yaw = float(np.arctan2(h[1, 0], h[0, 0]))
    # image pixel (ix, iy) with centre at integer -> metres: x = origin + (ix + 0.5) res
    res = grid_a.resolution_m
    c, s = np.cos(yaw), np.sin(yaw)
    r = np.array([[c, -s], [s, c]])
    oa, ob = np.asarray(grid_a.origin_xy), np.asarray(grid_b.origin_xy)
    # p_A_px = H p_B_px; with the scale dropped: x_A = R x_B + t
    t_px = h[:, 2]
    xy = oa + res * (t_px + 0.5 - r @ np.array([0.5, 0.5])) - r @ ob
    return MexploreEstimate(np.array([xy[0], xy[1], yaw]), conf, len(pairs), n_in, scale)
