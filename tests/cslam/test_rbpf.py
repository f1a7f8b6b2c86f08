"""RBPF end to end: a synthetic room (known truth), a real CARMEN slice, config, determinism."""

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cslam.bench_rbpf import room_segments, square_route, synthetic_log
from cslam.config import PROFILES, SlamConfig, config_from_dict, get_profile, load_config
from cslam.errors import InputError
from cslam.rbpf import Rbpf
from cslam.scan import ScanSpec
from cslam.trajectory import poses_at_readings
from tests.cslam.datasets import whole_log_relation_error

DATA = Path(__file__).resolve().parents[1] / "data"
ROOM = (8.0, 6.0)


def _seg_distance(points: np.ndarray, segs: np.ndarray) -> np.ndarray:
    a, b = segs[:, :2], segs[:, 2:]
    ab = b - a
    ap = points[:, None, :] - a[None]
    u = np.clip((ap * ab[None]).sum(-1) / (ab * ab).sum(-1)[None], 0, 1)
    d = ap - u[..., None] * ab[None]
    return np.sqrt((d * d).sum(-1)).min(1)


@pytest.fixture(scope="module")
def room_log():
    spec = ScanSpec.lds01()
    rng = np.random.default_rng(11)
    return spec, synthetic_log(spec, room_segments(*ROOM), square_route(*ROOM), rng, range_std_m=0.01,
                               odom_scale_err=0.03, odom_yaw_drift_rad_per_m=0.02)


def _run(spec, log, seed, particles=30, n=None, resample_threshold=0.5, odom_prior_weight=None):
    t, true, odom, ranges = log
    n = len(t) if n is None else n
    cfg = get_profile("turtlebot3").with_particles(particles)
    cfg = replace(cfg, filter=replace(cfg.filter, resample_threshold=resample_threshold))
    if odom_prior_weight is not None:
        cfg = replace(cfg, matcher=replace(cfg.matcher, odom_prior_weight=odom_prior_weight))
    f = Rbpf(spec, cfg, seed, initial_pose=true[0])
    flags = [f.update(odom[k], ranges[k], t[k]) for k in range(n)]
    return f, np.array(flags)


# The room log's odometry is poor on purpose (3 % scale error, 0.02 rad/m yaw drift).
# GMapping's climb (odom_prior_weight 0), measured at seed 0: ATE 0.065 m, map 0.040 m
# mean, 0.075 m p95. The shipped profile's odometry prior trusts the odometry at the
# cm level per step, and this odometry does not deserve it: ATE 0.063 m, map 0.045 m
# mean, 0.125 m p95 (seeds 1, 2: 0.060 / 0.084 m ATE, 0.047 / 0.057 m mean); the
# simulated robots' odometry (~1 %) is where the prior pays (EXPERIMENTS.md).
@pytest.mark.parametrize("prior_weight, max_ate, max_mean, max_p95", [(0.0, 0.08, 0.05, 0.1), (None, 0.08, 0.06, 0.15)])
def test_synthetic_room_trajectory_and_map_error(room_log, prior_weight, max_ate, max_mean, max_p95):
    spec, log = room_log
    t, true, odom, ranges = log
    f, flags = _run(spec, log, seed=0, particles=20, odom_prior_weight=prior_weight)
    assert flags[0] and 0 < flags.sum() < len(flags)
    idx, _, poses_k = f.trajectory_of(f.best_particle)
    assert np.array_equal(idx, np.nonzero(flags)[0])  # one node per processed reading
    # Odometry in the truth's frame, for the comparison and the per-reading poses.
    from cslam.motion import compose, relative

    odom_w = compose(true[0], relative(odom[0], odom))
    poses = poses_at_readings(odom_w, idx, poses_k, t)
    ate = np.sqrt(np.mean(np.sum((poses[:, :2] - true[:, :2]) ** 2, 1)))
    ate_odom = np.sqrt(np.mean(np.sum((odom_w[:, :2] - true[:, :2]) ** 2, 1)))
    # Odometry alone: ATE 0.73 m.
    assert ate < max_ate, ate
    assert ate < 0.15 * ate_odom, (ate, ate_odom)
    occ = f.best_map().occupied_points()
    d = _seg_distance(occ, room_segments(*ROOM))
    assert occ.shape[0] > 300
    assert d.mean() < max_mean and np.percentile(d, 95) < max_p95, (d.mean(), np.percentile(d, 95))


def test_same_seed_same_result_other_seed_differs(room_log):
    spec, log = room_log
    a, _ = _run(spec, log, seed=3, particles=10, n=120)
    b, _ = _run(spec, log, seed=3, particles=10, n=120)
    c, _ = _run(spec, log, seed=4, particles=10, n=120)
    assert np.array_equal(a.poses, b.poses) and np.array_equal(a.log_weights, b.log_weights)
    assert np.array_equal(a.best_map().log_odds, b.best_map().log_odds)
    assert not np.array_equal(a.poses, c.poses)


def test_update_triggers_and_bad_input():
    spec = ScanSpec.lds01()
    cfg = replace(get_profile("turtlebot3"), filter=replace(get_profile("turtlebot3").filter, particles=5,
                                                             temporal_update=-1.0))
    f = Rbpf(spec, cfg, 0)
    scan = np.full(360, 2.0)
    assert f.update([0, 0, 0], scan, 0.0)  # the first reading is always processed
    assert not f.update([0.5, 0, 0], scan, 0.1)
    assert f.update([1.01, 0, 0], scan, 0.2)  # linearUpdate 1.0 reached
    assert not f.update([1.01, 0, 0.1], scan, 0.3)
    assert f.update([1.01, 0, 0.25], scan, 0.4)  # angularUpdate 0.2 reached
    assert f.n_processed == 3 and f.n_readings == 5
    with pytest.raises(InputError, match="odom_pose"):
        f.update([np.nan, 0, 0], scan, 0.5)
    with pytest.raises(InputError, match="shape"):
        f.update([0, 0, 0], np.ones(359), 0.5)
    assert f.uncertainty.shape == (3, 3) and np.all(np.linalg.eigvalsh(f.uncertainty) > -1e-12)


def test_resampling_shares_maps_instead_of_copying():
    # A 24 m corridor: a 3.5 m scan touches a small part of each map, the rest is shared.
    spec = ScanSpec.lds01()
    room = (24.0, 5.0)
    log = synthetic_log(spec, room_segments(*room), square_route(*room, margin_m=1.5), np.random.default_rng(2),
                        step_m=0.1, range_std_m=0.01)
    # Threshold 1.0: resample at every processed scan, the worst case for map copies.
    # GMapping's climb: its particles collapse onto few ancestors, the case measured
    # below (with the odometry prior more ancestors survive: 716 tiles, still shared).
    f, _ = _run(spec, log, seed=0, particles=20, resample_threshold=1.0, odom_prior_weight=0.0)
    assert f.n_resamples >= 20
    tiles_per_map = (f.grids.tables >= 0).sum(axis=(1, 2))
    assert tiles_per_map.min() >= 50
    # Each particle owns only the ~20 tiles its latest scan touched (measured 792 of 2396 at 40 particles).
    assert f.grids.unique_tiles() < 0.4 * tiles_per_map.sum()
    # Copying every particle from one: no tile is copied, the others' tiles are freed.
    f.grids.resample(np.zeros(20, dtype=int))
    assert f.grids.unique_tiles() == tiles_per_map[0]


def test_real_carmen_slice_through_slam_log_command(tmp_path):
    clf = DATA / "aces_head300.clf"
    rel = DATA / "aces_head300.relations"
    if not clf.exists() or not rel.exists():
        pytest.skip(f"{clf} not present")
    import json

    from cslam.cli import main
    from cslam.io.mapserver import load_map
    from cslam.io.tum import read_tum

    out = tmp_path / "run"
    rc = main(["slam-log", str(clf), "--particles", "30", "--relations", str(rel), "--out", str(out), "--no-progress"])
    assert rc == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["scans_read"] == 300 and 0 < m["scans_processed"] < 300
    assert m["ms_per_processed_scan"] > 0 and m["peak_rss_mb"] > 0
    err = m["relations"]
    assert err["n_relations"] == 31
    # Measured 0.048 +/- 0.040 m, 2.2 deg (seed 0); raw odometry gives more than this bound.
    assert err["trans_err_mean_m"] < 0.08 and err["rot_err_mean_deg"] < 3.5, err
    t, poses = read_tum(out / "trajectory.tum")
    assert t.shape == (300,) and np.all(np.isfinite(poses))
    grid = load_map(out / "map.yaml")
    assert grid.occupied().sum() > 500 and (out / "map.png").stat().st_size > 1000
    # Bad config: one clear error naming the field, exit status 2.
    bad = tmp_path / "bad.yaml"
    bad.write_text("filter: {particles: 0}\n")
    assert main(["slam-log", str(clf), "--config", str(bad), "--out", str(out)]) == 2


@pytest.mark.slow
def test_whole_aces_relation_error_target():
    err, _ = whole_log_relation_error("aces")
    assert err["trans_err_mean_m"] <= 0.06, err


@pytest.mark.slow
def test_whole_aces_seed_4_corridor_slide_is_taken_back():
    # With the free-cell test (as GMapping's code means it), seed 4's filter slides ~1.5 m along the first
    # loop's corridor: 0.078 m without the recovery's slide grid, 0.050 m with it
    # (BENCHMARKS.md, ten seeds). The shipped sick profile (no free-cell test) does
    # not slide there (0.051 m, nothing taken), so the test keeps the test on.
    from dataclasses import replace

    from cslam.slam_log import recovery_counts

    sick = get_profile("sick")
    cfg = replace(sick, matcher=replace(sick.matcher, free_cell_test=True))
    err, run = whole_log_relation_error("aces", seed=4, config=cfg)
    assert recovery_counts(run["rbpf"])["recovery_taken"] >= 1
    assert err["trans_err_mean_m"] <= 0.06, err


# ---- configuration -------------------------------------------------------------------------
def test_profiles_carry_the_shipped_values():
    tb3 = get_profile("turtlebot3")
    assert (tb3.filter.particles, tb3.grid.resolution_m, tb3.matcher.max_urange_m) == (100, 0.05, 3.0)
    assert (tb3.filter.linear_update, tb3.filter.angular_update) == (1.0, 0.2)
    sick = get_profile("sick")
    assert (sick.filter.particles, sick.filter.linear_update, sick.filter.angular_update) == (30, 1.0, 0.5)
    assert (sick.motion.srr, sick.motion.srt, sick.motion.str, sick.motion.stt) == (0.1, 0.2, 0.1, 0.2)
    for cfg in PROFILES.values():
        assert isinstance(cfg.validate(), SlamConfig)
        assert cfg.filter.gain_particle_cap == 30


def test_yaml_overrides_and_rejects(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("profile: turtlebot3\nfilter: {particles: 7}\nmatcher: {lskip: 1, free_cell_test: false}\n")
    cfg = load_config(p)
    assert cfg.filter.particles == 7 and cfg.matcher.lskip == 1 and cfg.matcher.max_urange_m == 3.0
    assert cfg.matcher.free_cell_test is False
    for text, field in [
        ("filter: {particles: 0}", "filter.particles"),
        ("grid: {resolution_m: -0.05}", "grid.resolution_m"),
        ("filter: {particle: 3}", "filter.particle"),
        ("motion: {srr: fast}", "motion.srr"),
        ("matcher: {free_cell_test: 0}", "matcher.free_cell_test"),
        ("mapper: {}", "mapper"),
    ]:
        p.write_text(text)
        with pytest.raises(InputError, match=field.replace(".", r"\.")) as exc:
            load_config(p)
        assert str(p) in str(exc.value)
    with pytest.raises(InputError, match="profile"):
        config_from_dict({"profile": "nope"})


def test_gaussian_proposal_tracks_the_robot(room_log):
    spec, (t, true, odom, ranges) = room_log
    cfg = get_profile("turtlebot3").with_particles(10)
    # Grisetti 2007's proposal on its own: the Gaussian is fitted to the scan likelihood,
    # not to the odometry prior (which would pull the optimum, not the fit).
    cfg = replace(cfg, matcher=replace(cfg.matcher, proposal="gaussian", odom_prior_weight=0.0))
    f = Rbpf(spec, cfg, 0, initial_pose=true[0])
    for k in range(150):
        f.update(odom[k], ranges[k], t[k])
    idx, _, poses = f.trajectory_of(f.best_particle)
    err = np.hypot(*(poses[:, :2] - true[idx, :2]).T)
    assert np.all(np.isfinite(poses)) and err.max() < 0.1, err.max()


def test_tracing_once_per_ancestor_gives_the_maps_of_tracing_every_copy(room_log):
    # After resampling, copies of an ancestor share the traced scan; their maps must be
    # exactly the maps that tracing the scan into each copy separately gives.
    spec, log = room_log
    t, true, odom, ranges = log
    f, flags = _run(spec, log, seed=3, particles=12, n=60, resample_threshold=1.0)  # resample every scan
    assert f.n_resamples > 0
    ref = Rbpf(spec, f.config, 3, initial_pose=true[0])
    ref._integrate = lambda r, cb, sb, drawn: ref.grids.integrate(
        ref._laser_poses(ref.poses), r, cb, sb, ref.config.matcher.max_urange_m)
    for k in range(60):
        ref.update(odom[k], ranges[k], t[k])
    np.testing.assert_array_equal(ref.poses, f.poses)
    for p in range(f.n):
        np.testing.assert_array_equal(ref.grids.channels(p), f.grids.channels(p))
    assert f.grids.unique_tiles() < ref.grids.unique_tiles()  # and fewer tiles held


def test_odometry_prediction_is_the_last_processed_pose_moved_by_the_odometry_since(room_log):
    spec, (t, true, odom, ranges) = room_log
    cfg = get_profile("turtlebot3").with_particles(8)
    assert cfg.matcher.odom_prior_weight > 0  # the shipped profile pulls toward it
    f = Rbpf(spec, cfg, 0, initial_pose=true[0])
    k = 0
    while f.n_processed < 4:
        f.update(odom[k], ranges[k], t[k])
        k += 1
    processed_at = k - 1
    # One more reading, stamped so soon after that no update threshold is reached.
    assert not f.update(odom[k], ranges[k], t[processed_at] + 0.01)
    from cslam.motion import compose, relative

    pred = f._prediction()
    last = np.array([f.trajectory_of(p)[2][-1] for p in range(8)])
    expected = compose(last, relative(odom[processed_at], odom[k])[None, :])
    assert np.allclose(pred["prediction"], expected, atol=1e-12)
    assert np.allclose(pred["prediction_std"], f.motion.noise_std(relative(odom[processed_at], odom[k])))
    # Off (GMapping): no prediction is handed to the matcher at all.
    off = Rbpf(spec, replace(cfg, matcher=replace(cfg.matcher, odom_prior_weight=0.0)), 0, initial_pose=true[0])
    assert off._prediction() == {}


def test_gain_particle_cap_keeps_a_large_filter_resampling(room_log):
    # GMapping's gain 1 / (ogain * N) flattens a large filter's weights until N_eff
    # never falls below the threshold: nothing is resampled and the particles become
    # independent dead-reckoning chains (loop world, 600 particles: 0 resamplings in
    # 268 scans). Capping N in the gain keeps the tempering of the cap's filter size.
    spec, (t, true, odom, ranges) = room_log

    def run(particles, cap):
        cfg = get_profile("turtlebot3").with_particles(particles)
        cfg = replace(cfg, filter=replace(cfg.filter, gain_particle_cap=cap))
        f = Rbpf(spec, cfg, 0, initial_pose=true[0])
        for k in range(200):
            f.update(odom[k], ranges[k], t[k])
        return f

    plain, capped = run(120, 0), run(120, 12)
    ogain = plain.config.matcher.ogain
    assert plain.weight_gain == pytest.approx(1.0 / (ogain * 120))
    assert capped.weight_gain == pytest.approx(1.0 / (ogain * 12))
    assert run(5, 12).weight_gain == pytest.approx(1.0 / (ogain * 5))  # below the cap: GMapping's gain
    assert plain.n_processed == capped.n_processed == 68
    # Measured: 0 resamplings without the cap, 4 with it (a 12-particle filter: 2).
    assert plain.n_resamples == 0
    assert capped.n_resamples >= 2
    w = capped.weights()
    assert np.all(np.isfinite(w)) and w.sum() == pytest.approx(1.0)
    with pytest.raises(InputError, match=r"filter\.gain_particle_cap"):
        config_from_dict({"filter": {"gain_particle_cap": -1}})
