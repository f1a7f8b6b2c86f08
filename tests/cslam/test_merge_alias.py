"""A nearly symmetric world: the merge must not accept the 180 deg alias of the truth.

The maps are two robots' SLAM maps of the `loop` ring (tests/data/README.md). The
search's winner there is the ring turned by 180 deg (10.8 m off at the robots'
start); the truth, found as its turned rival, explains every wall the alias
explains without its 206 contradicting cells once refined as fully as a winner.
"""

from pathlib import Path

import numpy as np
import pytest

from cslam.io.mapserver import load_map
from cslam.merge import api
from cslam.merge import transform as tf

DATA = Path(__file__).resolve().parents[1] / "data"
TRUTH = np.array([8.3, 2.3, np.pi / 2])  # B -> A from the true start poses (both runs)


# seed 1: the truth is found among the alias's turned rivals but stops short under
# their cheap refinement; seed 6: B's wall centroid is 0.33 m from the ring's
# symmetry centre, so the plain turn about it misses the truth's walls altogether.
@pytest.mark.parametrize("folder", ["loop_alias", "loop_alias_s6"])
def test_turned_alias_of_a_symmetric_ring_is_not_the_merge(folder):
    a, b = load_map(DATA / folder / "robot_0.yaml"), load_map(DATA / folder / "robot_1.yaml")
    res = api.merge_pair(a, b)
    assert res.accepted, res.reason
    rot, trans = tf.error(res.transform, TRUTH, np.zeros(2))
    # The SLAM maps themselves are a few cm off each other at the true start poses.
    assert np.rad2deg(rot) < 1.0 and trans < 0.10, (np.rad2deg(rot), trans, res.transform)
