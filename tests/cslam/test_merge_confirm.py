"""A run fuses a robot pair's alignment only once two map exchanges in a row accept it.

The `maze` case (tests/data/maze_starts): at 10 s each robot has mapped only
its start cell, and the two start cells are images of each other under a
180 deg turn about the maze's centre, so `merge_pair` accepts the two maps laid
on each other, 9 m off. At 20 s the same alignment is refused.
"""

import numpy as np
import pytest

from cslam.maps import OccupancyMap
from cslam.merge import api
from cslam.merge import transform as tf
from cslam.merge.confirm import HELD, ConfirmConfig, PairConfirmation, same_alignment
from cslam.pipeline import merge_exchange
from tests.cslam.run_maps import robot_maps

# robot_1's map into robot_0's, from the spawns robot_0 (0.8, 0.8, 0) and robot_1 (7.2, 7.2, pi)
MAZE_TRUTH = np.array([6.4, 6.4, np.pi])
KEY = ("robot_0", "robot_1")


def _maze(t_s: int) -> list[OccupancyMap]:
    return list(robot_maps(f"maze_starts/t{t_s}"))


def _grid_b() -> OccupancyMap:
    log_odds = np.zeros((40, 40))
    log_odds[10:30, 10:30] = -2.0
    return OccupancyMap(log_odds, 0.05, (0.0, 0.0))  # known centroid (1.0, 1.0)


def _pair(transform, accepted=True):
    return api.PairResult(np.array(transform, dtype=np.float64), 0.9, 0.99, accepted,
                          "accepted" if accepted else api.NO_OVERLAP)


def test_a_first_acceptance_is_held_and_the_next_near_one_fuses():
    c = PairConfirmation()
    b = _grid_b()
    first = c.review(KEY, _pair([1.0, 2.0, 0.5]), b)
    assert not first.accepted and first.reason.startswith(HELD) and "index 0.990" in first.reason
    np.testing.assert_array_equal(first.transform, [1.0, 2.0, 0.5])
    assert [list(t) for t in c.priors(KEY)] == [[1.0, 2.0, 0.5]]
    # 0.2 m and 3 deg away at B's centroid: the same alignment
    second = c.review(KEY, _pair([1.2, 2.0, 0.5 + np.radians(3.0)]), b)
    assert second.accepted and second.reason == "accepted"
    assert KEY in c.fused and KEY not in c.held
    # once fused, a near acceptance is fused at once
    assert c.review(KEY, _pair([1.25, 2.05, 0.55]), b).accepted


@pytest.mark.parametrize("moved", [[1.4, 2.0, 0.5], [1.0, 2.0, 0.5 + np.radians(8.0)]])
def test_an_acceptance_elsewhere_starts_over(moved):
    c = PairConfirmation()
    b = _grid_b()
    c.review(KEY, _pair([1.0, 2.0, 0.5]), b)
    again = c.review(KEY, _pair(moved), b)
    assert not again.accepted and "at 1 exchange(s) in a row" in again.reason
    np.testing.assert_array_equal(c.held[KEY][0], moved)
    # a fused pair accepted far from its alignment is held too, and both are tried next time
    c.review(KEY, _pair(moved), b)
    assert KEY in c.fused
    far = c.review(KEY, _pair([5.0, 5.0, 2.0]), b)
    assert not far.accepted and len(c.priors(KEY)) == 2


def test_a_refusal_between_two_acceptances_resets_the_count():
    c = PairConfirmation()
    b = _grid_b()
    c.review(KEY, _pair([1.0, 2.0, 0.5]), b)
    refused = _pair([1.0, 2.0, 0.5], accepted=False)
    assert c.review(KEY, refused, b) is refused and KEY not in c.held
    assert not c.review(KEY, _pair([1.0, 2.0, 0.5]), b).accepted


def test_three_exchanges_and_one():
    b = _grid_b()
    three = PairConfirmation(ConfirmConfig(exchanges=3))
    assert [three.review(KEY, _pair([1.0, 2.0, 0.5]), b).accepted for _ in range(4)] == [False, False, True, True]
    one = PairConfirmation(ConfirmConfig(exchanges=1))
    assert one.review(KEY, _pair([1.0, 2.0, 0.5]), b).accepted


def test_state_round_trip():
    c = PairConfirmation()
    b = _grid_b()
    c.review(KEY, _pair([1.0, 2.0, 0.5]), b)
    c.review(KEY, _pair([1.0, 2.0, 0.5]), b)
    c.review(("robot_0", "robot_2"), _pair([3.0, 0.0, 1.0]), b)
    d = PairConfirmation()
    d.load_state(c.state())
    assert set(d.fused) == {KEY} and set(d.held) == {("robot_0", "robot_2")}
    assert d.held[("robot_0", "robot_2")][1] == 1
    assert d.review(("robot_0", "robot_2"), _pair([3.0, 0.0, 1.0]), b).accepted


@pytest.mark.parametrize("kw", [dict(exchanges=0), dict(exchanges=1.5), dict(max_shift_m=0.0), dict(max_turn_deg=-1.0)])
def test_bad_config_is_refused(kw):
    with pytest.raises(ValueError, match="merge confirm"):
        ConfirmConfig(**kw)


def test_same_alignment_compares_at_b_s_centre():
    centre = np.array([10.0, 0.0])
    # a 2 deg turn about B's origin moves a point 10 m away by 0.35 m
    assert not same_alignment(np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, np.radians(2.0)]), centre, ConfirmConfig())
    assert same_alignment(np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, np.radians(2.0)]), np.zeros(2), ConfirmConfig())
    # angles compared across the wrap
    assert same_alignment(np.array([0.0, 0.0, np.pi - 0.01]), np.array([0.0, 0.0, -np.pi + 0.01]), np.zeros(2), ConfirmConfig())


def test_the_maze_start_alias_passes_alone_and_is_never_fused_in_a_run():
    a, b = _maze(10)
    alone = api.merge_pair(a, b)
    assert alone.accepted and alone.acceptance_index > 0.98, alone.reason
    _rot, trans = tf.error(alone.transform, MAZE_TRUTH, b.known_centroid())
    assert trans > 3.0, trans  # the two start cells laid on each other

    def placements(exchanges):
        conf = PairConfirmation(ConfirmConfig(exchanges=exchanges))
        out = []
        for k, t_s in enumerate((10, 20)):
            res = merge_exchange(_maze(t_s), list(KEY), conf, "ours", 0, k)
            out.append((res.transforms[1].accepted, res.pairs[(0, 1)].reason))
        return out

    held, refused = placements(2)
    assert held[0] is False and held[1].startswith(HELD)
    assert refused[0] is False and refused[1].startswith(api.NO_OVERLAP)
    # judged alone, the first exchange places robot_1 on the alias
    assert placements(1)[0] == (True, "accepted")
