"""Scan-time odometry (`filter.laser_lag_s`): the pose a scan is matched from is the odometry at t - lag."""

from dataclasses import replace

import numpy as np
import pytest

from cslam.config import config_from_dict, get_profile
from cslam.errors import InputError
from cslam.rbpf import Rbpf
from cslam.scan import ScanSpec


def _filter(lag_s: float) -> Rbpf:
    cfg = get_profile("turtlebot3").with_particles(3)
    cfg = replace(cfg, filter=replace(cfg.filter, laser_lag_s=lag_s, temporal_update=-1.0))
    return Rbpf(ScanSpec.lds01(), cfg, 0)


def _feed(f: Rbpf, odom: np.ndarray, t: np.ndarray) -> np.ndarray:
    scan = np.full(360, 2.0)
    for o, tk in zip(odom, t):
        f.update(o, scan, float(tk))
    return f.scan_odometry()


def test_lag_interpolates_between_readings_and_holds_when_longer_than_the_gap():
    t = np.array([0.0, 0.2, 0.4, 0.5])
    # Straight at 1 m/s along x, then a turn in place.
    odom = np.array([[0.0, 0.0, 0.0], [0.2, 0.0, 0.0], [0.4, 0.0, 0.0], [0.4, 0.0, 0.3]])
    used = _feed(_filter(0.05), odom, t)
    assert used.shape == (4, 3)
    np.testing.assert_allclose(used[0], odom[0], atol=1e-12)  # no reading before the first
    np.testing.assert_allclose(used[1], [0.15, 0.0, 0.0], atol=1e-12)  # 0.05 s before, at 1 m/s
    np.testing.assert_allclose(used[2], [0.35, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(used[3], [0.4, 0.0, 0.15], atol=1e-12)  # half of the 0.1 s turn
    # A lag longer than the gap holds the previous reading's odometry.
    held = _feed(_filter(0.5), odom, t)
    np.testing.assert_allclose(held[1:], odom[:-1], atol=1e-12)


def test_no_lag_keeps_the_given_odometry_and_the_filter_path():
    t = np.arange(6) * 0.2
    odom = np.column_stack([np.arange(6) * 0.3, np.zeros(6), np.arange(6) * 0.05])
    a, b = _filter(0.0), _filter(0.0)
    np.testing.assert_array_equal(_feed(a, odom, t), odom)
    _feed(b, odom, t)
    assert np.array_equal(a.poses, b.poses)
    # With a lag the particles end where the lagged odometry says (0.1 s at 1.5 m/s behind).
    c = _filter(0.1)
    used = _feed(c, odom, t)
    np.testing.assert_allclose(used[-1, 0], odom[-1, 0] - 0.15, atol=0.01)


def test_lag_config_is_validated_and_loadable():
    cfg = config_from_dict({"filter": {"laser_lag_s": 0.12}})
    assert cfg.filter.laser_lag_s == pytest.approx(0.12)
    assert get_profile("sick").filter.laser_lag_s == 0.0  # no lag assumed by default
    with pytest.raises(InputError, match="laser_lag_s"):
        config_from_dict({"filter": {"laser_lag_s": -0.1}})
