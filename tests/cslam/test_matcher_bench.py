"""bench_rbpf.time_per_scan: thread setting checked and restored, matcher swap hook, run digests."""

import numba
import pytest

from cslam.bench_rbpf import time_per_scan
from cslam.config import get_profile
from cslam.matcher import ScanMatcher
from cslam.scan import ScanSpec


def test_same_matcher_through_the_hook_gives_the_same_run():
    spec, prof = ScanSpec.lds01(), get_profile("turtlebot3")
    before = numba.get_num_threads()
    own = time_per_scan(spec, prof, 4, n_processed=3, threads=1)
    swapped = time_per_scan(spec, prof, 4, n_processed=3, threads=1, make_matcher=ScanMatcher)
    assert own["threads"] == 1 and numba.get_num_threads() == before  # restored after the run
    assert own["processed_scans"] == 3 and own["ms_per_processed_scan"] > 0
    assert own["poses_sha1"] == swapped["poses_sha1"] and own["weights_sha1"] == swapped["weights_sha1"]
    other_seed = time_per_scan(spec, prof, 4, n_processed=3, threads=1, seed=1)
    assert other_seed["poses_sha1"] != own["poses_sha1"]  # the digest does tell runs apart


@pytest.mark.parametrize("threads", [0, numba.config.NUMBA_NUM_THREADS + 1])
def test_thread_count_outside_the_pool_is_refused(threads):
    with pytest.raises(ValueError, match="NUMBA_NUM_THREADS"):
        time_per_scan(ScanSpec.lds01(), get_profile("turtlebot3"), 4, n_processed=1, threads=threads)
