"""A pair fused at earlier exchanges is kept at a slightly lower acceptance index.

`loop_kept` (tests/data/README.md): the final maps of a 600-particle `loop`
run whose exchanges fused the true alignment at 70 and 80 s; on these maps the
truth agrees at acceptance index 0.978, under the 0.98 a new merge needs.
"""

import numpy as np
import pytest

from cslam.merge import api, verify
from cslam.merge import transform as tf
from cslam.merge.confirm import PairConfirmation
from cslam.pipeline import merge_exchange
from tests.cslam.run_maps import LOOP_TRUTH, robot_maps

KEY = ("robot_0", "robot_1")


def _near_the_truth(res, b) -> bool:
    rot, trans = tf.error(res.transform, LOOP_TRUTH, b.known_centroid())
    return np.rad2deg(rot) <= 1.0 and trans <= 0.05


def test_a_new_merge_of_the_bent_maps_is_refused_by_its_index():
    a, b = robot_maps("loop_kept")
    res = api.merge_pair(a, b)
    assert not res.accepted and "acceptance index" in res.reason, res.reason
    assert _near_the_truth(res, b)
    assert api.KEEP_MIN_ACCEPTANCE <= res.acceptance_index < verify.MIN_ACCEPTANCE


def test_a_fused_alignment_is_kept_at_the_lower_index():
    a, b = robot_maps("loop_kept")
    res = api.merge_pair(a, b, kept_hypotheses=[LOOP_TRUTH])
    assert res.accepted and res.kept and "kept" in res.reason, res.reason
    assert _near_the_truth(res, b)
    assert res.acceptance_index < verify.MIN_ACCEPTANCE


@pytest.mark.parametrize("kept", [
    LOOP_TRUTH + np.array([0.6, 0.0, 0.0]),  # 0.6 m off: another alignment
    LOOP_TRUTH + np.array([0.0, 0.0, np.radians(8.0)]),
    LOOP_TRUTH + np.array([0.0, 0.0, np.pi]),  # the ring's half-turn alias
])
def test_the_lower_index_holds_only_near_the_kept_alignment(kept):
    a, b = robot_maps("loop_kept")
    res = api.merge_pair(a, b, kept_hypotheses=[kept])
    assert not res.accepted and not res.kept, res.reason


def test_an_exchange_keeps_a_fused_pair_without_moving_its_alignment():
    maps = list(robot_maps("loop_kept"))
    fused_t = LOOP_TRUTH + np.array([0.03, -0.02, np.radians(0.3)])  # as an earlier exchange left it
    confirmation = PairConfirmation(fused={KEY: fused_t.copy()})
    res = merge_exchange(maps, list(KEY), confirmation, "ours", seed=4, index=15)
    pair = res.pairs[(0, 1)]
    assert pair.accepted and pair.kept, pair.reason
    assert res.transforms[1].accepted
    # the hysteresis stays anchored to the alignment a full acceptance fused
    np.testing.assert_array_equal(confirmation.fused[KEY], fused_t)
    # without that history the same maps merge nothing
    fresh = merge_exchange(maps, list(KEY), PairConfirmation(), "ours", seed=4, index=15)
    assert not fresh.transforms[1].accepted


def test_merge_maps_checks_the_kept_pairs_keys():
    a, b = robot_maps("loop_kept")
    with pytest.raises(api.InputError, match="kept alignment for pair"):
        api.merge_maps([a, b], kept_pairs={(1, 0): LOOP_TRUTH})
