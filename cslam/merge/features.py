"""Grid features (OpenCV ORB, SIFT, AKAZE where the installed cv2 has it) and
descriptor matching with Lowe's ratio test and a mutual (cross) check.

Keypoints come back as cell-centre coordinates (ix, iy) of the image, so
`grid.centres_of(pts)` puts them in the map frame in metres.
"""

from __future__ import annotations

import cv2
import numpy as np

KINDS = ("orb", "sift", "akaze")


def available(kind: str) -> bool:
    """Whether the installed OpenCV has the detector (OpenCV 5 moved AKAZE to contrib)."""
    return {"orb": hasattr(cv2, "ORB_create"), "sift": hasattr(cv2, "SIFT_create"), "akaze": hasattr(cv2, "AKAZE_create")}.get(kind, False)


def _detector(kind: str, max_features: int) -> cv2.Feature2D:
    if not available(kind):
        raise ValueError(f"feature kind {kind!r} is not available in this OpenCV ({cv2.__version__}); have {[k for k in KINDS if available(k)]}")
    if kind == "orb":
        return cv2.ORB_create(nfeatures=max_features, scaleFactor=1.2, nlevels=4, edgeThreshold=15, patchSize=15, fastThreshold=10)
    if kind == "sift":
        return cv2.SIFT_create(nfeatures=max_features)
    return cv2.AKAZE_create()


def detect(image: np.ndarray, kind: str = "orb", max_features: int = 1000) -> tuple[np.ndarray, np.ndarray | None]:
    """Keypoints (ix, iy) float [N, 2] and descriptors of a uint8 image.

    Raises:
        ValueError: an unknown or unavailable `kind`.
    """
    kps, desc = _detector(kind, max_features).detectAndCompute(image, None)
    pts = np.array([k.pt for k in kps], dtype=np.float64).reshape(-1, 2)
    return pts, desc


def match(desc_a: np.ndarray | None, desc_b: np.ndarray | None, kind: str = "orb", ratio: float = 0.8, cross_check: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Indices (ia, ib) of matches passing the ratio test (and, with
    `cross_check`, best in both directions)."""
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64))
    if desc_a is None or desc_b is None or len(desc_a) < 2 or len(desc_b) < 2:
        return empty
    norm = cv2.NORM_L2 if kind == "sift" else cv2.NORM_HAMMING
    bf = cv2.BFMatcher(norm)

    def one_way(q: np.ndarray, t: np.ndarray) -> dict[int, int]:
        out = {}
        for pair in bf.knnMatch(q, t, k=2):
            if len(pair) == 2 and pair[0].distance < ratio * pair[1].distance:
                out[pair[0].queryIdx] = pair[0].trainIdx
        return out

    ab = one_way(desc_a, desc_b)
    if cross_check:
        ba = one_way(desc_b, desc_a)
        ab = {i: j for i, j in ab.items() if ba.get(j) == i}
    if not ab:
        return empty
    ia = np.fromiter(ab.keys(), np.int64)
    ib = np.fromiter(ab.values(), np.int64)
    return ia, ib
