"""Map merging: walls that only touch from behind (no shared free space) are no overlap."""

from __future__ import annotations

import numpy as np
import pytest

from cslam.errors import InputError
from cslam.maps import OccupancyMap
from cslam.merge.benchmark import generate_pairs
from cslam.merge.verify import Verifier

RES = 0.05


def _wall_seen_from(side: int) -> OccupancyMap:
    """A 2 m wall along x (rows 40-41) with the free space it was seen from
    below it (side -1) or above it (side +1); the far side unknown."""
    lo = np.zeros((82, 60), np.float32)
    lo[40:42, 10:50] = 3.0
    if side < 0:
        lo[5:40, 10:50] = -2.0
    else:
        lo[42:77, 10:50] = -2.0
    return OccupancyMap(lo, RES, (0.0, 0.0))


def test_wall_touching_from_behind_is_contact_only_and_the_same_side_is_not():
    a = _wall_seen_from(-1)
    behind = Verifier(a, _wall_seen_from(+1)).check(np.zeros(3))
    same = Verifier(a, _wall_seen_from(-1)).check(np.zeros(3))
    assert behind.wall_agree_cells > 50 and behind.acceptance_index > 0.99
    assert behind.contact_only
    assert not same.contact_only
    assert same.wall_agree_cells == behind.wall_agree_cells


def test_merge_pair_refuses_two_rooms_laid_back_to_back():
    # Two different rooms that share one wall, each mapped only from inside. Laid
    # back to back the shared wall agrees perfectly and its jags pin the
    # along-wall shift, but no free cell is shared: no overlap, nothing fused.
    from cslam.merge.api import NO_OVERLAP, merge_pair

    def room(side: int) -> OccupancyMap:
        lo = np.zeros((140, 140), np.float32)
        if side < 0:
            lo[20:60, 20:120] = -2.0  # free inside, below the shared wall
            lo[18:20, 20:120] = 3.0
            lo[20:60, 18:20] = 3.0
            lo[20:60, 120:122] = 3.0
            lo[30:34, 40:44] = 3.0  # a pillar
        else:
            lo[62:88, 20:120] = -2.0  # free inside, above it (a shallower room)
            lo[88:90, 20:120] = 3.0
            lo[62:88, 18:20] = 3.0
            lo[62:88, 120:122] = 3.0
            lo[72:76, 95:99] = 3.0
        lo[60:62, 20:120] = 3.0  # the shared wall
        for c in range(30, 120, 17):  # its jags, each seen from its own side
            if side < 0:
                lo[56:60, c:c + 3] = 3.0
            else:
                lo[62:66, c + 8:c + 11] = 3.0
        return OccupancyMap(lo, RES, (0.0, 0.0))

    res = merge_pair(room(-1), room(+1), rng=np.random.default_rng(0))
    assert not res.accepted
    assert res.reason.startswith(NO_OVERLAP)


def test_lab_pair_whose_truth_was_crowded_out_by_contacts_now_merges():
    # World-raster benchmark pair 8 (lab, 57 % overlap): the true alignment passes
    # verification, but back-to-back contacts outranked it, and one of them, as a
    # rival, vetoed it. Left out of the ranking, the truth is found and accepted.
    from cslam.merge.benchmark import run_benchmark

    pairs = generate_pairs(100, 0, plan_source="worlds", worlds=("lab", "loop", "maze", "office"))
    row = run_benchmark([pairs[8]], methods=["ours"], seed=0)["rows"][0]
    assert row["kind"] == "overlap"
    assert row["accepted"] and row["success"], row


def test_benchmark_oracle_tells_a_search_miss_from_a_refusal(monkeypatch):
    # World-raster pair 6 (lab, 41 % overlap): every hypothesis of the usual search
    # is a contact. Without the wide search that follows, ours refuses it; with the
    # truth injected (the "oracle" pseudo-method) the verification accepts it, which
    # marks the failure as the search's.
    from cslam.merge import api
    from cslam.merge.benchmark import run_benchmark

    pairs = generate_pairs(100, 0, plan_source="worlds", worlds=("lab", "loop", "maze", "office"))
    monkeypatch.setattr(api, "_WIDE_SEARCH", None)
    rows = {r["method"]: r for r in run_benchmark([pairs[6]], methods=["ours", "oracle"], seed=0)["rows"]}
    assert rows["ours"]["kind"] == "overlap" and rows["ours"]["overlap"] >= 0.3
    assert not rows["ours"]["accepted"], rows["ours"]
    assert "shares free space" in rows["ours"]["reason"], rows["ours"]
    assert rows["oracle"]["success"], rows["oracle"]
    with pytest.raises(InputError, match="unknown method"):
        run_benchmark([pairs[6]], methods=["best"], seed=0)


def test_when_every_hypothesis_is_a_contact_a_wide_search_finds_the_truth():
    # The same lab pair: the usual search keeps 12 correlation peaks and all are
    # contacts (B's walls laid on A's outer walls from outside). Searching again
    # with room for 25 peaks per rotation reaches the truth, which passes the
    # wide search's stricter index (0.99) and is accepted within 1 deg / 5 cm.
    from cslam.merge import api
    from cslam.merge import transform as tf

    pair = generate_pairs(100, 0, plan_source="worlds", worlds=("lab", "loop", "maze", "office"))[6]
    res = api.merge_pair(pair.map_a, pair.map_b, rng=np.random.default_rng([0, 6]))
    assert res.accepted, res.reason
    assert res.acceptance_index >= api._WIDE_MIN_ACCEPTANCE
    rot, trans = tf.error(res.transform, pair.true_b_to_a, pair.map_b.known_centroid())
    assert np.rad2deg(rot) <= 1.0 and trans <= 0.05


def test_the_wide_search_reads_the_first_search_s_surfaces_and_gets_what_a_fresh_search_gets():
    # The lab pair of the test above: the wide search reads 25 peaks per rotation
    # from the surfaces the usual search made (its 3 were taken greedily, the rest
    # continue on the same suppressed surface), which must give exactly the
    # hypotheses, in order and score, of a search made afresh with the wide config.
    from dataclasses import replace

    from cslam.merge import api, search

    pair = generate_pairs(100, 0, plan_source="worlds", worlds=("lab", "loop", "maze", "office"))[6]
    wide = api._WIDE_SEARCH
    kept = search.PairSearch(pair.map_a, pair.map_b)
    first = kept.hypotheses()
    assert kept.reads_as(wide)
    read = kept.hypotheses(wide.peaks_per_rotation, wide.max_hypotheses)
    fresh = search.search_hypotheses(pair.map_a, pair.map_b, wide)
    assert len(read) == len(fresh) > len(first) == search.SearchConfig().max_hypotheses
    assert all(np.array_equal(t, u) and s == v for (t, s), (u, v) in zip(read, fresh))
    # reading again, fewer peaks: the usual search's own hypotheses, unchanged
    assert all(np.array_equal(t, u) and s == v for (t, s), (u, v) in zip(kept.hypotheses(), first))
    # a config that changes the surfaces themselves is not read from them
    assert not kept.reads_as(replace(wide, alpha=0.25))


def test_the_wide_search_asks_more_and_refuses_the_loop_rings_look_alike_corners(monkeypatch):
    # Two disjoint corners of the `loop` ring (tests/data/README.md): every usual
    # hypothesis is a contact, and the wide search then finds B's corner laid on
    # A's at the ring's half-turn alias, acceptance index 0.987. Testing 200
    # hypotheses instead of 12 makes a spurious pass likelier, so the wide
    # search's winner needs 0.99; at the usual 0.98 this false merge would go in.
    # Since session 25 the wall-feature check refuses it first, and the search,
    # which leaves free cells next to walls out, proposes it without the wide
    # search; the test of the wide search's limit turns both changes off.
    import json
    from dataclasses import replace
    from pathlib import Path

    from cslam.io.mapserver import load_map
    from cslam.merge import api, contradiction, search

    d = Path(__file__).resolve().parents[1] / "data" / "loop_corners"
    a, b = load_map(d / "a.yaml"), load_map(d / "b.yaml")
    assert json.loads((d / "truth.json").read_text())["kind"] == "disjoint"
    res = api.merge_pair(a, b, rng=np.random.default_rng([0, 12]))
    assert not res.accepted and "wall features" in res.reason, res.reason
    monkeypatch.setattr(contradiction, "MAX_FEATURES", 10**9)
    before = search.SearchConfig(free_margin_cells=0)
    pair_search = search.PairSearch
    monkeypatch.setattr(search, "PairSearch", lambda ga, gb, cfg=before, **kw: pair_search(ga, gb, cfg, **kw))
    monkeypatch.setattr(api, "_WIDE_SEARCH", replace(api._WIDE_SEARCH, free_margin_cells=0))
    res = api.merge_pair(a, b, rng=np.random.default_rng([0, 12]))
    assert not res.accepted
    assert "found only by the wide search" in res.reason, res.reason
    assert 0.98 <= res.acceptance_index < api._WIDE_MIN_ACCEPTANCE
    monkeypatch.setattr(api, "_WIDE_MIN_ACCEPTANCE", 0.98)
    assert api.merge_pair(a, b, rng=np.random.default_rng([0, 12])).accepted
