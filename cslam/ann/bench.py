"""Benchmark of the sensor model's run-time cost (called by `cslam bench`)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np


def bench_inference(model_name: str = "default", robots: int = 4, beams: int = 360, repeats: int = 2000, seed: int = 0) -> dict[str, Any]:
    """Time `correct` on one scan per robot (median and fastest of `repeats` calls).

    Returns:
        ``ms_per_scan_batch`` (R scans of n beams), ``us_per_beam``, and the
        identity model's time in the same run as ``identity_ms_per_scan_batch``
        with the ratio ``ann_over_identity``.
    """
    from cslam.sensor_model import IdentitySensorModel, load_sensor_model

    model = load_sensor_model(model_name)
    rng = np.random.default_rng(seed)
    ranges = rng.uniform(0.12, 3.5, (robots, beams)).astype(np.float32)
    ranges[rng.random(ranges.shape) < 0.1] = 0.0
    inten = rng.uniform(100, 4000, (robots, beams)).astype(np.float32)

    mins: dict[int, float] = {}

    def median_ms(m: Any) -> float:
        m.correct(ranges, inten)
        times = np.empty(repeats)
        for i in range(repeats):
            t0 = time.perf_counter()
            m.correct(ranges, inten)
            times[i] = time.perf_counter() - t0
        mins[id(m)] = float(times.min() * 1000.0)
        return float(np.median(times) * 1000.0)

    ann_ms = median_ms(model)
    ann_min_ms = mins[id(model)]
    ident_ms = median_ms(IdentitySensorModel())
    return {
        "model": model_name,
        "robots": robots,
        "beams": beams,
        "ms_per_scan_batch": ann_ms,
        "ms_per_scan_batch_min": ann_min_ms,
        "us_per_beam": ann_ms * 1000.0 / (robots * beams),
        "identity_ms_per_scan_batch": ident_ms,
        "ann_over_identity": ann_ms / ident_ms if ident_ms > 0 else None,
    }
