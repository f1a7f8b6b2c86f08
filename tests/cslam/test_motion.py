"""Odometry motion model: sample mean and covariance match GMapping's noise terms."""

import numpy as np

from cslam.config import MotionConfig
from cslam.motion import OdometryMotionModel, compose, relative, wrap


def test_compose_and_relative_are_inverse():
    rng = np.random.default_rng(1)
    a = rng.uniform(-3, 3, (50, 3))
    b = rng.uniform(-3, 3, (50, 3))
    back = compose(a, relative(a, b))
    assert np.allclose(back[:, :2], b[:, :2]) and np.allclose(wrap(back[:, 2] - b[:, 2]), 0)


def test_noise_std_follows_the_four_terms():
    m = OdometryMotionModel(MotionConfig(srr=0.1, srt=0.2, str=0.3, stt=0.4), np.random.default_rng(0))
    std = m.noise_std(np.array([1.0, 0.5, 0.2]))
    sxy = 0.03
    assert np.allclose(std, [0.1 * 1.0 + 0.3 * 0.2 + sxy * 0.5, 0.1 * 0.5 + 0.3 * 0.2 + sxy * 1.0,
                             0.4 * 0.2 + 0.2 * np.hypot(1.0, 0.5)])


def test_sample_mean_and_covariance_match_the_model():
    cfg = MotionConfig(srr=0.1, srt=0.2, str=0.1, stt=0.2)
    m = OdometryMotionModel(cfg, np.random.default_rng(42))
    start = np.array([2.0, -1.0, 0.7])
    odom_old = np.array([10.0, 5.0, -0.3])
    delta = np.array([0.5, 0.1, 0.15])
    odom_new = compose(odom_old, delta)
    n = 200_000
    out = m.sample(np.tile(start, (n, 1)), odom_old, odom_new)
    d = relative(np.tile(start, (n, 1)), out)  # the noisy increment in the particle's frame
    expected_std = m.noise_std(delta)
    assert np.allclose(d.mean(0), delta, atol=4 * expected_std / np.sqrt(n) + 1e-9)
    cov = np.cov(d.T)
    assert np.allclose(np.sqrt(np.diag(cov)), expected_std, rtol=0.01)
    corr = cov / np.outer(np.sqrt(np.diag(cov)), np.sqrt(np.diag(cov)))
    assert np.all(np.abs(corr[np.triu_indices(3, 1)]) < 0.01)  # independent terms


def test_no_motion_no_noise_and_same_seed_same_samples():
    m1 = OdometryMotionModel(MotionConfig(), np.random.default_rng(3))
    m2 = OdometryMotionModel(MotionConfig(), np.random.default_rng(3))
    p = np.zeros((10, 3))
    o = np.array([1.0, 2.0, 0.3])
    assert np.allclose(m1.sample(p, o, o), 0.0) and np.allclose(m2.sample(p, o, o), 0.0)
    o2 = compose(o, np.array([0.3, 0.0, 0.1]))
    a, b = m1.sample(p, o, o2), m2.sample(p, o, o2)
    assert np.array_equal(a, b) and a.std(0)[0] > 0
