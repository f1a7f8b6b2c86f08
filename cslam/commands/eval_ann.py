"""`cslam eval-ann MODEL DATA [DATA ...] --out DIR`: per-band error of raw vs corrected vs floor.

MODEL is a model folder or `default` (the shipped LDS-01 model). Writes
`metrics.json` (bands: rmse_raw_m, rmse_corrected_m, rmse_floor_m, MAE, mean
bias, removable_error_removed; the issue's targets), and `measured_vs_true.png`.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cslam.commands.common import add_common, prepare_out, write_json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model", help="model folder, or 'default'")
    parser.add_argument("data", nargs="+", type=Path, help="data set folder(s)")
    parser.add_argument("--units", default="", help="evaluate only these unit ids")
    parser.add_argument("--worlds", default="", help="evaluate only these worlds")
    add_common(parser, default_out="out/ann_eval")


def main(args: argparse.Namespace) -> int:
    import numpy as np

    from cslam.ann.dataset import load_datasets
    from cslam.ann.evaluate import band_metrics, plot_measured_vs_true, targets_met
    from cslam.errors import InputError
    from cslam.sensor_model import AnnSensorModel, load_sensor_model

    ds = load_datasets(args.data)
    model = load_sensor_model(args.model, profile=ds.profile)
    if not isinstance(model, AnnSensorModel):
        raise InputError(f"{args.model}: eval-ann needs one ANN model folder or 'default'")
    if args.units:
        ds = ds.subset(np.isin(ds["unit_id"], [int(u) for u in args.units.split(",")]))
    if args.worlds:
        ds = ds.subset(np.isin(ds.row_world_names(), [w.strip() for w in args.worlds.split(",")]))
    if len(ds) == 0:
        raise InputError(f"{args.data[0]}: no rows to evaluate (after --units/--worlds)")
    corr = ds["raw_m"] + model.correction_from_features(ds["raw_m"], ds["intensity"], ds["angle_rad"], ds["incidence_est_rad"])
    bands = band_metrics(ds["true_m"], ds["raw_m"], corr, ds["debiased_m"])
    trained = model.config.get("metrics", {})
    overlap_units = sorted(set(ds.unit_ids) & set(trained.get("train_units", []) + trained.get("val_units", [])))
    metrics = {"model": str(args.model), "data": [str(p) for p in args.data], "rows": len(ds),
               "units": ds.unit_ids, "worlds": ds.world_names, "units_seen_in_training": overlap_units,
               "bands": bands, "targets": targets_met(bands)}
    out = prepare_out(args.out)
    write_json(out / "metrics.json", metrics)
    plot_measured_vs_true(ds, corr, model, out / "measured_vs_true.png", seed=args.seed)
    a = bands["all"]
    removed = a.get("removable_error_removed")
    print(f"eval-ann: {len(ds)} rows, RMSE raw {a['rmse_raw_m'] * 1000:.2f} mm -> corrected {a['rmse_corrected_m'] * 1000:.2f} mm"
          + (f" (floor {a['rmse_floor_m'] * 1000:.2f} mm, {removed * 100:.1f} % of removable error removed)" if removed is not None else "")
          + f" -> {out}")
    return 0
