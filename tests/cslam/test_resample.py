"""Resampling: unbiased, low variance, N_eff right, weights normalised and finite."""

import numpy as np
import pytest

from cslam.resample import low_variance_resample, neff, normalize_log_weights


def test_counts_match_weights_over_many_draws():
    w = np.array([0.05, 0.4, 0.15, 0.3, 0.1])
    rng = np.random.default_rng(0)
    counts = np.zeros(5)
    draws = 4000
    for _ in range(draws):
        idx = low_variance_resample(w, rng)
        c = np.bincount(idx, minlength=5)
        # Low variance: each count is floor or ceil of N * w.
        assert np.all((c == np.floor(5 * w)) | (c == np.ceil(5 * w)))
        counts += c
    assert np.allclose(counts / (draws * 5), w, atol=0.01)


def test_resample_many_particles_unbiased():
    rng = np.random.default_rng(7)
    w = rng.random(300) ** 4
    w /= w.sum()
    counts = sum(np.bincount(low_variance_resample(w, rng), minlength=300) for _ in range(500))
    assert np.abs(counts / 500 - 300 * w).max() < 0.1


def test_neff_uniform_and_degenerate():
    assert neff(np.full(40, 1 / 40)) == pytest.approx(40)
    assert neff(np.eye(1, 40)[0]) == pytest.approx(1)
    assert neff(np.array([0.5, 0.5, 0.0, 0.0])) == pytest.approx(2)


def test_normalise_in_log_space_stays_finite():
    lw = np.array([-1e6, -1e6 + 1.0, -np.inf, -1e6 - 800.0])
    w = normalize_log_weights(lw)
    assert np.all(np.isfinite(w)) and w.sum() == pytest.approx(1.0)
    assert w[1] / w[0] == pytest.approx(np.e) and w[2] == 0.0
    g = normalize_log_weights(lw, gain=0.5)
    assert g[1] / g[0] == pytest.approx(np.exp(0.5))
    with pytest.raises(ValueError):
        normalize_log_weights(np.array([-np.inf, np.nan]))
