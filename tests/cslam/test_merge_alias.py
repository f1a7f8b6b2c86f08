"""A nearly symmetric world: the merge must not accept the 180 deg alias of the truth.

The maps are two robots' SLAM maps of the `loop` ring (tests/data/README.md). The
search's winner there is the ring turned by 180 deg (10.8 m off at the robots'
start); the truth, found as its turned rival, explains every wall the alias
explains without its 206 contradicting cells once refined as fully as a winner.
"""

import numpy as np
import pytest

from cslam.merge import api
from cslam.merge import transform as tf
from tests.cslam.run_maps import LOOP_TRUTH, robot_maps


# seed 1: the truth is found among the alias's turned rivals but stops short under
# their cheap refinement; seed 6: B's wall centroid is 0.33 m from the ring's
# symmetry centre, so the plain turn about it misses the truth's walls altogether.
@pytest.mark.parametrize("folder", ["loop_alias", "loop_alias_s6"])
def test_turned_alias_of_a_symmetric_ring_is_not_the_merge(folder):
    a, b = robot_maps(folder)
    res = api.merge_pair(a, b)
    assert res.accepted, res.reason
    rot, trans = tf.error(res.transform, LOOP_TRUTH, np.zeros(2))
    # The SLAM maps themselves are a few cm off each other at the true start poses.
    assert np.rad2deg(rot) < 1.0 and trans < 0.10, (np.rad2deg(rot), trans, res.transform)
