"""The matcher's heading in a bare corridor, and the free-cell test GMapping's code means.

A map built at the true poses of a 12 x 1.3 m corridor (the `loop` world's kind),
then each scan matched from its own true pose: the climb should stay at the true
heading. The free-cell test (a window cell counts only if the cell one free
step back along the beam does not block it; the C++ GMapping means it, its code
tests a far-away cell instead) rejects, for a beam that grazes a
wall, the wall's own next cell, and which beams it rejects depends on how they lie
against the grid, not the wall: the score turns rugged in heading and the climb
stops 0.5-0.7 deg off (std over the scans), against under 0.1 deg without the test
(EXPERIMENTS.md, "The free-cell test and the heading").
"""

import dataclasses

import numpy as np
import pytest

from cslam.bench_rbpf import corridor_segments, synthetic_log, turn_points, turn_segments
from cslam.config import get_profile
from cslam.grid import TiledGrids, returns_of
from cslam.matcher import ScanMatcher
from cslam.motion import wrap
from cslam.scan import ScanSpec


def _heading_errors_deg(angle_deg: float, free_cell_test: bool) -> np.ndarray:
    a = np.deg2rad(angle_deg)
    segs = turn_segments(corridor_segments(), a)
    route = turn_points(np.array([[0.7, 0.65], [11.3, 0.65]]), a)
    spec = ScanSpec.lds01()
    t, true, _odom, ranges = synthetic_log(spec, segs, route, np.random.default_rng(0), step_m=0.05,
                                           range_std_m=0.01)
    cfg = get_profile("turtlebot3")
    # The odometry prior off: the climb on the scan alone, as GMapping's.
    mc = dataclasses.replace(cfg.matcher, odom_prior_weight=0.0, free_cell_test=free_cell_test)
    matcher = ScanMatcher(mc)
    grids = TiledGrids(cfg.grid, 1, centre_xy=tuple(true[0, :2]))
    errs = []
    for k in range(0, len(t), 3):
        r, cb, sb = returns_of(spec, ranges[k])
        if k >= 15:  # a few scans of map first
            got = matcher.match(grids, true[k][None], r, cb, sb).poses[0, 2]
            errs.append(np.rad2deg(wrap(got - true[k, 2])))
        grids.integrate(true[k][None], r, cb, sb, mc.max_urange_m)
    return np.array(errs)


@pytest.mark.parametrize("angle_deg", [0.0, 1.0, 2.0])
def test_heading_holds_without_the_free_cell_test(angle_deg):
    errs = _heading_errors_deg(angle_deg, free_cell_test=False)
    assert errs.size > 60
    # Measured 0.06-0.08 deg std, mean within 0.02 deg of the truth.
    assert errs.std() < 0.15 and abs(errs.mean()) < 0.05, (errs.std(), errs.mean())


@pytest.mark.parametrize("angle_deg", [0.0, 1.0])
def test_free_cell_test_scatters_the_heading(angle_deg):
    # The test GMapping's code means, kept as an option: the same climbs scatter by 0.5-0.7 deg.
    errs = _heading_errors_deg(angle_deg, free_cell_test=True)
    assert errs.std() > 0.3, errs.std()
