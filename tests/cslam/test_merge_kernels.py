"""Map merging's compiled kernels and its judging rules, checked against plain
references: the ICP matcher and normal equations, the verifier's counts, the
flipped-canvas spectra of the search, the rotation spectrum's accuracy, the
disagreement test, and the promotion of a rival that the maps prefer."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from scipy import fft as sfft

from cslam.maps import nonzero_cells
from cslam.merge import benchmark as bm
from cslam.merge import render, search
from cslam.merge import transform as tf
from cslam.merge.refine import _nearest_compatible, _normal_equations
from cslam.merge.verify import Verification, Verifier, clearly_more_disagreement

RES = 0.05


def _brute_nearest(moved, nb, gate, pts_a, na):
    out = np.full(len(moved), -1)
    for i, (p, n) in enumerate(zip(moved, nb)):
        d = np.linalg.norm(pts_a - p, axis=1)
        ok = (d <= gate) & ((na @ n > 0.3) | (np.abs(na).sum(axis=1) == 0) | (np.abs(n).sum() == 0))
        if ok.any():
            out[i] = int(np.argmin(np.where(ok, d, np.inf)))
    return out


def test_matcher_finds_the_nearest_compatible_cell_within_the_gate():
    rng = np.random.default_rng(4)
    occ = rng.random((40, 50)) < 0.15
    iy, ix = np.nonzero(occ)
    origin = np.array([-1.0, 2.0])
    pts_a = (np.stack([ix, iy], axis=1) + 0.5) * RES + origin
    ang = rng.uniform(0, 2 * np.pi, len(pts_a))
    na = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    na[rng.random(len(na)) < 0.2] = 0.0  # some cells see free space on both sides
    index = np.full(occ.shape, -1, np.int64)
    index[iy, ix] = np.arange(len(iy))
    moved = origin + rng.uniform(-0.1, [50 * RES + 0.1, 40 * RES + 0.1], size=(300, 2))
    bang = rng.uniform(0, 2 * np.pi, 300)
    nb = np.stack([np.cos(bang), np.sin(bang)], axis=1)
    nb[:30] = 0.0
    for gate_cells in (0.7, 1.5, 3.0):
        got = _nearest_compatible(moved, nb, gate_cells * RES, index, pts_a, na, origin[0], origin[1], RES)
        want = _brute_nearest(moved, nb, gate_cells * RES, pts_a, na)
        # ties between equidistant cells may go either way: compare distances
        assert np.array_equal(got >= 0, want >= 0)
        hit = got >= 0
        d_got = np.linalg.norm(pts_a[got[hit]] - moved[hit], axis=1)
        d_want = np.linalg.norm(pts_a[want[hit]] - moved[hit], axis=1)
        np.testing.assert_allclose(d_got, d_want, atol=1e-12)
        assert hit.sum() > 20  # the check above is not vacuous


def test_normal_equations_match_the_stacked_least_squares_rows():
    rng = np.random.default_rng(5)
    src = rng.normal(size=(200, 2))
    dst = src + rng.normal(0, 0.05, size=(200, 2))
    normal = rng.normal(size=(200, 2))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    normal[::4] = 0.0
    ata, atb, c = _normal_equations(src, dst, normal)
    c_ref = src.mean(axis=0)
    sc = src - c_ref
    plane = np.abs(normal).sum(axis=1) > 0
    n_p = normal[plane]
    rows = [np.column_stack([n_p, -n_p[:, 0] * sc[plane, 1] + n_p[:, 1] * sc[plane, 0]])]
    rhs = [np.einsum("nd,nd->n", n_p, dst[plane] - src[plane])]
    q = ~plane
    one, zero = np.ones(q.sum()), np.zeros(q.sum())
    rows += [np.column_stack([one, zero, -sc[q, 1]]), np.column_stack([zero, one, sc[q, 0]])]
    rhs += [dst[q, 0] - src[q, 0], dst[q, 1] - src[q, 1]]
    a, b = np.concatenate(rows), np.concatenate(rhs)
    np.testing.assert_allclose(c, c_ref, atol=1e-12)
    np.testing.assert_allclose(ata, a.T @ a, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(atb, a.T @ b, rtol=1e-10, atol=1e-10)


def _reference_check(verifier: Verifier, t: np.ndarray, stride: int) -> tuple:
    """The verifier's counts written with numpy masks (its former code path)."""
    pts, b = verifier._pts_b[::stride], verifier._cls_b[::stride]
    ixy = verifier._grid_a.cell_of(tf.apply(t, pts))
    ny, nx = verifier._code_a.shape
    inside = (ixy[:, 0] >= 0) & (ixy[:, 0] < nx) & (ixy[:, 1] >= 0) & (ixy[:, 1] < ny)
    a = np.zeros(len(ixy), np.int8)
    a[inside] = verifier._code_a[ixy[inside, 1], ixy[inside, 0]]
    known, b_occ = a != 0, b == 3
    wall = int(np.count_nonzero(b_occ & (a >= 2)))
    agree = wall + int(np.count_nonzero(~b_occ & known & (a != 3)))
    disagree = int(np.count_nonzero(b_occ & (a == 1))) + int(np.count_nonzero((b == 1) & (a == 3)))
    return tuple(k * stride for k in (agree, disagree, int(np.count_nonzero(known)), wall))


def test_verifier_counts_match_the_numpy_reference():
    pair = bm.generate_pairs(1, 3, no_overlap_fraction=0.0)[0]
    v = Verifier(pair.map_a, pair.map_b)
    rng = np.random.default_rng(6)
    for k in range(15):
        t = pair.true_b_to_a + (rng.normal(0, [0.4, 0.4, 0.1]) if k else 0.0)
        for stride in (1, 4, 16):
            got = v.check(t, stride)
            assert (got.agree_cells, got.disagree_cells, got.overlap_cells, got.wall_agree_cells) == _reference_check(v, t, stride)
    at_truth = v.check(pair.true_b_to_a)
    assert at_truth.acceptance_index > 0.98 and at_truth.overlap_cells > 1000


def test_batched_strided_checks_equal_one_check_each():
    pair = bm.generate_pairs(1, 3, no_overlap_fraction=0.0)[0]
    v = Verifier(pair.map_a, pair.map_b)
    rng = np.random.default_rng(8)
    ts = pair.true_b_to_a + rng.normal(0, [0.4, 0.4, 0.1], (40, 3))
    def fields(ver):  # a strided check's wall information is NaN, which equals nothing
        assert np.isnan(ver.wall_information_m)
        return dataclasses.replace(ver, wall_information_m=0.0)

    for stride in (4, 16):
        assert [fields(x) for x in v.check_many(ts, stride)] == [fields(v.check(t, stride)) for t in ts]
    with pytest.raises(ValueError, match="strided"):
        v.check_many(ts, 1)


def test_a_refiner_on_fewer_points_shares_a_and_refines_as_one_built_so():
    from cslam.merge.refine import IcpRefiner, surface_normals

    pair = bm.generate_pairs(1, 3, no_overlap_fraction=0.0)[0]
    (occ_a, free_a), (occ_b, free_b) = render.masks(pair.map_a), render.masks(pair.map_b)
    pts_b = render.points_of(occ_b, pair.map_b)
    normals = (surface_normals(occ_a, free_a), surface_normals(occ_b, free_b))
    full = IcpRefiner(occ_a, pair.map_a.origin_xy, pts_b, RES, *normals)
    start = pair.true_b_to_a + np.array([0.08, -0.05, 0.02])
    for k in (300, 1000):
        built = IcpRefiner(occ_a, pair.map_a.origin_xy, pts_b, RES, *normals, max_points=k)
        shared = full.with_max_points(k)
        assert len(shared._pts_b) <= k and shared._index_a is full._index_a
        t_built, f_built = built.refine(start)
        t_shared, f_shared = shared.refine(start)
        assert np.array_equal(t_built, t_shared) and f_built == f_shared
    assert len(pts_b) > 2500 and np.array_equal(full._pts_b, pts_b[::2])  # the shared copies left it as it was


def test_strong_gradients_are_numpy_s_hypot_and_mask_bit_for_bit():
    rng = np.random.default_rng(9)
    gx = (rng.standard_normal((60, 70)) * rng.random((60, 70)) ** 6).astype(np.float32)
    gy = (rng.standard_normal((60, 70)) * rng.random((60, 70)) ** 6).astype(np.float32)
    mag = np.hypot(gx, gy)
    keep = mag > np.float32(1e-3)
    assert 0 < keep.sum() < keep.size
    got = search._strong_gradients(gx, gy, np.float32(1e-3))
    for a, b in zip(got, (gx[keep], gy[keep], mag[keep])):
        assert a.dtype == np.float32 and np.array_equal(a, b)


def test_orientation_bins_are_numpy_s_remainder_and_bincount_bit_for_bit():
    rng = np.random.default_rng(11)
    pi32 = np.float32(np.pi)
    edges = np.array([-pi32, pi32, -0.0, 0.0, np.nextafter(pi32, 0), -np.nextafter(pi32, 0), 1e-30, -1e-30], np.float32)
    ang = np.concatenate([edges, rng.uniform(-np.pi, np.pi, 200_000).astype(np.float32)])
    ang = np.clip(ang, -pi32, pi32)
    mag = rng.random(ang.size).astype(np.float32)
    for nbins in (180, 360, 720):
        want = np.bincount(np.minimum(((ang % np.pi) * (nbins / np.pi)).astype(np.int64), nbins - 1), weights=mag, minlength=nbins)
        got = search._orientation_bins(ang, mag, nbins)
        assert got.dtype == np.float64 and np.array_equal(got, want)


def test_nonzero_cells_equal_numpy_s_nonzero():
    rng = np.random.default_rng(12)
    for shape, fill in (((60, 70), 0.03), ((1, 9), 0.5), ((9, 1), 0.5), ((0, 5), 0.5), ((5, 0), 0.5), ((40, 40), 0.0), ((40, 40), 1.0)):
        mask = rng.random(shape) < fill
        for m in (mask, mask[:, ::2], mask.T):
            want, got = np.nonzero(m), nonzero_cells(m)
            assert len(got) == 2 and all(g.dtype == w.dtype and np.array_equal(g, w) for g, w in zip(got, want))


def test_flipped_canvas_spectrum_equals_the_canvas_turned_180_degrees():
    rng = np.random.default_rng(7)
    img = (rng.random((37, 52)) < 0.2).astype(np.float32)
    size = int(np.ceil(np.hypot(*img.shape))) + 2
    shape = (sfft.next_fast_len(60 + size), sfft.next_fast_len(45 + size))
    a1 = sfft.rfft2(rng.random((60, 45)).astype(np.float32), shape)
    a2 = sfft.rfft2(rng.random((60, 45)).astype(np.float32), shape)
    yaw = 0.7
    canvas, _ = search._rotate_into_canvas(img, yaw, size)
    free, _ = search._rotate_into_canvas(1.0 - img, yaw, size)
    phase = (np.exp(2j * np.pi * (size - 1) * np.fft.fftfreq(shape[0]))[:, None] * np.exp(2j * np.pi * (size - 1) * np.fft.rfftfreq(shape[1]))[None, :]).astype(a1.dtype)
    direct, flip = search._products(a1, a2, sfft.rfft2(canvas, shape), sfft.rfft2(free, shape), np.float32(0.5), phase)
    turned, m = search._rotate_into_canvas(img, yaw + np.pi, size)
    turned_free, _ = search._rotate_into_canvas(1.0 - img, yaw + np.pi, size)
    want_flip = a1 * np.conj(sfft.rfft2(turned, shape)) - 0.5 * a2 * np.conj(sfft.rfft2(turned_free, shape))
    want_direct = a1 * np.conj(sfft.rfft2(canvas, shape)) - 0.5 * a2 * np.conj(sfft.rfft2(free, shape))
    scale = np.abs(want_flip).max()
    assert np.abs(flip - want_flip).max() < 1e-4 * scale
    assert np.abs(direct - want_direct).max() < 1e-4 * scale
    np.testing.assert_allclose(search._canvas_affine(img.shape, yaw + np.pi, size), m, atol=1e-12)


def test_rotation_spectrum_is_within_half_a_degree_on_robot_maps():
    pairs = bm.generate_pairs(12, 21, no_overlap_fraction=0.0)

    def errors_deg(cfg: search.SearchConfig) -> np.ndarray:
        out = []
        for p in pairs:
            cands = search.rotation_candidates(render.masks(p.map_a)[0], render.masks(p.map_b)[0], cfg)
            out.append(min(np.rad2deg(abs(tf.wrap_angle(c - p.true_b_to_a[2]))) for c in cands))
        return np.array(out)

    err = errors_deg(search.SearchConfig())
    assert err.max() <= 0.5 and np.median(err) <= 0.3
    # the former 1-cell blur leans rastered walls towards the grid axes
    old = errors_deg(search.SearchConfig(rotation_sigma_cells=1.0))
    assert np.median(old) >= 1.0 and old.max() >= 2.0


def _v(agree: int, disagree: int) -> Verification:
    n = agree + disagree
    return Verification(agree / n, agree, disagree, n, 0.5, agree // 20)


def test_disagreement_test_separates_rates_and_not_noise():
    # a corridor slide: 175 disagreeing of 9358 against 8 of 8305
    assert clearly_more_disagreement(_v(9183, 175), _v(8297, 8))
    assert not clearly_more_disagreement(_v(8297, 8), _v(9183, 175))
    # the same rate on two overlaps: noise, not evidence
    assert not clearly_more_disagreement(_v(5862, 4), _v(6009, 5))
    assert not clearly_more_disagreement(_v(12000, 20), _v(6000, 10))
    # 14 against 9 on similar overlaps is within chance; 28 against 8 is not
    assert not clearly_more_disagreement(_v(8815, 14), _v(8596, 9))
    assert clearly_more_disagreement(_v(6432, 28), _v(6379, 8))
    assert not clearly_more_disagreement(_v(100, 0), _v(100, 0))


def test_loop_world_rival_that_the_maps_prefer_is_promoted(monkeypatch):
    from cslam.merge import api
    from cslam.merge.api import merge_pair

    pair = bm.generate_pairs(4, 2, plan_source="worlds", worlds=("loop",), no_overlap_fraction=0.0)[3]
    centroid = pair.map_b.known_centroid()
    res = merge_pair(pair.map_a, pair.map_b)
    assert res.accepted, res.reason
    rot_err, trans_err = tf.error(res.transform, pair.true_b_to_a, centroid)
    assert rot_err <= np.deg2rad(1.0) and trans_err <= 0.05
    # without promotion the search's winner is a wrong slide, and its rival rejects it
    monkeypatch.setattr(api, "_promote", lambda *a, **k: None)
    res = merge_pair(pair.map_a, pair.map_b)
    assert not res.accepted and "repetitive structure" in res.reason
    rot_err, trans_err = tf.error(res.transform, pair.true_b_to_a, centroid)
    assert trans_err > 0.25


def test_dataclass_fields_of_a_verification_are_plain_ints():
    # the compiled counter returns numba ints: the result must stay JSON-friendly
    pair = bm.generate_pairs(1, 3, no_overlap_fraction=0.0)[0]
    v = Verifier(pair.map_a, pair.map_b).check(pair.true_b_to_a)
    for f in dataclasses.fields(v):
        assert type(getattr(v, f.name)) in (int, float), f.name
    back = json.loads(json.dumps(dataclasses.asdict(v)))
    assert back["overlap_cells"] == v.overlap_cells > 1000
