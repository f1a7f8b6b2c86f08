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
    iy, ix = np.nonzero(grid_b.known())
    return tf.error(est, true, grid_b.centres_of(np.stack([ix, iy], axis=1)).mean(axis=0))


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


def test_cycle_check_drops_the_weakest_inconsistent_edge():
    class E:
        def __init__(self, t, conf):
            self.transform, self.confidence, self.accepted = np.array(t, float), conf, True

    pairs = {(0, 1): E([1, 0, 0], 0.9), (1, 2): E([1, 0, 0], 0.8), (0, 2): E([2.5, 0, 0], 0.5)}
    to_ref, _, dropped = spanning_alignment(3, pairs, 0, [np.zeros(2)] * 3)
    assert dropped == [(0, 2)]
    assert np.allclose(to_ref[2], [2.0, 0.0, 0.0])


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
