"""The RBPF's trajectory tree drops dead branches and keeps every trajectory bit for bit."""

from dataclasses import replace

import numpy as np
import pytest

from cslam.bench_rbpf import room_segments, square_route, synthetic_log
from cslam.config import get_profile
from cslam.rbpf import Rbpf
from cslam.scan import ScanSpec


def _bare_filter(n: int) -> Rbpf:
    return Rbpf(ScanSpec.lds01(), get_profile("turtlebot3").with_particles(n), 0)


def _grow(f: Rbpf, rng: np.random.Generator, generations: int, ancestors: int, compact_every: int | None,
          track: bool = True):
    """Add `generations` scans of nodes with resampling among a few ancestors, tracking
    each particle's full path by hand (the reference the tree must reproduce)."""
    n = f.n
    paths = [[] for _ in range(n)]  # per particle: [(reading, pose), ...]
    ids = [[] for _ in range(n)]  # per particle: ids of its nodes, unique per created node
    next_id = 0
    for g in range(generations):
        if g and rng.random() < 0.6:
            idx = np.sort(rng.choice(rng.choice(n, ancestors, replace=False), n))
            f.node_of = f.node_of[idx]
            if track:
                paths = [list(paths[i]) for i in idx]
                ids = [list(ids[i]) for i in idx]
        f.poses = rng.normal(size=(n, 3))
        for j in range(3):  # readings between scans too
            f._reading_t.append((3 * g + j) / 6.0)
        f._add_nodes(3 * g)
        for p in range(n if track else 0):
            paths[p].append((3 * g, f.poses[p].copy()))
            ids[p].append(next_id + p)
        next_id += n
        if compact_every and g % compact_every == 0:
            f.compact_tree()
    return paths, ids


@pytest.mark.parametrize("compact_every", [None, 1, 7])
def test_compaction_keeps_every_trajectory_and_only_live_nodes(compact_every):
    rng = np.random.default_rng(5)
    f = _bare_filter(20)
    paths, ids = _grow(f, rng, 400, ancestors=3, compact_every=compact_every)
    for p in range(f.n):
        readings, t, poses = f.trajectory_of(p)
        assert np.array_equal(readings, [r for r, _ in paths[p]])
        assert np.array_equal(t, readings / 6.0)
        assert np.array_equal(poses, np.array([q for _, q in paths[p]]))
    live = {i for path in ids for i in path}
    f.compact_tree()
    # Exactly the nodes some particle descends from: 400 generations x 20 particles
    # made 8000 nodes; 423 are live (measured), a 397-node stem shared by all
    # particles (known as such, so later walks stop there) and the young branches.
    assert f._n_nodes == len(live)
    assert len(live) < 500
    assert f._tree_stable >= 390


def test_compaction_is_amortised_and_capacity_stays_bounded():
    rng = np.random.default_rng(8)
    f = _bare_filter(30)
    _grow(f, rng, 2000, ancestors=2, compact_every=None, track=False)
    # 60,000 nodes made. Compacting only when the arrays are full and growing them
    # only when under half is left free: at most 60,000 / 512 compactions (measured
    # 41), and capacity within twice the live tree (measured 4096 for 2118 live).
    assert f.n_tree_compactions <= 2000 * 30 // 512
    f.compact_tree()
    assert 1900 <= f._n_nodes < 2500  # the stem is one node per scan: 2000
    assert f._node_parent.size <= 2 * (f._n_nodes + f.n)
    parts = f.memory_parts()
    assert parts["tree_nodes"] == f._n_nodes and parts["tree_capacity_nodes"] == f._node_parent.size
    assert parts["tree_bytes"] == f._node_parent.size * 40  # parent + reading int64, pose 3 x float64


def test_no_resampling_keeps_all_lineages():
    f = _bare_filter(10)
    rng = np.random.default_rng(1)
    for g in range(50):
        f.poses = rng.normal(size=(10, 3))
        f._reading_t.append(float(g))
        f._add_nodes(g)
    assert f.compact_tree() == 0  # ten separate lineages: every node is some particle's
    assert f._n_nodes == 500
    assert f.trajectory_of(4)[0].tolist() == list(range(50))


@pytest.fixture(scope="module")
def room_runs():
    """The real filter on part of a synthetic room loop: tree compacted (as it fills,
    and after every 5th reading) and never."""
    spec = ScanSpec.lds01()
    rng = np.random.default_rng(11)
    t, true, odom, ranges = synthetic_log(spec, room_segments(8.0, 6.0), square_route(8.0, 6.0), rng,
                                          range_std_m=0.01, odom_scale_err=0.03, odom_yaw_drift_rad_per_m=0.02)
    cfg = get_profile("turtlebot3").with_particles(12)
    # Resample at every processed scan, so lineages die fast.
    cfg = replace(cfg, filter=replace(cfg.filter, resample_threshold=1.0))

    def run(compact: bool) -> Rbpf:
        f = Rbpf(spec, cfg, 2, initial_pose=true[0])
        if not compact:
            f.compact_tree = lambda: 0  # the tree as before: every node kept
        for k in range(N_READINGS):
            f.update(odom[k], ranges[k], t[k])
            if compact and k % 5 == 4:
                f.compact_tree()
        return f

    return run(True), run(False)


N_READINGS = 300


def test_filter_with_compaction_is_bit_identical(room_runs):
    a, b = room_runs
    assert a.n_processed == b.n_processed and a.n_processed > 50
    assert a.n_resamples == b.n_resamples and a.n_resamples > 40
    assert np.array_equal(a.poses, b.poses) and np.array_equal(a.weight_sums, b.weight_sums)
    assert np.array_equal(a.best_map().log_odds, b.best_map().log_odds)
    for p in range(a.n):
        for x, y in zip(a.trajectory_of(p), b.trajectory_of(p)):
            assert np.array_equal(x, y)
    # Uncompacted: one node per particle per processed scan. Compacted: exactly the
    # nodes on some particle's path in the uncompacted tree (measured: 453 of 1236;
    # near-even weights keep many lineages alive through low-variance resampling).
    assert b._n_nodes == 12 * b.n_processed
    on_paths = set()
    for p in range(b.n):
        node = int(b.node_of[p])
        while node >= 0:
            on_paths.add(node)
            node = int(b._node_parent[node])
    a.compact_tree()
    assert a._n_nodes == len(on_paths) < 0.5 * b._n_nodes
    assert a.memory_parts()["tree_nodes"] == a._n_nodes
