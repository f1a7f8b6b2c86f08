"""Map merging: known transforms recovered, non-overlapping pairs rejected,
log-odds fusion, resampling, N maps through the spanning tree, the baseline."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cslam.errors import InputError
from cslam.maps import OccupancyMap
from cslam.merge import benchmark as bm
from cslam.merge import transform as tf
from cslam.merge.api import NO_OVERLAP, merge_maps, merge_pair
from cslam.merge.fuse import fuse
from cslam.merge.multi import spanning_alignment
from cslam.merge.ransac import ransac_rigid
from cslam.merge.resample import resample
from cslam.merge.verify import Verifier

RES = 0.05
ROT_TOL = np.deg2rad(1.0)
TRANS_TOL = 0.05


def _full_map(seed: int, size_m=(16.0, 9.0)) -> OccupancyMap:
    """A robot-like map of a whole synthetic floor plan (rays from many viewpoints)."""
    rng = np.random.default_rng(seed)
    plan = bm.make_floor_plan(rng, size_m)
    occ, lo = bm._frame_raster(plan, np.zeros(3), RES)
    inside = lambda p: (p[:, 0] > 0.2) & (p[:, 0] < size_m[0] - 0.2) & (p[:, 1] > 0.2) & (p[:, 1] < size_m[1] - 0.2)
    vps = bm._viewpoints(occ, lo, RES, np.array(size_m) / 2, 20.0, 90, rng, inside)
    return bm.simulate_map(occ, lo, RES, vps, rng, damage=True)


@pytest.fixture(scope="module")
def world() -> OccupancyMap:
    return _full_map(11)


def _crop(grid: OccupancyMap, x0_m: float, x1_m: float) -> OccupancyMap:
    """Columns of `grid` between x0 and x1 (world metres), same frame."""
    c0 = int((x0_m - grid.origin_xy[0]) / RES)
    c1 = int((x1_m - grid.origin_xy[0]) / RES)
    return OccupancyMap(grid.log_odds[:, c0:c1].copy(), RES, (grid.origin_xy[0] + c0 * RES, grid.origin_xy[1]))


def _rot90(grid: OccupancyMap, k: int, origin=(0.0, 0.0)) -> tuple[OccupancyMap, np.ndarray]:
    """Rotate a grid's array by k * 90 degrees (exact) into a new frame with
    `origin`; returns the map and the true transform new frame -> old frame."""
    ny, nx = grid.shape
    idx = np.arange(ny * nx).reshape(ny, nx)
    # np.rot90 turns row 0 towards the left; with row = +y that is a CCW turn
    rot_idx = np.rot90(idx, k)
    out = OccupancyMap(np.rot90(grid.log_odds, k).copy(), RES, origin)
    # three cells give the rigid transform exactly
    cells_new = np.array([[0, 0], [rot_idx.shape[1] - 1, 0], [0, rot_idx.shape[0] - 1]])
    src = rot_idx[cells_new[:, 1], cells_new[:, 0]]
    cells_old = np.stack([src % nx, src // nx], axis=1)
    t = tf.fit_rigid(out.centres_of(cells_new), grid.centres_of(cells_old))
    return out, t


def _errors(est: np.ndarray, true: np.ndarray, grid_b: OccupancyMap) -> tuple[float, float]:
    return tf.error(est, true, grid_b.known_centroid())


@pytest.mark.parametrize("k", [1, 2, 3])
def test_recovers_right_angle_headings_from_two_crops(world, k):
    a = _crop(world, 0.0, 9.5)
    b, true_b_to_a = _rot90(_crop(world, 6.0, 16.5), k, origin=(2.0, -1.0))
    res = merge_pair(a, b)
    assert res.accepted, res.reason
    rot_err, trans_err = _errors(res.transform, true_b_to_a, b)
    assert rot_err <= ROT_TOL and trans_err <= TRANS_TOL
    assert res.acceptance_index > 0.97


@pytest.mark.parametrize("seed", [1, 4])
def test_recovers_arbitrary_headings_on_generated_pairs(seed):
    pair = bm.generate_pairs(1, seed, no_overlap_fraction=0.0, radius_m=4.0)[0]
    res = merge_pair(pair.map_a, pair.map_b)
    assert res.accepted, res.reason
    rot_err, trans_err = _errors(res.transform, pair.true_b_to_a, pair.map_b)
    assert rot_err <= ROT_TOL and trans_err <= TRANS_TOL, (np.rad2deg(pair.true_b_to_a[2]), rot_err, trans_err)


def test_no_overlap_pair_is_rejected(world):
    a = _crop(world, 0.0, 7.0)
    b, _ = _rot90(_crop(world, 9.0, 16.5), 1)
    res = merge_pair(a, b)
    assert not res.accepted
    assert res.reason.startswith(NO_OVERLAP)


def test_two_different_floor_plans_are_rejected(world):
    other = _full_map(12)
    res = merge_pair(_crop(world, 0.0, 9.0), _crop(other, 5.0, 14.0))
    assert not res.accepted and res.reason.startswith(NO_OVERLAP)


def test_ransac_recovers_rigid_transform_with_outliers():
    rng = np.random.default_rng(5)
    true = np.array([1.5, -0.7, np.deg2rad(123.0)])
    src = rng.uniform(0, 10, (80, 2))
    dst = tf.apply(true, src) + rng.normal(0, 0.01, src.shape)
    dst[40:] = rng.uniform(-10, 10, (40, 2))  # half outliers
    out = ransac_rigid(src, dst, 0.05, np.random.default_rng(0))
    assert out is not None
    assert abs(tf.wrap_angle(out.transform[2] - true[2])) < np.deg2rad(0.2)
    assert np.allclose(out.transform[:2], true[:2], atol=0.02)
    assert out.inliers[:40].all() and not out.inliers[40:].any()


def test_acceptance_index_identity_and_shift(world):
    v = Verifier(world, world)
    same = v.check(np.zeros(3))
    assert same.acceptance_index == pytest.approx(1.0) and same.disagree_cells == 0
    shifted = v.check(np.array([0.6, 0.0, 0.0]))
    assert shifted.acceptance_index < 0.95 and shifted.disagree_cells > 100


def test_fusion_adds_log_odds_and_keeps_unknown():
    a = np.zeros((4, 6), np.float32)
    b = np.zeros((4, 6), np.float32)
    a[1, 1], b[1, 1] = -1.2, 2.0  # free in A, occupied in B
    a[2, 2] = 0.8  # known only in A
    b[3, 5] = -0.4  # known only in B
    ga, gb = OccupancyMap(a, 0.1, (0.0, 0.0)), OccupancyMap(b, 0.1, (0.3, 0.0))
    # B's frame is A's shifted by -0.3 m, so B's origin lands on A's
    out = fuse([ga, gb], [np.zeros(3), np.array([-0.3, 0.0, 0.0])], 0)
    assert out.resolution_m == 0.1 and out.origin_xy == pytest.approx((0.0, 0.0)) and out.shape == (4, 6)
    assert out.log_odds[1, 1] == pytest.approx(0.8)  # -1.2 + 2.0, not max(...) = 2.0
    assert out.log_odds[2, 2] == pytest.approx(0.8) and out.log_odds[3, 5] == pytest.approx(-0.4)
    assert np.count_nonzero(out.log_odds) == 3  # everything else stays exactly unknown


def test_fusion_grows_to_cover_a_rotated_map():
    ga = OccupancyMap(np.full((10, 10), -1.0, np.float32), 0.1, (0.0, 0.0))
    gb = OccupancyMap(np.full((10, 20), 1.0, np.float32), 0.1, (0.0, 0.0))
    out = fuse([ga, gb], [np.zeros(3), np.array([1.0, 0.0, np.pi / 2])], 0)
    # B (2 m x 1 m) turned 90 deg and moved to x = 1 spans x in [0, 1], y in [0, 2]
    assert out.origin_xy == pytest.approx((0.0, 0.0)) and out.shape == (20, 10)
    assert out.log_odds[15, 5] == pytest.approx(1.0) and out.log_odds[5, 5] == pytest.approx(0.0)


def test_resample_to_coarser_keeps_walls_and_unknown():
    lo = np.zeros((40, 40), np.float32)
    lo[10:30, 10:30] = -2.0
    lo[20, 10:30] = 3.0  # a 1-cell wall
    coarse = resample(OccupancyMap(lo, 0.05, (1.0, 2.0)), 0.1)
    assert coarse.shape == (20, 20) and coarse.origin_xy == (1.0, 2.0)
    assert coarse.occupied()[10, 5:15].all()  # the thin wall survives
    assert not coarse.known()[:4].any()  # unknown stays unknown
    assert coarse.free()[6, 6]


def test_different_resolutions_are_resampled_before_merging(world):
    a = _crop(world, 0.0, 9.5)
    b, true_b_to_a = _rot90(_crop(world, 6.0, 16.5), 1, origin=(2.0, -1.0))
    fine = OccupancyMap(np.repeat(np.repeat(b.log_odds, 2, axis=0), 2, axis=1), RES / 2, b.origin_xy)
    res = merge_pair(a, fine)
    assert res.accepted, res.reason
    rot_err, trans_err = _errors(res.transform, true_b_to_a, b)
    assert rot_err <= ROT_TOL and trans_err <= 0.06


def test_three_maps_chain_through_the_spanning_tree(world):
    a = _crop(world, 0.0, 7.0)
    b, t_b = _rot90(_crop(world, 4.5, 11.5), 1, origin=(5.0, 5.0))
    c, t_c = _rot90(_crop(world, 9.0, 16.5), 3, origin=(-3.0, 1.0))
    out = merge_maps([a, b, c], ["a", "b", "c"])
    assert not out.pairs[(0, 2)].accepted  # A and C do not overlap
    assert [t.accepted for t in out.transforms] == [True, True, True]
    for t, true, g in ((out.transforms[1], t_b, b), (out.transforms[2], t_c, c)):
        rot_err, trans_err = _errors(np.array([t.dx, t.dy, t.dyaw]), true, g)
        assert rot_err <= ROT_TOL and trans_err <= TRANS_TOL
    # the merged map holds A's cells unchanged where only A saw them, in A's frame
    assert out.merged.resolution_m == RES
    ix = int(round((a.origin_xy[0] + 1.0 - out.merged.origin_xy[0]) / RES))
    assert out.merged.known()[:, ix].sum() == a.known()[:, int(1.0 / RES)].sum()


def test_map_that_overlaps_nobody_stays_unmerged(world):
    a = _crop(world, 0.0, 7.0)
    c = _crop(world, 9.5, 16.5)
    out = merge_maps([a, c], ["a", "c"])
    assert [t.accepted for t in out.transforms] == [True, False]
    assert out.merged.shape == a.shape  # nothing of C was fused


class _Edge:
    def __init__(self, t, conf):
        self.transform, self.confidence, self.accepted = np.array(t, float), conf, True


def test_cycle_check_drops_the_weakest_edge_of_a_cycle_a_little_off():
    # 0.4 m round the cycle: an edge refined a little off, not a look-alike
    pairs = {(0, 1): _Edge([1, 0, 0], 0.9), (1, 2): _Edge([1, 0, 0], 0.8), (0, 2): _Edge([2.4, 0, 0], 0.5)}
    to_ref, _, dropped = spanning_alignment(3, pairs, 0, [np.zeros(2)] * 3)
    assert dropped == [(0, 2)]
    assert np.allclose(to_ref[2], [2.0, 0.0, 0.0])


def _half_turn_alias(starts: dict, i: int, j: int, centre=(6.0, 4.0)) -> np.ndarray:
    """Robot j's map laid where the world's half turn about `centre` puts it, in i's frame."""
    from cslam.metrics import compose, inverse

    cx, cy = centre
    sx, sy, sth = starts[j]
    mirrored = np.array([2 * cx - sx, 2 * cy - sy, sth + np.pi])  # S applied to j's start pose
    return compose(inverse(starts[i]), mirrored)


def test_cycle_check_drops_every_edge_of_a_cycle_with_a_look_alike():
    # The `loop` ring's case (cslam run, 4 robots, seed 0, 80 s): robots 0 and 2, and 1 and 3,
    # started opposite each other, and their maps were merged at the world's half turn. The
    # alias edges are the strongest, and with 0-3 and 1-2 they even close a consistent
    # cycle (two half turns cancel): neither confidence nor a majority tells them apart.
    from cslam.metrics import compose, inverse

    starts = {0: np.array([3.0, 0.7, 0.0]), 1: np.array([11.3, 3.0, np.pi / 2]),
              2: np.array([9.0, 7.3, np.pi]), 3: np.array([0.7, 5.0, -np.pi / 2])}

    def true(i, j):
        return compose(inverse(starts[i]), starts[j])

    pairs = {(0, 2): _Edge(_half_turn_alias(starts, 0, 2), 0.97), (1, 3): _Edge(_half_turn_alias(starts, 1, 3), 0.96),
             (0, 3): _Edge(true(0, 3), 0.95), (1, 2): _Edge(true(1, 2), 0.94), (2, 3): _Edge(true(2, 3), 0.93)}
    assert not np.allclose(pairs[(0, 2)].transform, true(0, 2))
    to_ref, _, dropped = spanning_alignment(4, pairs, 0, [np.zeros(2)] * 4)
    # nothing is merged into robot 0's frame at this exchange, rather than robot 2 turned round
    assert to_ref[1:] == [None, None, None]
    assert (0, 2) in dropped and (0, 3) in dropped and (2, 3) in dropped
    # the same edges without the aliases: every robot merged, at the truth
    honest = {e: p for e, p in pairs.items() if e not in ((0, 2), (1, 3))}
    to_ref, _, dropped = spanning_alignment(4, honest, 0, [np.zeros(2)] * 4)
    assert dropped == []
    for k in (1, 2, 3):
        assert np.allclose(to_ref[k], true(0, k))


def test_mexplore_baseline_runs_through_the_same_api(world):
    a = _crop(world, 0.0, 9.5)
    b, _ = _rot90(_crop(world, 6.0, 16.5), 1)
    res = merge_pair(a, b, method="mexplore")
    assert res.method == "mexplore" and res.confidence >= 0.0
    assert res.accepted == (res.confidence >= 1.0)
    assert res.transform.shape == (3,)
    out = merge_maps([a, b], method="mexplore")
    assert len(out.transforms) == 2


def test_bad_inputs_are_refused(world):
    with pytest.raises(InputError, match="method"):
        merge_pair(world, world, method="sift-magic")
    with pytest.raises(InputError, match="empty"):
        merge_pair(world, OccupancyMap(np.zeros((20, 20)), RES))
    with pytest.raises(InputError, match="reference"):
        merge_maps([world, world], reference=5)


def test_merge_command_writes_map_transforms_png(world, tmp_path):
    from cslam.cli import main
    from cslam.io.mapserver import load_map, save_map

    a = _crop(world, 0.0, 9.5)
    b, true_b_to_a = _rot90(_crop(world, 6.0, 16.5), 2, origin=(1.0, 1.0))
    pa, pb = save_map(tmp_path / "robot_a", a), save_map(tmp_path / "robot_b", b)
    out = tmp_path / "out"
    assert main(["merge", str(pa), str(pb), "--out", str(out)]) == 0
    entries = json.loads((out / "transforms.json").read_text())
    assert [e["name"] for e in entries] == ["robot_a", "robot_b"]
    assert entries[1]["accepted"]
    rot_err, trans_err = _errors(np.array([entries[1][k] for k in ("dx", "dy", "dyaw")]), true_b_to_a, b)
    assert rot_err <= ROT_TOL and trans_err <= TRANS_TOL
    merged = load_map(out / "merged.yaml")
    assert merged.resolution_m == RES and (out / "merged.png").stat().st_size > 0
    assert json.loads((out / "metrics.json").read_text())["maps_merged"] == 2
    # a bad input: one clear line, non-zero exit
    bad = tmp_path / "bad.yaml"
    bad.write_text("image: robot_a.pgm\norigin: [0, 0, 0]\n")
    assert main(["merge", str(pa), str(bad), "--out", str(out)]) == 2


# --- benchmark sets: the shipped worlds' rasters and RBPF maps -------------------

WORLDS = ("lab", "loop", "maze", "office")


@pytest.fixture(scope="module")
def world_pairs() -> dict[str, list]:
    return {w: bm.generate_pairs(2, 3, plan_source="worlds", worlds=(w,), no_overlap_fraction=0.0) for w in WORLDS}


@pytest.mark.parametrize("name", WORLDS)
def test_world_pairs_come_from_the_world_raster_with_their_true_transform(world_pairs, name):
    from sim import worlds

    w_m, h_m = (np.array(worlds.rasterize(worlds.load_world(name), RES)[0].shape[::-1]) * RES)
    for pair in world_pairs[name]:
        assert pair.source == f"world:{name}" and pair.kind == "overlap"
        assert 0.1 <= pair.overlap <= 0.8
        # map A is drawn in the plan's own frame: its cells lie inside the world
        iy, ix = np.nonzero(pair.map_a.known())
        xy = pair.map_a.centres_of(np.stack([ix, iy], axis=1))
        assert xy.min() > -0.1 and (xy.max(axis=0) < [w_m + 0.1, h_m + 0.1]).all()
        v = Verifier(pair.map_a, pair.map_b)
        at_truth = v.check(pair.true_b_to_a)
        off = v.check(tf.compose(np.array([0.3, 0.0, np.deg2rad(4.0)]), pair.true_b_to_a))
        assert at_truth.acceptance_index > 0.9
        assert at_truth.overlap_fraction == pytest.approx(pair.overlap)
        # 0.3 m and 4 degrees off, walls land on free cells: many more disagree
        assert at_truth.disagree_cells < 0.01 * at_truth.overlap_cells
        assert off.disagree_cells > 3 * (at_truth.disagree_cells + 10)


def test_world_pairs_are_merged_at_their_true_transform(world_pairs):
    pair = max(world_pairs["office"], key=lambda p: p.overlap)
    res = merge_pair(pair.map_a, pair.map_b)
    assert res.accepted, res.reason
    rot_err, trans_err = _errors(res.transform, pair.true_b_to_a, pair.map_b)
    assert rot_err <= ROT_TOL and trans_err <= TRANS_TOL


def test_world_pairs_without_overlap_are_disjoint_or_from_another_world():
    pairs = bm.generate_pairs(3, 2, plan_source="worlds", worlds=("maze", "office"), no_overlap_fraction=1.0)
    assert len(pairs) == 3 and {p.kind for p in pairs} <= {"disjoint", "different"}
    assert all(p.overlap == 0.0 for p in pairs)
    for p in pairs:
        assert not merge_pair(p.map_a, p.map_b).accepted


def test_twin_pairs_are_look_alike_places_that_do_not_overlap():
    pairs = bm.twin_pairs(8, 0, office_fraction=0.5)
    assert len(pairs) == 8 and {p.source for p in pairs} == {"twin:synthetic", "twin:office"}
    assert all(p.kind == "disjoint" and p.overlap == 0.0 for p in pairs)
    for p in pairs:
        assert Verifier(p.map_a, p.map_b).check(p.true_b_to_a).overlap_cells == 0
    # seeded: the same maps again
    again = bm.twin_pairs(8, 0, office_fraction=0.5)
    assert all(np.array_equal(p.map_b.log_odds, q.map_b.log_odds) for p, q in zip(pairs, again))


@pytest.mark.parametrize("block", [True, False])
def test_twin_difference_counts_what_both_maps_saw_differ(block):
    # two 2 x 2 m copies of one room side by side; the left one may hold a
    # 0.2 x 0.2 m block (16 cells); each map knows all of its own copy
    res = 0.05
    occ = np.zeros((40, 80), bool)
    occ[[0, -1], :] = True
    occ[:, [0, 39, 40, 79]] = True
    if block:
        occ[18:22, 18:22] = True
    plan = bm.RasterPlan(occ, res, "twins")
    map_a = OccupancyMap(np.full((40, 40), -2.0, np.float32), res, (0.0, 0.0))
    map_b = OccupancyMap(np.full((40, 40), -2.0, np.float32), res, (2.0, 0.0))
    got = bm.twin_difference_m(plan, map_a, map_b, np.zeros(3), np.array([2.0, 0.0]), res)
    assert got == pytest.approx(16 * res if block else 0.0)
    # cells only one map knows are no evidence
    map_b.log_odds[15:25, 15:25] = 0.0
    assert bm.twin_difference_m(plan, map_a, map_b, np.zeros(3), np.array([2.0, 0.0]), res) == 0.0


def test_twin_pairs_report_how_much_the_places_differ():
    pairs = bm.twin_pairs(4, 0, office_fraction=0.0)
    assert all(p.twin_difference_m is not None and p.twin_difference_m > 0.0 for p in pairs)
    assert all(p.twin_difference_m is None for p in bm.generate_pairs(2, 0))


def test_twin_plan_copies_the_walls_and_moves_the_furniture():
    plan = bm.make_twin_plan(np.random.default_rng(3))
    w = plan.size_m[0] / 2
    n = len(plan.walls) // 2
    left, right = np.array(plan.walls[:n]), np.array(plan.walls[n:])
    assert np.allclose(right[:, [0, 2]] - w, left[:, [0, 2]]) and np.allclose(right[:, [1, 3, 4]], left[:, [1, 3, 4]])
    k = len(plan.blocks) // 2
    assert k > 0
    moved = [np.linalg.norm(plan.blocks[k + i].mean(axis=0) - [w, 0.0] - plan.blocks[i].mean(axis=0)) for i in range(k)]
    assert min(moved) >= 0.5 - 1e-9 and max(moved) <= 1.5 + 1e-9


def test_world_pairs_refuse_an_unknown_world_or_source():
    with pytest.raises(ValueError, match="nowhere"):
        bm.generate_pairs(1, 0, plan_source="worlds", worlds=("nowhere",))
    with pytest.raises(ValueError, match="plan_source"):
        bm.generate_pairs(1, 0, plan_source="lidar")


def test_rotate_map_keeps_the_transform_exact(world):
    turned, old_to_new = bm.rotate_map(world, np.deg2rad(217.0))
    assert old_to_new[2] == pytest.approx(float(tf.wrap_angle(np.deg2rad(217.0))))
    v = Verifier(world, turned)
    exact = v.check(tf.invert(old_to_new))
    assert exact.acceptance_index > 0.97 and exact.overlap_fraction > 0.95
    assert abs(int(turned.known().sum()) - int(world.known().sum())) < 0.05 * world.known().sum()
    wrong = v.check(tf.compose(np.array([0.0, 0.0, np.deg2rad(3.0)]), tf.invert(old_to_new)))
    assert wrong.acceptance_index < exact.acceptance_index - 0.05


def _in_frame(grid: OccupancyMap, world_to_frame_yaw: float, shift_xy) -> tuple[OccupancyMap, np.ndarray]:
    """`grid` (world frame) seen in a robot frame; returns the map and the frame's
    world pose (what the simulator reports as the start pose)."""
    turned, old_to_new = bm.rotate_map(grid, world_to_frame_yaw)
    shifted = OccupancyMap(turned.log_odds, RES, (turned.origin_xy[0] + shift_xy[0], turned.origin_xy[1] + shift_xy[1]))
    world_to_frame = tf.compose(np.array([shift_xy[0], shift_xy[1], 0.0]), old_to_new)
    return shifted, tf.invert(world_to_frame)


def test_rbpf_pairs_use_the_start_poses_and_read_back_from_the_cache(world, tmp_path, monkeypatch):
    left, right = _crop(world, 0.0, 10.0), _crop(world, 5.0, 16.5)
    map_a, start_a = _in_frame(left, 0.4, (1.0, -2.0))
    map_b, start_b = _in_frame(right, -2.1, (-3.0, 0.5))
    calls = []

    def fake_run(world_name, seed, robots, steps, every_s, particles):
        calls.append(world_name)
        return {60.0: {"robot_0": map_a, "robot_1": map_b}}, {"robot_0": start_a, "robot_1": start_b}

    monkeypatch.setattr(bm, "_simulate_snapshots", fake_run)
    kw = dict(cache_dir=tmp_path / "cache", robots=(2,), times_s=(60.0,), different_pairs=0, seed=4)
    pairs = bm.rbpf_pairs(("lab",), (0,), **kw)
    assert calls == ["lab"] and len(pairs) == 1
    pair = pairs[0]
    assert pair.kind == "overlap" and pair.source == "rbpf:lab_r2_s0@60s"
    assert pair.overlap > 0.3
    v = Verifier(pair.map_a, pair.map_b)
    assert v.check(pair.true_b_to_a).acceptance_index > 0.97
    # exact maps: the maps' own best alignment is the truth
    rot_d, trans_d = _errors(pair.map_b_to_a, pair.true_b_to_a, pair.map_b)
    assert rot_d <= np.deg2rad(0.2) and trans_d <= 0.01
    res = merge_pair(pair.map_a, pair.map_b)
    assert res.accepted, res.reason
    rot_err, trans_err = _errors(res.transform, pair.true_b_to_a, pair.map_b)
    assert rot_err <= ROT_TOL and trans_err <= TRANS_TOL
    # the maps are map_server files now; a second call reads them, simulating nothing
    assert len(list((tmp_path / "cache").glob("*/*.yaml"))) == 2
    again = bm.rbpf_pairs(("lab",), (0,), **kw)
    assert calls == ["lab"]
    assert np.array_equal(again[0].map_b.log_odds, pair.map_b.log_odds)
    assert np.allclose(again[0].true_b_to_a, pair.true_b_to_a)
    with pytest.raises(ValueError, match="robots"):
        bm.rbpf_pairs(("lab",), (0,), robots=(5,), cache_dir=tmp_path)


@pytest.mark.slow
def test_rbpf_pairs_from_a_real_simulation(tmp_path):
    pairs = bm.rbpf_pairs(("lab",), (0,), cache_dir=tmp_path, robots=(3,), steps=150, times_s=(15.0,), different_pairs=0)
    assert len(pairs) == 6  # 3 robot pairs at about 15 s and at the end (30 s)
    assert {p.kind for p in pairs} == {"overlap"}
    for p in pairs:
        at_truth = Verifier(p.map_a, p.map_b).check(p.true_b_to_a)
        # the RBPF maps of one small room agree at the true transform (SLAM drift aside)
        assert at_truth.acceptance_index > 0.8, p.source
    headings = np.rad2deg([p.true_b_to_a[2] for p in pairs]) % 360
    assert np.ptp(headings) > 90  # random extra headings, not the spawns' own


# --- repetitive structure: explicit rivals of the winner ---


def _corridor(pillars_x_m: np.ndarray) -> OccupancyMap:
    """A 1 m wide, 14 m long corridor with pillars against its walls at `pillars_x_m`."""
    ny, nx = int(2.0 / RES), int(14.0 / RES)
    lo = np.zeros((ny, nx))
    y0, y1 = int(0.5 / RES), int(1.5 / RES)
    lo[y0:y1, :] = -3.0
    lo[y0 - 2 : y0, :] = 3.0
    lo[y1 : y1 + 2, :] = 3.0
    for x in pillars_x_m:
        c = int(x / RES)
        lo[y0 : y0 + 6, c : c + 4] = 3.0
        lo[y1 - 6 : y1, c + 10 : c + 14] = 3.0
    return OccupancyMap(lo, RES, (0.0, 0.0))


def test_periodic_corridor_is_ambiguous_and_irregular_one_is_merged():
    periodic = _corridor(np.arange(0.5, 13.5, 1.2))
    res = merge_pair(_crop(periodic, 0.0, 9.0), _crop(periodic, 4.0, 13.0))
    assert not res.accepted and "ambiguous" in res.reason
    irregular = _corridor(np.cumsum([0.5, 1.3, 0.7, 2.1, 0.9, 1.6, 1.1, 2.4, 0.8, 1.5]))
    b = _crop(irregular, 4.0, 13.0)
    res = merge_pair(_crop(irregular, 0.0, 9.0), b)
    assert res.accepted, res.reason
    rot_err, trans_err = _errors(res.transform, np.zeros(3), b)
    assert rot_err <= ROT_TOL and trans_err <= TRANS_TOL


@pytest.mark.parametrize(("seed", "index"), [(3, 2)])
def test_loop_world_wrong_turn_is_caught_by_its_rivals(seed, index, monkeypatch):
    from cslam.merge import api

    pair = bm.generate_pairs(4, seed, plan_source="worlds", worlds=("loop",), no_overlap_fraction=0.0)[index]
    res = merge_pair(pair.map_a, pair.map_b)
    assert not res.accepted
    assert "repetitive structure" in res.reason
    rot_err, trans_err = _errors(res.transform, pair.true_b_to_a, pair.map_b)
    assert rot_err > np.deg2rad(5.0) or trans_err > 0.25  # the winner was indeed wrong
    # without the rivals the same wrong winner passes every threshold
    monkeypatch.setattr(api, "_rivals", lambda *a, **k: [])
    assert merge_pair(pair.map_a, pair.map_b).accepted


def test_wall_axes_of_a_rotated_room():
    from cslam.merge.search import wall_axes

    occ = np.zeros((200, 200), bool)
    yy, xx = np.mgrid[0:200, 0:200] - 100.0
    c, s = np.cos(np.deg2rad(30.0)), np.sin(np.deg2rad(30.0))
    u, v = c * xx + s * yy, -s * xx + c * yy
    occ[(np.abs(np.abs(u) - 60) < 1.5) & (np.abs(v) < 40) | (np.abs(np.abs(v) - 40) < 1.5) & (np.abs(u) < 60)] = True
    axes = np.rad2deg(wall_axes(occ))
    assert len(axes) == 2
    got = sorted(a % 180 for a in axes)
    assert got[0] == pytest.approx(30.0, abs=1.0) and got[1] == pytest.approx(120.0, abs=1.0)
    assert wall_axes(np.zeros((10, 10), bool)) == []


def _batch(score):
    """A per-transform score as `rival_hypotheses` takes it: [N, 3] -> [N]."""
    return lambda ts: [score(t) for t in np.asarray(ts)]


def test_rival_hypotheses_find_the_best_slide_and_the_turns():
    from cslam.merge.search import rival_hypotheses

    best = np.array([1.0, 2.0, 0.3])
    target = best + np.array([0.0, -1.5, 0.0])  # a repeat 1.5 m down the y axis
    score = lambda t: -float(np.hypot(*(t[:2] - target[:2])))
    pivot = np.array([4.0, -1.0])
    rivals = rival_hypotheses(best, pivot, [0.0, np.pi / 2], _batch(score), 0.05, 0.3, 3.0, peaks_per_side=1)
    assert len(rivals) == 4 + 3
    assert min(np.hypot(*(r[:2] - target[:2])) for r in rivals[:4]) < 1e-9
    p_b = tf.apply(tf.invert(best), pivot)
    for k, turned in enumerate(rivals[4:], start=1):
        assert tf.wrap_angle(turned[2] - best[2] - k * np.pi / 2) == pytest.approx(0.0, abs=1e-9)
        # a turn about the pivot leaves the point of B that lands on the pivot in
        # place, up to the best offset within 0.45 m (here: toward `target`)
        plain = tf.compose(np.array([*(pivot - tf.rot(k * np.pi / 2) @ pivot), k * np.pi / 2]), best)
        offset = turned[:2] - plain[:2]
        assert np.all(np.abs(offset) <= 0.45 + 1e-9) and score(turned) >= score(plain)
        np.testing.assert_allclose(tf.apply(turned, p_b), pivot + offset, atol=1e-9)


def test_turned_rivals_take_the_best_placement_near_the_pivot():
    # A ring's symmetry centre is not exactly B's wall centroid: the turn is placed
    # where the score peaks, within reach of the pivot.
    from cslam.merge.search import rival_hypotheses

    best = np.array([1.0, 2.0, 0.3])
    pivot = np.array([4.0, -1.0])
    plain = tf.compose(np.array([*(pivot - tf.rot(np.pi) @ pivot), np.pi]), best)
    peak = plain + np.array([0.3, -0.2, 0.0])
    score = lambda t: -float(np.hypot(*(t[:2] - peak[:2]))) if abs(tf.wrap_angle(t[2] - peak[2])) < 0.1 else -99.0
    turned = rival_hypotheses(best, pivot, [], _batch(score), 0.05, 0.3, 3.0)[1]  # the 180 deg turn
    assert np.hypot(*(turned[:2] - peak[:2])) < 0.05 / 2 + 1e-9


def test_time_growth_takes_turns_and_gives_the_ratio_to_m_explore():
    rows = bm.time_growth(("ours", "mexplore"), radii_m=(3.0,), pairs_per_size=2)
    assert [r["method"] for r in rows] == ["ours", "mexplore"]
    ours, mexplore = rows
    assert ours["cells_per_side"] == mexplore["cells_per_side"] > 100
    assert mexplore["cpu_vs_mexplore"] == 1.0  # each pair over itself
    # how much dearer ours is belongs in the benchmark, not in a timed test
    assert np.isfinite(ours["cpu_vs_mexplore"]) and ours["cpu_vs_mexplore"] > 0 and ours["cpu_ms_per_pair_median"] > 0
    assert "cpu_vs_mexplore" not in bm.time_growth(("ours",), radii_m=(3.0,), pairs_per_size=1)[0]
