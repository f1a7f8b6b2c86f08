"""Map merging on large maps (the search's large-map mode): the two halves of the real fr079 log."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cslam.io.mapserver import load_map
from cslam.maps import OccupancyMap
from cslam.merge import render, search
from cslam.merge import transform as tf
from cslam.merge.api import merge_pair

DATA = Path(__file__).resolve().parents[1] / "data" / "fr079_halves"


@pytest.fixture(scope="module")
def halves():
    a = load_map(DATA / "half_a.yaml")
    b = load_map(DATA / "half_b.yaml")
    ref = np.array(json.loads((DATA / "reference.json").read_text())["reference_b_to_a"])
    return a, b, ref, b.known_centroid()


def test_fr079_halves_merge_at_the_whole_log_alignment(halves):
    # Before the large-map mode the search never proposed this alignment (its best
    # hypothesis was 91 deg / 22 m off, and nothing was merged).
    a, b, ref, at = halves
    res = merge_pair(a, b)
    rot, trans = tf.error(res.transform, ref, at)
    assert res.accepted, res.reason
    assert np.rad2deg(rot) < 0.5 and trans < 0.05
    assert res.acceptance_index > 0.98


def test_fr079_halves_merge_the_other_way_round(halves):
    a, b, ref, _ = halves
    res = merge_pair(b, a)
    rot, trans = tf.error(res.transform, tf.invert(ref), a.known_centroid())
    assert res.accepted, res.reason
    assert np.rad2deg(rot) < 0.5 and trans < 0.05


def test_fr079_half_against_a_mirrored_half_is_refused(halves):
    # A mirror image is no rigid transform of the building: same wall statistics,
    # nothing to merge.
    a, b, _, _ = halves
    mirrored = OccupancyMap(np.ascontiguousarray(b.log_odds[:, ::-1]), b.resolution_m, b.origin_xy)
    assert not merge_pair(a, mirrored).accepted


def test_large_mode_changes_the_search_on_large_maps_only():
    from dataclasses import replace

    from cslam.merge import benchmark as bm

    off = replace(search.SearchConfig(), large_factor=1000)

    def same(p):
        a, b = search.search_hypotheses(p.map_a, p.map_b), search.search_hypotheses(p.map_a, p.map_b, off)
        return len(a) == len(b) and all(np.array_equal(t, u) and s == v for (t, s), (u, v) in zip(a, b))

    small = bm.generate_pairs(2, 0, no_overlap_fraction=0.0)  # ~300 cells a side: factor 2
    assert all(max(p.map_a.shape + p.map_b.shape) <= 400 for p in small)
    assert all(same(p) for p in small)
    large = bm.large_pairs(2, 0)  # ~550 cells: factor 3 and up
    assert not any(same(p) for p in large)


def test_rotation_offsets_keep_flip_pairs_adjacent_and_step_one_block_at_the_reach():
    occ = np.zeros((401, 401), bool)
    occ[200, :] = True  # a 20 m wall: 95th percentile of distances from its centre 190 cells, 9.5 m
    yaws = [0.3, 0.3 + np.pi, 1.0, 1.0 + np.pi]
    # 0.25 m blocks: one block at 9.5 m is 1.51 deg, past the 1.5 deg covered: no offsets
    assert search._with_rotation_offsets(yaws, occ, 0.05, 5, 1.5) == yaws
    # 0.10 m blocks: step 0.60 deg, k = -2..2 around each pair
    out = search._with_rotation_offsets(yaws, occ, 0.05, 2, 1.5)
    assert len(out) == len(yaws) * 5
    assert all(np.isclose(out[i + 1] - out[i], np.pi) for i in range(0, len(out), 2))
    assert np.isclose(out[2] - out[0], 0.10 / 9.5)
    assert np.isclose(out[4], 0.3)
    # only the best `peaks` pairs get them
    assert len(search._with_rotation_offsets(yaws, occ, 0.05, 2, 1.5, peaks=1)) == 2 * 5 + 2


def test_free_space_in_wall_blocks_is_dropped_only_when_asked():
    occ = np.zeros((20, 20), bool)
    free = np.ones((20, 20), bool)
    occ[10, :] = True
    free[10, :] = False
    o1, f1 = render.coarse_layers(occ, free, 1, sigma=0)
    o1b, f1b = render.coarse_layers(occ, free, 1, sigma=0, free_in_wall_blocks=False)
    assert np.array_equal(f1, f1b) and np.array_equal(o1, o1b)  # a cell is never both
    _, f5 = render.coarse_layers(occ, free, 5, sigma=0)
    _, f5b = render.coarse_layers(occ, free, 5, sigma=0, free_in_wall_blocks=False)
    assert np.isclose(f5[2, 0], 0.8)  # the wall's block: 20 of its 25 cells free
    assert f5b[2, 0] == 0.0 and f5b[0, 0] == 1.0


def test_large_pairs_are_large_maps_and_merge():
    from cslam.merge import benchmark as bm

    pairs = bm.large_pairs(3, 0)
    cfg = search.SearchConfig()
    for p in pairs:
        side = max(p.map_a.shape + p.map_b.shape)
        assert int(round(side / cfg.coarse_cells)) >= cfg.large_factor
    overlapping = [p for p in pairs if p.overlap >= 0.3]
    assert overlapping
    for p in overlapping:
        res = merge_pair(p.map_a, p.map_b)
        rot, trans = tf.error(res.transform, p.true_b_to_a, p.map_b.known_centroid())
        assert res.accepted and rot <= bm.SUCCESS_ROT_RAD and trans <= bm.SUCCESS_TRANS_M
