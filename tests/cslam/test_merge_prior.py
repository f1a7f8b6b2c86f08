"""Prior hypotheses: an alignment accepted at an earlier exchange is tried again, and judged again.

The `loop_contacts` maps (tests/data/README.md) are a pair the search alone misses
although the truth fits them at acceptance index 0.9997; the `office_twin` maps are
two look-alike rooms whose alias only the contradiction check refuses.
"""

from pathlib import Path

import numpy as np
import pytest

from cslam.errors import InputError
from cslam.io.mapserver import load_map
from cslam.merge import api, contradiction
from cslam.merge import transform as tf

DATA = Path(__file__).resolve().parents[1] / "data"
LOOP_TRUTH = np.array([8.3, 2.3, np.pi / 2])  # B -> A from the true start poses


def _loop_maps():
    return load_map(DATA / "loop_contacts" / "robot_0.yaml"), load_map(DATA / "loop_contacts" / "robot_1.yaml")


def test_search_alone_misses_the_loop_pair():
    # the premise of the next test: on these maps the search proposes no hypothesis near the truth
    a, b = _loop_maps()
    res = api.merge_pair(a, b)
    assert not res.accepted, res.transform
    assert api.verify.Verifier(a, b).check(LOOP_TRUTH).acceptance_index > 0.999


@pytest.mark.parametrize("offset", [(0.0, 0.0, 0.0), (0.12, -0.08, np.deg2rad(1.5))])
def test_an_earlier_alignment_is_found_again(offset):
    # an earlier exchange's alignment, a little off as earlier maps make it, is refined onto these maps
    a, b = _loop_maps()
    res = api.merge_pair(a, b, prior_hypotheses=[LOOP_TRUTH + np.array(offset)])
    assert res.accepted, res.reason
    rot, trans = tf.error(res.transform, LOOP_TRUTH, np.zeros(2))
    # the SLAM maps themselves are a few cm off each other at the true start poses
    assert np.rad2deg(rot) < 1.0 and trans < 0.10, (np.rad2deg(rot), trans, res.transform)


def test_a_prior_passes_the_same_checks(monkeypatch):
    # the look-alike rooms' alias, as a merge without the contradiction check accepts it
    a, b = load_map(DATA / "office_twin" / "robot_0.yaml"), load_map(DATA / "office_twin" / "robot_1.yaml")
    with monkeypatch.context() as m:
        m.setattr(contradiction, "MAX_CONTRADICTED_M", np.inf)
        alias = api.merge_pair(a, b)
    assert alias.accepted
    res = api.merge_pair(a, b, prior_hypotheses=[alias.transform])
    assert not res.accepted and "free space" in res.reason, res.reason


def test_merge_maps_passes_priors_per_pair():
    a, b = _loop_maps()
    assert not api.merge_maps([a, b], ["a", "b"]).transforms[1].accepted
    out = api.merge_maps([a, b], ["a", "b"], prior_pairs={(0, 1): LOOP_TRUTH})
    t = out.transforms[1]
    assert t.accepted
    rot, trans = tf.error(np.array([t.dx, t.dy, t.dyaw]), LOOP_TRUTH, np.zeros(2))
    assert np.rad2deg(rot) < 1.0 and trans < 0.10


@pytest.mark.parametrize("bad", [np.array([1.0, np.nan, 0.0]), np.array([1.0, 2.0])])
def test_bad_prior_hypothesis_is_refused(bad):
    a, b = _loop_maps()
    with pytest.raises(InputError, match="prior hypothesis"):
        api.merge_pair(a, b, prior_hypotheses=[bad])


@pytest.mark.parametrize("key", [(1, 0), (0, 2), (0,)])
def test_prior_for_a_pair_that_is_not_one_is_refused(key):
    a, b = _loop_maps()
    with pytest.raises(InputError, match="prior for pair"):
        api.merge_maps([a, b], prior_pairs={key: LOOP_TRUTH})
