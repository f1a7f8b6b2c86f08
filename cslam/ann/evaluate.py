"""Error figures of raw and corrected ranges per range band, against truth and the noise floor.

Per band of true range (0.12-0.5, 0.5-1, 1-2, 2-3.5 m) and overall:
``rmse_raw_m``, ``rmse_corrected_m``, ``rmse_floor_m`` (the debiased range:
what is left when the systematic bias is gone), MAE and mean bias (signed,
measured - true) of each, and ``removable_error_removed`` =
1 - (MSE_corrected - MSE_floor) / (MSE_raw - MSE_floor), the fraction of the
removable (systematic) error the model took out; null where the floor is
unknown or nothing was removable.
"""

from __future__ import annotations

from typing import Any

import numpy as np

BANDS_M: tuple[tuple[float, float], ...] = ((0.12, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 3.5))


def _stats(err: np.ndarray) -> dict[str, float]:
    return {
        "rmse": float(np.sqrt(np.mean(err**2))),
        "mae": float(np.mean(np.abs(err))),
        "bias": float(np.mean(err)),
        "mse": float(np.mean(err**2)),
    }


def band_metrics(true_m: np.ndarray, raw_m: np.ndarray, corrected_m: np.ndarray, debiased_m: np.ndarray) -> dict[str, Any]:
    """Metrics per band and overall (key "all"); see the module docstring."""
    true_m = np.asarray(true_m, dtype=np.float64)
    out: dict[str, Any] = {}
    bands = [("all", (BANDS_M[0][0], BANDS_M[-1][1]))] + [(f"{a:g}-{b:g}m", (a, b)) for a, b in BANDS_M]
    for name, (lo, hi) in bands:
        m = (true_m >= lo) & (true_m < hi) if name != "all" else (true_m >= lo) & (true_m <= hi)
        if not m.any():
            out[name] = {"rows": 0}
            continue
        t = true_m[m]
        raw = _stats(np.asarray(raw_m, np.float64)[m] - t)
        cor = _stats(np.asarray(corrected_m, np.float64)[m] - t)
        deb = np.asarray(debiased_m, np.float64)[m]
        has_floor = bool(np.all(np.isfinite(deb)))
        flo = _stats(deb - t) if has_floor else None
        entry: dict[str, Any] = {
            "rows": int(m.sum()),
            "rmse_raw_m": raw["rmse"],
            "rmse_corrected_m": cor["rmse"],
            "rmse_floor_m": flo["rmse"] if flo else None,
            "mae_raw_m": raw["mae"],
            "mae_corrected_m": cor["mae"],
            "mean_bias_raw_m": raw["bias"],
            "mean_bias_corrected_m": cor["bias"],
            "mean_bias_ratio": abs(cor["bias"]) / abs(raw["bias"]) if abs(raw["bias"]) > 0 else None,
        }
        if flo and raw["mse"] - flo["mse"] > 0:
            entry["removable_error_removed"] = 1.0 - (cor["mse"] - flo["mse"]) / (raw["mse"] - flo["mse"])
        else:
            entry["removable_error_removed"] = None
        out[name] = entry
    return out


def targets_met(metrics: dict[str, Any], removed_min: float = 0.7, bias_ratio_max: float = 0.25) -> dict[str, Any]:
    """The issue's acceptance checks: removed >= 70 % overall and per band from 0.5 m; |bias| < 1/4 of raw per band."""
    checks: dict[str, Any] = {}
    for name, e in metrics.items():
        if not e.get("rows"):
            continue
        if name == "all" or not name.startswith("0.12"):
            r = e.get("removable_error_removed")
            checks[f"removed_{name}"] = None if r is None else bool(r >= removed_min)
        if name != "all":
            br = e.get("mean_bias_ratio")
            checks[f"bias_quarter_{name}"] = None if br is None else bool(br < bias_ratio_max)
    checks["all_met"] = all(v is not False for v in checks.values())
    return checks


def plot_measured_vs_true(ds: Any, corrected_m: np.ndarray, model: Any, path: Any, max_points: int = 20000, seed: int = 0) -> None:
    """PNG: range error (measured - true) against true range, raw and corrected, with the learned correction."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rng = np.random.default_rng(seed)
    n = len(ds)
    idx = rng.choice(n, size=min(n, max_points), replace=False) if n else np.zeros(0, dtype=int)
    t = ds["true_m"][idx]
    fig, ax = plt.subplots(figsize=(7, 4.5))
    ax.scatter(t, (ds["raw_m"][idx] - t) * 1000, s=1, alpha=0.25, label="raw - true")
    ax.scatter(t, (corrected_m[idx] - t) * 1000, s=1, alpha=0.25, label="corrected - true")
    if model is not None and hasattr(model, "correction_from_features") and n:
        grid = np.linspace(0.12, 3.5, 200)
        inten = np.full_like(grid, float(np.median(ds["intensity"])))
        corr = model.correction_from_features(grid, inten, np.zeros_like(grid), np.zeros_like(grid))
        ax.plot(grid + corr, -corr * 1000, "k-", lw=1.5, label="minus learned correction (median intensity, head-on)")
    ax.axhline(0, color="grey", lw=0.5)
    if n:
        # Mixed pixels at depth edges are rare outliers of a metre; keep the bulk in view.
        errs = np.concatenate([ds["raw_m"][idx] - t, corrected_m[idx] - t]) * 1000
        lo, hi = np.percentile(errs, [0.5, 99.5])
        pad = 0.15 * (hi - lo)
        ax.set_ylim(lo - pad, hi + pad)
    ax.set_xlabel("true range (m)")
    ax.set_ylabel("error (mm); 99 % of points shown")
    ax.legend(markerscale=8, fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
