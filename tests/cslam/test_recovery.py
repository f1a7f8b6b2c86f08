"""Recovery search: finds the pose a yaw error of 28 degrees hides from the climber,
is taken only on a clear gain, leaves the filter untouched otherwise."""

from dataclasses import replace

import numpy as np
import pytest

from cslam.bench_rbpf import cast_scan, room_segments, square_route, synthetic_log
from cslam.config import GridConfig, MatcherConfig, RecoveryConfig, config_from_dict, get_profile
from cslam.errors import InputError
from cslam.grid import TiledGrids, returns_of
from cslam.matcher import ScanMatcher
from cslam.motion import compose, relative, wrap
from cslam.rbpf import Rbpf
from cslam.recovery import (RecoverySearch, candidate_offsets, lead_particle, match_fraction, slide_offsets,
                            usable_beams)
from cslam.scan import ScanSpec
from cslam.slam_log import recovery_counts
from tests.cslam.datasets import whole_log_relation_error

TRUE = np.array([3.1, 2.4, 0.3])
SICK = ScanSpec.uniform(180, -np.pi / 2, np.deg2rad(1.0), 0.0, 50.0)
ON = RecoveryConfig(min_fraction=0.6)


def _map_and_scan(spec, n_particles):
    """A room mapped from poses near TRUE, every particle the same map, and the scan at TRUE."""
    segs = room_segments(8.0, 6.0)
    g = TiledGrids(GridConfig(resolution_m=0.05, initial_size_m=12.0), 1, centre_xy=(4.013, 3.021))
    rng = np.random.default_rng(5)
    for d in rng.uniform([-0.5, -0.5, -0.3], [0.5, 0.5, 0.3], (30, 3)):
        p = compose(TRUE, d)
        g.integrate(p[None], *returns_of(spec, cast_scan(segs, p, spec.angles_rad, spec.max_range_m)),
                    max_urange_m=spec.max_range_m)
    g.tables = np.repeat(g.tables, n_particles, axis=0)
    g.recount()
    return g, returns_of(spec, cast_scan(segs, TRUE, spec.angles_rad, spec.max_range_m))


def test_candidate_grid_and_fraction():
    off = candidate_offsets(RecoveryConfig(yaw_window_rad=0.1, yaw_step_rad=0.05, xy_window_m=0.2, xy_step_m=0.1))
    assert off.shape == (5 * 5 * 5, 3)
    assert np.any(np.all(off == 0.0, axis=1))
    assert np.allclose(np.unique(off[:, 2]), [-0.1, -0.05, 0.0, 0.05, 0.1])
    assert np.allclose(np.unique(off[:, 0]), [-0.2, -0.1, 0.0, 0.1, 0.2])
    r = np.array([1.0, 2.0, 90.0, 3.0, 79.9])  # 90 m is beyond the usable 80 m
    assert usable_beams(r, MatcherConfig(max_urange_m=80.0)) == 4
    assert usable_beams(r, MatcherConfig(max_urange_m=80.0, lskip=1)) == 2  # every 2nd beam
    assert np.allclose(match_fraction(np.array([2.0, 3.0]), 4), [0.5, 0.75])
    assert np.all(match_fraction(np.array([2.0]), 0) == 0.0)


def test_slide_grid_is_a_wide_position_box_without_the_first():
    cfg = RecoveryConfig(yaw_window_rad=0.1, yaw_step_rad=0.05, xy_window_m=0.2, xy_step_m=0.1,
                         slide_window_m=1.0, slide_yaw_window_rad=0.05, slide_step_m=0.2)
    box = candidate_offsets(cfg)
    assert np.array_equal(box, candidate_offsets(replace(cfg, slide_window_m=0.0)))  # the first grid as before
    off = slide_offsets(cfg)
    # 11 x 11 positions x 3 yaws, less those in the first grid (-0.2, 0, 0.2 per axis x 3 yaws)
    assert off.shape == (11 * 11 * 3 - 3 * 3 * 3, 3)
    both = np.round(np.vstack([box, off]), 9)
    assert len(np.unique(both, axis=0)) == len(both)
    assert np.any(np.all(np.isclose(off, [1.0, -1.0, 0.05]), axis=1))
    assert np.allclose(np.unique(off[:, 2]), [-0.05, 0.0, 0.05])
    assert slide_offsets(replace(cfg, slide_window_m=0.0)).shape == (0, 3)


@pytest.mark.parametrize("field, value, message", [
    ("slide_step_m", 0.0, "recovery.slide_step_m"),
    ("slide_window_m", 6.0, "recovery.slide_window_m"),
])
def test_slide_grid_bad_config_names_the_field(field, value, message):
    with pytest.raises(InputError, match=message):
        config_from_dict({"profile": "sick", "recovery": {field: value}})


def test_slide_search_finds_a_pose_1_2_m_along_the_room():
    # A filter that slid along a corridor: its yaw is right, its position 1.2 m off.
    g, (r, c, s) = _map_and_scan(SICK, n_particles=2)
    m = ScanMatcher(MatcherConfig())
    nb = usable_beams(r, m.config)
    starts = np.array([TRUE + [1.2, 0.0, 0.01], TRUE + [1.15, 0.1, -0.01]])
    res = m.match(g, starts, r, c, s)
    assert np.all(match_fraction(res.score, nb) < 0.6)  # the climb alone fails
    plain = RecoverySearch(ON, m)
    assert plain.triggered(res.score, nb)
    kept = res.poses.copy()
    assert not plain.search(g, starts, res, r, c, s, (0.0, 0.0, 0.0), nb).any()  # +/- 0.2 m: out of reach
    assert np.array_equal(kept, res.poses)
    slide = RecoverySearch(replace(ON, slide_window_m=2.0), m)
    assert slide.search(g, starts, res, r, c, s, (0.0, 0.0, 0.0), nb).all() and slide.n_recovered == 1
    err_xy = np.hypot(*(res.poses[:, :2] - TRUE[:2]).T)
    assert np.all(err_xy < 0.03), err_xy
    assert np.all(np.rad2deg(np.abs(wrap(res.poses[:, 2] - TRUE[2]))) < 0.5)


def test_search_finds_the_pose_a_28_degree_yaw_error_hides():
    g, (r, c, s) = _map_and_scan(SICK, n_particles=3)
    m = ScanMatcher(MatcherConfig())
    # Motion-model poses off by 28 deg (both ways) and up to 0.18 m: in this room the
    # climber alone reaches the truth from up to ~24 deg, not from these (measured).
    starts = np.array([TRUE + [0.0, 0.0, np.deg2rad(28)], TRUE + [0.15, -0.1, np.deg2rad(28)],
                       TRUE + [0.0, 0.0, -np.deg2rad(28)]])
    res = m.match(g, starts, r, c, s)
    nb = usable_beams(r, m.config)
    search = RecoverySearch(ON, m)
    assert search.triggered(res.score, nb)
    first = match_fraction(res.score, nb)
    assert np.all(first < 0.6), first  # the climb alone fails
    improved = search.search(g, starts, res, r, c, s, (0.0, 0.0, 0.0), nb)
    assert improved.all() and search.n_triggers == 1 and search.n_recovered == 1
    err_xy = np.hypot(*(res.poses[:, :2] - TRUE[:2]).T)
    err_th = np.rad2deg(np.abs(wrap(res.poses[:, 2] - TRUE[2])))
    assert np.all(err_xy < 0.03), err_xy
    assert np.all(err_th < 0.5), err_th
    assert np.all(match_fraction(res.score, nb) > 0.9)
    # Score and likelihood stored are those of the recovered pose.
    score, lik = m.likelihood(g, res.poses, r, c, s)
    assert np.allclose(score, res.score) and np.allclose(lik, res.log_lik)


def test_good_match_does_not_trigger_and_small_gain_is_not_taken():
    g, (r, c, s) = _map_and_scan(SICK, n_particles=2)
    m = ScanMatcher(MatcherConfig())
    nb = usable_beams(r, m.config)
    near = np.array([TRUE + [0.03, 0.0, 0.01], TRUE + [0.0, -0.03, -0.01]])
    res = m.match(g, near, r, c, s)
    assert not RecoverySearch(ON, m).triggered(res.score, nb)
    assert not RecoverySearch(RecoveryConfig(), m).triggered(np.zeros(2), nb)  # 0 disables
    # Forced to search, with a gain no search can reach: nothing changes.
    far = np.array([TRUE + [0.0, 0.0, np.deg2rad(28)], TRUE + [0.0, 0.0, -np.deg2rad(28)]])
    res = m.match(g, far, r, c, s)
    before = res.poses.copy(), res.score.copy(), res.log_lik.copy()
    search = RecoverySearch(replace(ON, min_gain=1.0), m)
    assert not search.search(g, far, res, r, c, s, (0.0, 0.0, 0.0), nb).any()
    assert search.n_triggers == 1 and search.n_recovered == 0
    assert np.array_equal(before[0], res.poses) and np.array_equal(before[1], res.score)
    assert np.array_equal(before[2], res.log_lik)


def test_lead_particle_is_the_one_resampling_keeps():
    # Weights since the last resampling plus this scan's likelihood decide, not the scan alone.
    assert lead_particle(np.array([0.0, -50.0, 0.0]), np.array([-10.0, 0.0, -5.0])) == 2
    assert lead_particle(np.zeros(3), np.array([-3.0, -1.0, -2.0])) == 1


def test_a_lucky_low_weight_particle_does_not_hide_a_poor_lead():
    # fr079 seed 3, reading 4655: one low-weight particle matched well (0.86), the
    # particles carrying the weight did not (0.36); the best-scoring particle
    # hid it and resampling then kept only badly matched ones.
    g, (r, c, s) = _map_and_scan(SICK, n_particles=3)
    m = ScanMatcher(MatcherConfig())
    nb = usable_beams(r, m.config)
    starts = np.array([TRUE + [0.0, 0.0, np.deg2rad(28)], TRUE + [0.02, 0.0, 0.01],
                       TRUE + [0.0, 0.0, -np.deg2rad(28)]])
    res = m.match(g, starts, r, c, s)
    first = match_fraction(res.score, nb)
    assert first[1] > 0.9 and first[0] < 0.6 and first[2] < 0.6, first
    search = RecoverySearch(ON, m)
    assert not search.triggered(res.score, nb)  # the best-scoring particle alone
    log_w = np.array([0.0, -1e5, -1e5])  # particles 1 and 2 lost their weight on earlier scans
    lead = lead_particle(log_w, res.log_lik)
    assert lead == 0
    assert search.triggered(res.score, nb, lead)
    good = res.poses[1].copy(), res.score[1]
    scores0 = res.score.copy()
    improved = search.search(g, starts, res, r, c, s, (0.0, 0.0, 0.0), nb, lead)
    assert search.n_recovered == 1 and improved[0] and improved[2]
    err_th = np.rad2deg(np.abs(wrap(res.poses[:, 2] - TRUE[2])))
    assert np.all(err_th < 0.5), err_th
    assert res.score[1] >= good[1]  # a search never makes a match worse
    if not improved[1]:
        assert np.array_equal(res.poses[1], good[0])
    # Had the well-matched particle carried the weight, nothing would have triggered.
    assert not search.triggered(scores0, nb, 1)


def _turn_log(error_deg=40.0):
    """Room lap, SICK-like scanner; in the first corner one odometry step misses `error_deg` of turn."""
    spec = SICK
    t, true, odom, ranges = synthetic_log(spec, room_segments(8.0, 6.0), square_route(8.0, 6.0),
                                          np.random.default_rng(3), range_std_m=0.01, turn_step_rad=0.2)
    steps = relative(odom[:-1], odom[1:])
    turning = np.nonzero(np.abs(steps[:, 2]) > 0.1)[0]
    k = turning[2]  # mid-turn in the first corner, as wheel slip in a fast turn would
    steps[k, 2] -= np.deg2rad(error_deg) * np.sign(steps[k, 2])
    bad = [odom[0]]
    for d in steps:
        bad.append(compose(bad[-1], d))
    return spec, t, true, np.array(bad), ranges


def _run(spec, t, true, odom, ranges, recovery, seed=0, free_cell_test=True):
    cfg = get_profile("sick").with_particles(10)
    # A short-reach climber (first yaw step 0.6 deg, not 2.9) stands in for long
    # ranges, where a yaw error moves the end points out of the climber's basin;
    # in this small room the shipped climber reaches ~24 deg by itself.
    # The free-cell test on (as GMapping's code means it): the sick profile's climb without it recovers
    # from these turn errors by itself (test below), so the search would not run.
    cfg = replace(cfg, recovery=recovery, matcher=replace(cfg.matcher, free_cell_test=free_cell_test)).validate()
    f = Rbpf(spec, cfg, seed, initial_pose=true[0])
    for k in range(len(t)):
        f.update(odom[k], ranges[k], t[k])
    return f


@pytest.mark.parametrize("error_deg", [40.0, 45.0])
def test_filter_recovers_from_an_odometry_turn_error(error_deg):
    spec, t, true, odom, ranges = _turn_log(error_deg)
    on = _run(spec, t, true, odom, ranges, ON)
    off = _run(spec, t, true, odom, ranges, RecoveryConfig())

    def err(f):
        return np.hypot(*(f.pose()[:2] - true[-1, :2])), np.rad2deg(abs(wrap(f.pose()[2] - true[-1, 2])))

    counts = recovery_counts(on)
    assert counts["recovery_triggers"] >= counts["recovery_taken"] >= 1 and counts["recovery_particles_replaced"] >= 1
    assert recovery_counts(off) == {"recovery_triggers": 0, "recovery_taken": 0, "recovery_particles_replaced": 0}
    # Measured (10 particles, seed 0; other seeds spread a particle into the climber's
    # basin and recover without the search): at the end of the lap, with the search
    # 0.019 m / 3.0 deg (40) and 0.047 m / 0.2 deg (45); without it the map is built
    # rotated: 2.4 m / 22.6 deg and 8.3 m / 92 deg.
    xy_on, th_on = err(on)
    xy_off, th_off = err(off)
    assert xy_on < 0.08 and th_on < 4.0, (xy_on, th_on)
    assert xy_off > 1.0 and th_off > 15.0, (xy_off, th_off)


@pytest.mark.parametrize("error_deg", [40.0, 45.0])
def test_shipped_sick_climb_recovers_from_the_turn_error_without_the_search(error_deg):
    # Without the free-cell test the score is smooth enough in yaw for the climb to
    # come back from the missed turn: measured 0.050 m / 0.2 deg (40) and 0.019 m /
    # 1.9 deg (45) at the end of the lap, no search triggered.
    spec, t, true, odom, ranges = _turn_log(error_deg)
    assert not get_profile("sick").matcher.free_cell_test
    f = _run(spec, t, true, odom, ranges, RecoveryConfig(), free_cell_test=False)
    xy = np.hypot(*(f.pose()[:2] - true[-1, :2]))
    th = np.rad2deg(abs(wrap(f.pose()[2] - true[-1, 2])))
    assert xy < 0.08 and th < 4.0, (xy, th)


def test_scans_that_do_not_trigger_are_bit_identical():
    # Good odometry: every match is good, the search never runs.
    a = _run(*_turn_log(0.0), ON)
    b = _run(*_turn_log(0.0), RecoveryConfig())
    assert a.recovery.n_triggers == 0 and a.n_processed > 20
    assert np.array_equal(a.poses, b.poses) and np.array_equal(a.weight_sums, b.weight_sums)
    # Searched but not taken (gain out of reach): still identical, no random numbers drawn.
    spec, t, true, odom, ranges = _turn_log()
    c = _run(spec, t, true, odom, ranges, replace(ON, min_gain=1.0))
    d = _run(spec, t, true, odom, ranges, RecoveryConfig())
    assert c.recovery.n_triggers >= 1 and c.recovery.n_recovered == 0
    assert np.array_equal(c.poses, d.poses) and np.array_equal(c.weight_sums, d.weight_sums)


def test_sick_profile_has_it_on_and_config_is_validated():
    assert get_profile("sick").recovery.min_fraction > 0.0
    assert get_profile("turtlebot3").recovery.min_fraction == 0.0
    cfg = config_from_dict({"recovery": {"min_fraction": 0.5, "yaw_window_rad": 0.3}})
    assert cfg.recovery.min_fraction == 0.5 and cfg.recovery.yaw_window_rad == 0.3
    for bad, field in [({"min_fraction": 1.5}, "min_fraction"), ({"yaw_step_rad": 0.0}, "yaw_step_rad"),
                       ({"xy_step_m": float("nan")}, "xy_step_m"), ({"starts": 0}, "starts"),
                       ({"min_gain": -0.1}, "min_gain"), ({"window": 1.0}, "window"),
                       ({"yaw_step_rad": 1e-5}, "candidate")]:
        with pytest.raises(InputError, match=field):
            config_from_dict({"recovery": bad}, source="r.yaml")


@pytest.mark.slow
def test_whole_fr079_relation_error_target():
    err, run = whole_log_relation_error("fr079")
    # Measured: 0.049 m with 2 searches taken (with GMapping's free-cell test 0.059 m,
    # its 2 searches at readings 818 and 4655, and 0.347 m without the search).
    assert recovery_counts(run["rbpf"])["recovery_taken"] >= 1
    assert err["trans_err_mean_m"] <= 0.06, err
