"""sim.trail.Trail: a bounded buffer of the newest driven positions."""

import numpy as np
import pytest

from sim.trail import Trail


def test_trail_keeps_exactly_the_newest_points_in_order():
    trail = Trail(max_points=5)
    ref = []
    for k in range(23):  # crosses the compaction point (10 rows) twice
        xy = (float(k), -0.5 * k)
        trail.append(np.array([*xy, 9.0]))  # a pose: only x, y are kept
        ref.append(xy)
        assert len(trail) == min(k + 1, 5)
        np.testing.assert_array_equal(trail.points(), np.array(ref[-5:]))


def test_trail_memory_is_bounded_and_points_are_copies():
    trail = Trail(max_points=100)
    for k in range(10_000):
        trail.append((k, k))
    assert trail._xy.nbytes == 2 * 100 * 2 * 8
    pts = trail.points()
    pts[:] = -1.0
    assert trail.points()[-1, 0] == 9999.0


def test_trail_refuses_a_non_positive_length():
    with pytest.raises(ValueError, match="max_points"):
        Trail(0)
