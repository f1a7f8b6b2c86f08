"""Scan matcher: recovers a known pose offset on a synthetic map; likelihood behaves."""

import numpy as np
import pytest

from cslam.bench_rbpf import cast_scan, room_segments
from cslam.config import GridConfig, MatcherConfig
from cslam.grid import TiledGrids, returns_of
from cslam.matcher import ScanMatcher
from cslam.motion import compose
from cslam.scan import ScanSpec

TRUE = np.array([3.1, 2.4, 0.3])


def _map_and_scan(spec, offset=(0.0, 0.0, 0.0), n_map_scans=30, n_particles=1):
    segs = room_segments(8.0, 6.0)
    g = TiledGrids(GridConfig(resolution_m=0.05, initial_size_m=12.0), 1, centre_xy=(4.013, 3.021))
    # Map made from poses around the truth, as a robot passing by would; dense, so that
    # each wall cell's mean hit is the centre of the wall piece inside it.
    rng = np.random.default_rng(5)
    for d in rng.uniform([-0.5, -0.5, -0.3], [0.5, 0.5, 0.3], (n_map_scans, 3)):
        p = compose(TRUE, d)
        r = cast_scan(segs, compose(p, np.asarray(offset)), spec.angles_rad, spec.max_range_m)
        g.integrate(compose(p, np.asarray(offset))[None], *returns_of(spec, r), max_urange_m=spec.max_range_m)
    scan = cast_scan(segs, compose(TRUE, np.asarray(offset)), spec.angles_rad, spec.max_range_m)
    g.tables = np.repeat(g.tables, n_particles, axis=0)
    g.recount()
    return g, returns_of(spec, scan)


@pytest.mark.parametrize("offset", [(0.0, 0.0, 0.0), (-0.04, 0.0, 0.0)])
def test_recovers_known_offset_within_1cm_and_half_degree(offset):
    spec = ScanSpec.uniform(360, 0.0, np.deg2rad(1.0), 0.12, 8.0, laser_offset=offset)
    g, (r, c, s) = _map_and_scan(spec, offset, n_particles=3)
    # GMapping's sigma 0.05 is exp(-d^2/0.05), a 16 cm wide score: too flat for 1 cm.
    m = ScanMatcher(MatcherConfig(kernel_size=1, sigma=0.002, max_urange_m=8.0))
    starts = np.array([TRUE + [0.2, 0.0, 0.0], TRUE + [0.0, -0.2, np.deg2rad(5)],
                       TRUE + [0.14, 0.14, -np.deg2rad(5)]])
    res = m.match(g, starts, r, c, s, offset, fit=True)
    err_xy = np.hypot(*(res.poses[:, :2] - TRUE[:2]).T)
    err_th = np.abs(np.rad2deg(res.poses[:, 2] - TRUE[2]))
    assert np.all(err_xy < 0.01), err_xy
    assert np.all(err_th < 0.5), err_th
    assert np.all(res.score > 0.9 * r.size)  # nearly every beam finds its wall
    # Gaussian fit is centred near the optimum and positive semi-definite.
    assert np.all(np.hypot(*(res.mean[:, :2] - res.poses[:, :2]).T) < 0.02)
    assert np.all(np.linalg.eigvalsh(res.cov) > -1e-12)


def test_likelihood_peaks_at_the_true_pose():
    spec = ScanSpec.uniform(180, -np.pi / 2, np.deg2rad(1.0), 0.0, 50.0)
    g, (r, c, s) = _map_and_scan(spec, n_particles=5)
    m = ScanMatcher(MatcherConfig())
    poses = np.array([TRUE, TRUE + [0.05, 0, 0], TRUE + [0.0, 0.1, 0], TRUE + [0, 0, 0.05], TRUE + [1.0, 1.0, 0.5]])
    score, lik = m.likelihood(g, poses, r, c, s)
    assert np.argmax(lik) == 0 and np.argmax(score) == 0
    assert np.all(lik[1:] < lik[0]) and lik[-1] < lik[0] - 3 * r.size
    # A pose far from anything scores (near) nothing: no beam finds a hit.
    assert score[-1] < 0.1 * r.size


def test_empty_map_scores_zero():
    spec = ScanSpec.lds01()
    g = TiledGrids(GridConfig(), 2)
    r = np.full(360, 2.0)
    res = ScanMatcher(MatcherConfig()).match(g, np.zeros((2, 3)), *returns_of(spec, r))
    assert np.all(res.score == 0.0)
    assert np.allclose(res.poses, 0.0)  # nothing to climb: it stays put


def test_one_pose_per_map_is_required():
    g = TiledGrids(GridConfig(), 2)
    with pytest.raises(ValueError, match="one"):
        ScanMatcher(MatcherConfig()).likelihood(g, np.zeros((3, 3)), np.ones(1), np.ones(1), np.zeros(1))


@pytest.mark.parametrize("full_levels", [0, 1])
def test_coarse_climb_recovers_offset_and_scores_the_full_scan(full_levels):
    # Climbing on every 4th beam still finds the pose; the returned score and
    # likelihood are those of the full scan at the returned pose.
    spec = ScanSpec.uniform(360, 0.0, np.deg2rad(1.0), 0.12, 8.0)
    g, (r, c, s) = _map_and_scan(spec, n_particles=2)
    cfg = MatcherConfig(kernel_size=1, sigma=0.002, max_urange_m=8.0, climb_lskip=3, climb_full_levels=full_levels)
    starts = np.array([TRUE + [0.2, 0.0, 0.0], TRUE + [0.0, -0.2, np.deg2rad(5)]])
    res = ScanMatcher(cfg).match(g, starts, r, c, s)
    assert np.all(np.hypot(*(res.poses[:, :2] - TRUE[:2]).T) < 0.01)
    assert np.all(np.abs(np.rad2deg(res.poses[:, 2] - TRUE[2])) < 0.5)
    score, lik = ScanMatcher(cfg).likelihood(g, res.poses, r, c, s)
    np.testing.assert_allclose(res.score, score, rtol=1e-9)
    np.testing.assert_allclose(res.log_lik, lik, rtol=1e-9)
    assert np.all(res.score > 0.9 * r.size)  # over all beams, not a quarter of them


def test_window_across_tile_borders_matches_inside_a_tile():
    # The one-lookup path (window inside one tile) and the general path agree:
    # the same map shifted by a fraction of a tile gives the same likelihoods.
    spec = ScanSpec.uniform(180, -np.pi / 2, np.deg2rad(1.0), 0.0, 50.0)
    g, (r, c, s) = _map_and_scan(spec, n_particles=1)
    m = ScanMatcher(MatcherConfig())
    poses = TRUE[None] + np.array([[0.0, 0.0, 0.0], [0.02, -0.01, 0.01], [-0.03, 0.02, -0.02]])
    base = np.stack(m.likelihood(g.subset(np.zeros(3, int)), poses, r, c, s))
    for cells in (3, 7, 16):  # move the tile borders under the map by whole cells
        shift_m = cells * g.res
        g2 = TiledGrids(GridConfig(resolution_m=0.05, initial_size_m=12.0), 1, centre_xy=(4.013 + shift_m, 3.021))
        segs = room_segments(8.0, 6.0)
        rng = np.random.default_rng(5)
        for d in rng.uniform([-0.5, -0.5, -0.3], [0.5, 0.5, 0.3], (30, 3)):
            p = compose(TRUE, d)
            scan = cast_scan(segs, p, spec.angles_rad, spec.max_range_m)
            g2.integrate(p[None], *returns_of(spec, scan), max_urange_m=spec.max_range_m)
        got = np.stack(m.likelihood(g2.subset(np.zeros(3, int)), poses, r, c, s))
        np.testing.assert_allclose(got, base, rtol=1e-5, atol=1e-6)
