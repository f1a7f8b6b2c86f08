"""The odometry prior in the climb (`matcher.odom_prior_weight`): in a corridor the scan
fixes the pose across the axis and in yaw but not along it; the prior holds the
unconstrained axis on the prediction and gives way where the scan has evidence."""

import numpy as np
import pytest

from cslam.bench_rbpf import cast_scan
from cslam.config import GridConfig, MatcherConfig
from cslam.grid import TiledGrids, returns_of
from cslam.matcher import ScanMatcher
from cslam.scan import ScanSpec

# A 40 m corridor 1.3 m wide along x; with a 3 m usable range its ends are never seen.
CORRIDOR = np.array([(0.0, 0.0, 40.0, 0.0), (40.0, 1.3, 0.0, 1.3)])
TRUE = np.array([20.0, 0.65, 0.0])
SPEC = ScanSpec.uniform(360, 0.0, np.deg2rad(1.0), 0.12, 3.5)


def _corridor_map(n_particles):
    g = TiledGrids(GridConfig(resolution_m=0.05, initial_size_m=50.0), 1, centre_xy=(20.013, 0.671))
    for x in np.arange(14.0, 26.0, 0.1):
        p = np.array([x, 0.65, 0.0])
        r = cast_scan(CORRIDOR, p, SPEC.angles_rad, SPEC.max_range_m)
        g.integrate(p[None], *returns_of(SPEC, r), max_urange_m=3.0)
    scan = returns_of(SPEC, cast_scan(CORRIDOR, TRUE, SPEC.angles_rad, SPEC.max_range_m))
    g.tables = np.repeat(g.tables, n_particles, axis=0)
    g.recount()
    return g, scan


def _match(weight, starts, prediction, kernel_std=3.0):
    g, (r, c, s) = _corridor_map(len(starts))
    m = ScanMatcher(MatcherConfig(max_urange_m=3.0, sigma=0.002, odom_prior_weight=weight,
                                  odom_prior_kernel_std=kernel_std))
    return m.match(g, starts, r, c, s, prediction=prediction, prediction_std=np.array([0.01, 0.01, 0.01]))


# The climb starts 0.15 m ahead of the truth, 0.06 m off across, 2 deg off in yaw.
START = TRUE + np.array([0.15, 0.06, np.deg2rad(2.0)])


def test_without_prior_the_corridor_axis_is_not_constrained():
    res = _match(0.0, START[None], TRUE[None])
    along, across = res.poses[0, :2] - TRUE[:2]
    assert abs(across) < 0.01 and abs(np.rad2deg(res.poses[0, 2])) < 0.5  # the walls fix these
    assert abs(along) > 0.1  # nothing along the axis pulls it back: it stays near its start


@pytest.mark.parametrize("weight", [1.0, 5.0])
def test_prior_holds_the_axis_on_the_prediction(weight):
    res = _match(weight, START[None], TRUE[None])
    along, across = res.poses[0, :2] - TRUE[:2]
    assert abs(along) < 0.02, along
    assert abs(across) < 0.01 and abs(np.rad2deg(res.poses[0, 2])) < 0.5
    # The reported score is the scan's own, not the climb's objective.
    plain = _match(0.0, res.poses, TRUE[None])
    assert res.score[0] == pytest.approx(plain.score[0], rel=0.02)


@pytest.mark.parametrize("kernel_std, wins", [(3.0, True), (1e6, False)])
def test_a_faulty_prediction_many_std_off_does_not_drag_the_match(kernel_std, wins):
    # The prediction is 0.25 m off across the corridor (25 std, a slipping wheel): the
    # robust kernel leaves the walls to decide; a quadratic pull (kernel_std huge)
    # would drag the pose off the walls.
    pred = TRUE + np.array([0.0, 0.25, 0.0])
    res = _match(4.0, TRUE[None] + [0.0, 0.05, 0.0], pred[None], kernel_std)
    assert (abs(res.poses[0, 1] - TRUE[1]) < 0.02) == wins, res.poses[0] - TRUE


def test_weight_zero_or_no_prediction_is_gmapping_bit_for_bit():
    starts = np.stack([START, TRUE + [-0.1, -0.04, -0.02], TRUE])
    g, (r, c, s) = _corridor_map(3)
    plain = ScanMatcher(MatcherConfig(max_urange_m=3.0)).match(g, starts, r, c, s)
    off = ScanMatcher(MatcherConfig(max_urange_m=3.0, odom_prior_weight=0.0)).match(
        g, starts, r, c, s, prediction=starts, prediction_std=np.full(3, 0.01))
    none = ScanMatcher(MatcherConfig(max_urange_m=3.0, odom_prior_weight=2.0)).match(g, starts, r, c, s)
    for other in (off, none):
        assert np.array_equal(plain.poses, other.poses)
        assert np.array_equal(plain.score, other.score)
        assert np.array_equal(plain.log_lik, other.log_lik)
