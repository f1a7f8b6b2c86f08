"""Map merging without known start poses.

`merge_pair` / `merge_maps` in `cslam.merge.api` are the entry points. A merge
hypothesis comes from a rotation + cross-correlation search (`search`) and
from grid features + our RANSAC (`features`, `ransac`); every hypothesis is
refined (`refine`) and verified on the grids (`verify`, acceptance index) and
only a clear winner above the thresholds is fused (`fuse`, log-odds). N maps go
through a maximum-confidence spanning tree (`multi`). `mexplore` is the
m-explore multirobot_map_merge baseline behind the same API.
"""

from cslam.merge.api import MergeResult, PairResult, merge_maps, merge_pair

__all__ = ["MergeResult", "PairResult", "merge_maps", "merge_pair"]
