"""`cslam plot-noise`: the LDS-01 error model against the datasheet bands.

Writes ``noise_model.png`` (bias and 2 sigma vs distance for a few
reflectivities and a few drawn units, return probability, intensity, with
the datasheet accuracy / precision bands) and ``metrics.json`` with the
per-band figures: the nominal unit's model values, Monte Carlo estimates
from sampled readings, and the worst band usage over drawn units and every
surface that returns.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from cslam.commands.common import add_common, prepare_out, write_json

REFLECTIVITIES = (0.1, 0.5, 0.9)
# The datasheet's two bands, then finer sub-bands of the far one (m).
BANDS_M = ((0.12, 0.5), (0.5, 3.5), (0.5, 1.0), (1.0, 2.0), (2.0, 3.0), (3.0, 3.5))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_common(parser, default_out="out/plot-noise")
    parser.add_argument("--profile", default="lds01", help="sensor profile name or YAML path (default lds01)")
    parser.add_argument("--units", type=int, default=5, help="drawn units to plot (default 5)")
    parser.add_argument("--check-units", type=int, default=200,
                        help="drawn units for the worst-case band usage (default 200)")
    parser.add_argument("--samples", type=int, default=5000,
                        help="sampled readings per distance for the Monte Carlo figures (default 5000)")


def _band_figures(prof, nominal, units, lo, hi, samples, rng) -> dict:
    from sim.noise import envelope

    d = np.linspace(lo, hi, 15)
    d[-1] = np.nextafter(hi, lo)  # bands are [lo, hi)
    far = lo >= prof.datasheet.band_split_m
    acc = prof.accuracy_band_m(d)
    prec = prof.precision_band_m(d)
    bias = nominal.bias_m(d, 0.5, 0.0)
    std = nominal.std_m(d, 0.5, 0.0)
    mean_err, std_err = [], []
    for dist in d:
        m = nominal.measure(np.full(samples, dist), 0.5, 0.0, rng=rng)
        r = m.ranges_m[m.ranges_m > 0].astype(np.float64) - dist
        mean_err.append(r.mean() if r.size else np.nan)
        std_err.append(r.std() if r.size else np.nan)
    mean_err, std_err = np.array(mean_err), np.array(std_err)
    usage_bias, usage_std = 0.0, 0.0
    for unit in units:
        b, s = envelope(unit, d)
        usage_bias = max(usage_bias, float(np.nanmax(b / acc)))
        usage_std = max(usage_std, float(np.nanmax(2.0 * s / prec)))
    out = {
        "band_m": [lo, hi],
        "datasheet_accuracy_m" if not far else "datasheet_accuracy_frac":
            prof.datasheet.accuracy_near_m if not far else prof.datasheet.accuracy_far_frac,
        "datasheet_precision_2sigma_m" if not far else "datasheet_precision_2sigma_frac":
            prof.datasheet.precision_near_m if not far else prof.datasheet.precision_far_frac,
        "nominal_bias_min_m": float(bias.min()),
        "nominal_bias_max_m": float(bias.max()),
        "nominal_std_max_m": float(std.max()),
        "sampled_abs_bias_max_m": float(np.nanmax(np.abs(mean_err))),
        "sampled_std_max_m": float(np.nanmax(std_err)),
        "sampled_abs_bias_max_frac_of_band": float(np.nanmax(np.abs(mean_err) / acc)),
        "sampled_2sigma_max_frac_of_band": float(np.nanmax(2.0 * std_err / prec)),
        "worst_unit_abs_bias_frac_of_band": usage_bias,
        "worst_unit_2sigma_frac_of_band": usage_std,
    }
    if far:
        out["nominal_bias_max_frac_of_range"] = float(np.max(np.abs(bias) / d))
        out["sampled_std_max_frac_of_range"] = float(np.nanmax(std_err / d))
    return out


def _plot(prof, nominal, shown_units, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = np.linspace(prof.min_range_m, prof.max_range_m, 400)
    acc_mm, prec_mm = prof.accuracy_band_m(d) * 1e3, prof.precision_band_m(d) * 1e3

    def returns(unit, rho, theta):
        return unit.return_prob(d, rho, theta) / (1 - prof.dropout.random_prob) >= 0.5

    fig, axes = plt.subplots(2, 2, figsize=(12, 9), constrained_layout=True)
    ax = axes[0, 0]
    ax.fill_between(d, -acc_mm, acc_mm, color="0.9", label="datasheet accuracy band")
    for rho in REFLECTIVITIES:
        b = np.where(returns(nominal, rho, 0.0), nominal.bias_m(d, rho, 0.0) * 1e3, np.nan)
        ax.plot(d, b, label=f"rho={rho}, incidence 0 deg")
    b60 = np.where(returns(nominal, 0.5, np.radians(60)), nominal.bias_m(d, 0.5, np.radians(60)) * 1e3, np.nan)
    ax.plot(d, b60, "--", label="rho=0.5, incidence 60 deg")
    ax.set(title="Systematic bias, nominal unit (gaps: no return)", xlabel="true range d (m)", ylabel="bias (mm)")
    ax.legend(fontsize=8)

    ax = axes[0, 1]
    ax.fill_between(d, -acc_mm, acc_mm, color="0.9", label="datasheet accuracy band")
    for i, unit in enumerate(shown_units):
        ax.plot(d, unit.bias_m(d, 0.5, 0.0) * 1e3, label=f"unit {i}")
    ax.plot(d, nominal.bias_m(d, 0.5, 0.0) * 1e3, "k--", label="nominal")
    ax.set(title="Per-unit bias curves (rho=0.5, incidence 0 deg)", xlabel="true range d (m)", ylabel="bias (mm)")
    ax.legend(fontsize=8)

    ax = axes[1, 0]
    ax.fill_between(d, 0, prec_mm, color="0.9", label="datasheet precision band (2 sigma)")
    for rho in REFLECTIVITIES:
        s = np.where(returns(nominal, rho, 0.0), 2 * nominal.std_m(d, rho, 0.0) * 1e3, np.nan)
        ax.plot(d, s, label=f"rho={rho}")
    for i, unit in enumerate(shown_units):
        ax.plot(d, 2 * unit.std_m(d, 0.5, 0.0) * 1e3, ":", lw=1, label=f"unit {i}, rho=0.5" if i == 0 else None)
    ax.set(title="Random part: 2 sigma", xlabel="true range d (m)", ylabel="2 sigma (mm)")
    ax.legend(fontsize=8)

    ax = axes[1, 1]
    for rho in REFLECTIVITIES:
        ax.plot(d, nominal.return_prob(d, rho, 0.0), label=f"P(return), rho={rho}")
    ax.set(title="Return probability and intensity (incidence 0 deg)", xlabel="true range d (m)",
           ylabel="return probability (1)", ylim=(0, 1.05))
    ax2 = ax.twinx()
    for rho in REFLECTIVITIES:
        ax2.plot(d, nominal.intensity_mean(d, rho, 0.0), ":", label=f"intensity, rho={rho}")
    ax2.set(ylabel="mean intensity (counts)", yscale="log")
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=8, loc="lower left")
    fig.suptitle(f"{prof.name} error model ({prof.source.name}) vs datasheet bands")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(args: argparse.Namespace) -> int:
    from cslam.progress import progress_bar

    from sim.noise import SensorUnit, load_profile

    for name in ("units", "check_units", "samples"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    prof = load_profile(args.profile)
    out = prepare_out(args.out)
    rng = np.random.default_rng(args.seed)
    nominal = SensorUnit.nominal(prof)
    shown = [SensorUnit.draw(prof, rng) for _ in range(args.units)]
    checked = [SensorUnit.draw(prof, rng) for _ in range(args.check_units)]
    sample_rng = np.random.default_rng([args.seed, 1])
    bands = [
        _band_figures(prof, nominal, checked, lo, hi, args.samples, sample_rng)
        for lo, hi in progress_bar(BANDS_M, desc="bands")
    ]
    png = out / "noise_model.png"
    _plot(prof, nominal, shown, png)
    metrics = {
        "profile": str(prof.source),
        "seed": args.seed,
        "check_units": args.check_units,
        "samples_per_distance": args.samples,
        "nominal_bias_at_1m_m": float(nominal.bias_m(1.0, 0.5, 0.0)),
        "nominal_bias_at_3m_m": float(nominal.bias_m(3.0, 0.5, 0.0)),
        "nominal_std_at_1m_m": float(nominal.std_m(1.0, 0.5, 0.0)),
        "nominal_std_at_3m_m": float(nominal.std_m(3.0, 0.5, 0.0)),
        "bands": bands,
        "within_datasheet": all(b["worst_unit_abs_bias_frac_of_band"] <= 1.0
                                and b["worst_unit_2sigma_frac_of_band"] <= 1.0 for b in bands),
        "plot": png.name,
    }
    write_json(out / "metrics.json", metrics)
    for b in bands:
        print(f"{b['band_m'][0]:.2f}-{b['band_m'][1]:.2f} m: nominal bias {b['nominal_bias_min_m'] * 1e3:+.1f}.."
              f"{b['nominal_bias_max_m'] * 1e3:+.1f} mm, std <= {b['nominal_std_max_m'] * 1e3:.1f} mm; "
              f"worst unit uses {b['worst_unit_abs_bias_frac_of_band']:.0%} of the accuracy band, "
              f"{b['worst_unit_2sigma_frac_of_band']:.0%} of the precision band")
    print(f"wrote {png} and {out / 'metrics.json'}")
    return 0
