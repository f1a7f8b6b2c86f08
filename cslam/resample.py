"""Weights in log space, effective sample size, low-variance resampling."""

from __future__ import annotations

import numpy as np


def normalize_log_weights(log_w: np.ndarray, gain: float = 1.0) -> np.ndarray:
    """Normalised weights exp(gain * (log_w - max)) / sum, finite for any finite input.

    Args:
        log_w: (N,) log weights (-inf allowed for dead particles, not all of them).
        gain: GMapping's smoothing, 1 / (ogain * N); 1.0 for plain normalisation.
    Returns:
        (N,) weights summing to 1.
    Raises:
        ValueError: if no weight is finite.
    """
    lw = np.asarray(log_w, dtype=np.float64)
    finite = np.isfinite(lw)
    if not finite.any():
        raise ValueError("normalize_log_weights: no finite log weight")
    lw = np.where(finite, lw, -np.inf)
    w = np.exp(gain * (lw - lw[finite].max()))
    return w / w.sum()


def neff(weights: np.ndarray) -> float:
    """Effective sample size 1 / sum(w^2) of normalised weights."""
    w = np.asarray(weights, dtype=np.float64)
    return float(1.0 / np.sum(w * w))


def low_variance_resample(weights: np.ndarray, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Systematic (low-variance) resampling: one uniform draw, n evenly spaced pointers.

    Args:
        weights: (N,) normalised weights.
        rng: generator for the single offset.
        n: how many to draw (default N).
    Returns:
        (n,) int64 indices of the chosen particles, in increasing order.
    """
    w = np.asarray(weights, dtype=np.float64)
    n = w.size if n is None else int(n)
    cdf = np.cumsum(w)
    cdf[-1] = 1.0  # guard against round-off leaving the last pointer unmatched
    pointers = (rng.random() + np.arange(n)) / n
    return np.searchsorted(cdf, pointers, side="right").astype(np.int64)
