"""The wall information test of merge verification (`cslam.merge.constraint`)."""

from __future__ import annotations

import numpy as np
import pytest

from cslam.maps import OccupancyMap
from cslam.merge import constraint, verify
from cslam.merge import transform as tf

RES = 0.05


def _room_map(walls: list[tuple[slice, slice]], shape: tuple[int, int] = (120, 200)) -> OccupancyMap:
    """Free everywhere (log-odds -3) but the given wall blocks (+3)."""
    lo = np.full(shape, -3.0)
    for rows, cols in walls:
        lo[rows, cols] = 3.0
    return OccupancyMap(lo, RES, (0.0, 0.0))


def _weakest_cells(grid: OccupancyMap, t: np.ndarray = np.zeros(3)) -> float:
    v = verify.Verifier(grid, grid)
    return constraint.weakest(v.information(t)[0])


def test_straight_wall_tensor_is_its_normal_outer_product():
    occ = np.zeros((60, 120), bool)
    occ[30, 10:110] = True  # a wall along x: its normal is y
    tens = constraint.wall_tensors(occ)
    _, ix = np.nonzero(occ)
    inner = (ix > 20) & (ix < 100)  # away from the wall's ends
    np.testing.assert_allclose(tens[inner], np.tile([0.0, 0.0, 1.0], (int(inner.sum()), 1)), atol=1e-3)
    np.testing.assert_allclose(tens[:, 0] + tens[:, 2], 1.0, atol=1e-9)


def test_l_corner_of_80_cells_passes_and_a_corridor_of_300_does_not():
    corner = _room_map([(slice(20, 21), slice(20, 60)), (slice(20, 60), slice(20, 21))])  # 79 wall cells
    v = verify.Verifier(corner, corner).check(np.zeros(3))
    assert v.wall_agree_cells == 79 and v.overlap_cells > 20000 and v.acceptance_index == 1.0
    # 0.745 m for two 2 m walls, within 2 cm
    assert abs(v.wall_information_m - 0.745) < 0.02
    assert v.passes()
    assert not v.passes(min_wall_agree_cells=150)  # what the count said
    corridor = _room_map([(slice(40, 41), slice(20, 170)), (slice(60, 61), slice(20, 170))])  # 2 x 150 cells
    v = verify.Verifier(corridor, corridor).check(np.zeros(3))
    assert v.wall_agree_cells == 300 and v.acceptance_index == 1.0
    # the wall ends' cells only: under 3 cells behind the slide along it, under a quarter of the bound
    assert v.wall_information_m < 0.15 < verify.MIN_WALL_INFORMATION_M / 4
    assert not v.passes()


def test_information_is_unchanged_by_a_quarter_turn_of_map_b():
    rng = np.random.default_rng(3)
    lo = np.where(rng.random((90, 110)) < 0.05, 3.0, -3.0)
    lo[10, 5:100] = 3.0
    lo[10:80, 50] = 3.0
    a = OccupancyMap(lo, RES, (0.0, 0.0))
    nx = lo.shape[1]
    # np.rot90: B's cell (row i, col j) is A's (row j, col nx-1-i), so p_A = R(90 deg) p_B + (nx res, 0)
    b = OccupancyMap(np.rot90(lo, k=1), RES, (0.0, 0.0))
    t_b_to_a = np.array([nx * RES, 0.0, np.pi / 2])
    h_ab, k_ab = verify.Verifier(a, b).information(t_b_to_a)
    h_aa, k_aa = verify.Verifier(a, a).information(np.zeros(3))
    assert k_ab == k_aa
    np.testing.assert_allclose(np.linalg.eigvalsh(h_ab), np.linalg.eigvalsh(h_aa), rtol=1e-6, atol=1e-6)


def _reference_information(pts, tens, code_a, origin, res, t):
    """The information matrix written with numpy (rows of the point-to-line Jacobian)."""
    moved = tf.apply(t, pts)
    ixy = np.floor((moved - np.asarray(origin)) / res).astype(int)
    ny, nx = code_a.shape
    inside = (ixy[:, 0] >= 0) & (ixy[:, 0] < nx) & (ixy[:, 1] >= 0) & (ixy[:, 1] < ny)
    hit = np.zeros(len(pts), bool)
    hit[inside] = code_a[ixy[inside, 1], ixy[inside, 0]] >= 2
    p = moved[hit]
    c = p.mean(axis=0)
    lever = max(np.sqrt(np.mean(np.sum((p - c) ** 2, axis=1))), 0.5 * res)
    r = tf.rot(t[2])
    h = np.zeros((3, 3))
    for q, (sxx, sxy, syy) in zip(p, tens[hit]):
        s = r @ np.array([[sxx, sxy], [sxy, syy]]) @ r.T
        m = np.array([-(q[1] - c[1]), q[0] - c[0]]) / lever
        j = np.zeros((3, 3))
        j[:2, :2] = s
        j[:2, 2] = j[2, :2] = s @ m
        j[2, 2] = m @ s @ m
        h += j
    return h, int(hit.sum())


def test_information_kernel_matches_the_numpy_reference():
    from cslam.merge import benchmark as bm

    pair = bm.generate_pairs(1, 4, no_overlap_fraction=0.0)[0]
    v = verify.Verifier(pair.map_a, pair.map_b)
    rng = np.random.default_rng(8)
    for k in range(6):
        t = pair.true_b_to_a + (rng.normal(0, [0.2, 0.2, 0.05]) if k else 0.0)
        got, n = v.information(t)
        want, n_ref = _reference_information(v._wall_pts_b, v._wall_tens_b, v._code_a, pair.map_a.origin_xy, RES, t)
        assert n == n_ref and n > 50
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)


def test_strided_check_has_no_information_and_never_passes():
    corner = _room_map([(slice(20, 21), slice(20, 60)), (slice(20, 60), slice(20, 21))])
    v = verify.Verifier(corner, corner).check(np.zeros(3), stride=4)
    assert np.isnan(v.wall_information_m) and not v.passes()


def test_no_agreeing_wall_gives_zero_information():
    a = _room_map([(slice(20, 21), slice(20, 60))])
    h, k = verify.Verifier(a, a).information(np.array([100.0, 100.0, 0.0]))  # far outside A
    assert k == 0 and not h.any() and constraint.weakest(h) == 0.0


@pytest.mark.parametrize("yaw", [0.3, 2.0])
def test_corridor_stays_degenerate_when_turned(yaw):
    # the weak direction is a property of the walls' shape, not of the grid axes
    occ = np.zeros((200, 200), bool)
    d = np.array([np.cos(yaw), np.sin(yaw)])
    for off in (-10, 10):
        s = np.arange(-70, 70, 0.5)
        xy = 100 + np.outer(s, d) + off * np.array([-d[1], d[0]])
        occ[np.round(xy[:, 1]).astype(int), np.round(xy[:, 0]).astype(int)] = True
    lo = np.where(occ, 3.0, -3.0)
    g = OccupancyMap(lo, RES, (0.0, 0.0))
    weak = _weakest_cells(g)
    k = int(occ.sum())
    assert k > 250 and weak < 0.05 * k
