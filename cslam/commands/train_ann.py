"""`cslam train-ann DATA [DATA ...] --algo lm|adam --out MODEL_DIR`: train the ANN sensor model.

Splits by unit and world (`--test-units`, `--test-worlds`; validation takes
whole training units), trains with Levenberg-Marquardt or Adam with early
stopping on validation, saves `model.pt` + `config.json`, a learning-curve
PNG and `metrics.json` (training summary, validation and test band metrics).
`--units` keeps only those units' rows (a per-unit model from that unit's
own calibration data).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cslam.commands.common import add_common, prepare_out, write_json


def _ints(text: str) -> list[int]:
    return [int(v) for v in str(text).split(",") if v.strip()] if text else []


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("data", nargs="+", type=Path, help="data set folder(s) made by gen-data")
    parser.add_argument("--algo", choices=("lm", "adam"), default="lm")
    parser.add_argument("--hidden", default="16,16", help="hidden layer sizes, comma-separated")
    parser.add_argument("--features", default="raw_m,intensity,incidence_est_rad",
                        help="input features: raw_m, intensity, angle, incidence_est_rad")
    parser.add_argument("--units", default="", help="train only on these unit ids (per-unit model)")
    parser.add_argument("--test-units", default="", help="unit ids held out for testing")
    parser.add_argument("--test-worlds", default="", help="world names held out for testing")
    parser.add_argument("--val-fraction", type=float, default=0.2)
    parser.add_argument("--max-epochs", type=int, default=None, help="default 100 (lm) / 300 (adam)")
    parser.add_argument("--max-rows", type=int, default=30000, help="rows per LM Jacobian / per Adam epoch")
    parser.add_argument("--max-train-rows", type=int, default=200000, help="random cap on training rows")
    parser.add_argument("--no-progress", action="store_true")
    add_common(parser, default_out="out/ann_model")


def main(args: argparse.Namespace) -> int:
    import numpy as np
    import torch
    from cslam.progress import progress_bar

    from cslam.ann.dataset import load_datasets, split_by_unit_and_world
    from cslam.ann.evaluate import band_metrics
    from cslam.ann.io import save_model
    from cslam.ann.train import fit, plot_learning_curve
    from cslam.errors import InputError
    from cslam.sensor_model import AnnSensorModel

    try:
        hidden = tuple(int(h) for h in args.hidden.split(","))
        units, test_units = _ints(args.units), _ints(args.test_units)
    except ValueError:
        raise InputError(f"--hidden/--units/--test-units: expected comma-separated integers, got {args.hidden!r}") from None
    features = tuple(f.strip() for f in args.features.split(",") if f.strip())
    test_worlds = [w.strip() for w in args.test_worlds.split(",") if w.strip()]
    ds = load_datasets(args.data)
    if units:
        missing = [u for u in units if u not in ds.unit_ids]
        if missing:
            raise InputError(f"--units: {missing} not in the data (units: {ds.unit_ids})")
        ds = ds.subset(np.isin(ds["unit_id"], units))
    train, val, test = split_by_unit_and_world(ds, test_units=test_units, test_worlds=test_worlds,
                                               val_fraction=args.val_fraction, seed=args.seed)
    # Mixed-pixel rows (the beam straddled a depth edge, up to metres off) carry
    # an error no per-beam correction can know; they would dominate the MSE fit.
    # The cut, 0.05 m + 0.03 m * d^2, lies beyond 5 sigma of the LDS-01's random
    # part at every range, so the Gaussian noise itself is not truncated.
    def clean(d):
        gap = np.abs(d["debiased_m"] - d["true_m"])
        return d.subset(~(gap > 0.05 + 0.03 * d["true_m"].astype(np.float64) ** 2))

    train, val = clean(train), clean(val)
    if len(train) > args.max_train_rows:
        pick = np.random.default_rng(args.seed).choice(len(train), args.max_train_rows, replace=False)
        train = train.subset(np.sort(pick))
    kw = {"max_rows": args.max_rows} if args.algo == "lm" else {"max_rows_per_epoch": args.max_rows}
    if args.max_epochs is not None:
        kw["max_epochs"] = args.max_epochs
    bar = progress_bar(desc=f"train-ann {args.algo}", unit="epoch", enabled=not args.no_progress)

    def progress(epoch, tr, va):
        bar.update(1)
        bar.set_postfix(val_mse_normalised=f"{va:.4f}")

    with torch.random.fork_rng(devices=[]):
        model, cfg, result = fit(train, val, features=features, hidden=hidden, algo=args.algo, seed=args.seed,
                                 progress=progress, **kw)
    bar.close()
    out = prepare_out(args.out)
    summary = result.summary(cfg.target_scale_m)
    metrics = {"train": summary, "rows": {"train": len(train), "val": len(val), "test": len(test)},
               "train_units": train.unit_ids, "val_units": val.unit_ids, "test_units": test.unit_ids,
               "train_worlds": train.world_names, "test_worlds": test.world_names}
    tmp_config = {"profile": ds.profile, "features": list(cfg.features), "hidden": list(cfg.hidden),
                  "input_mean": cfg.input_mean, "input_std": cfg.input_std, "target_scale_m": cfg.target_scale_m}
    state = {k: v.detach().numpy() for k, v in model.state_dict().items()}
    ann = AnnSensorModel(tmp_config, state)
    for name, part in (("val", val), ("test", test)):
        if len(part):
            corr = part["raw_m"] + ann.correction_from_features(part["raw_m"], part["intensity"], part["angle_rad"], part["incidence_est_rad"])
            metrics[f"{name}_bands"] = band_metrics(part["true_m"], part["raw_m"], corr, part["debiased_m"])
    save_model(out, model, cfg, profile=ds.profile, extra={"metrics": metrics, "train": {
        "algo": args.algo, "seed": args.seed, "data": [str(p) for p in args.data], "units": units,
        "test_units": test_units, "test_worlds": test_worlds, "max_rows": args.max_rows}})
    plot_learning_curve(result, out / "learning_curve.png", cfg.target_scale_m)
    write_json(out / "metrics.json", metrics)
    line = f"train-ann {args.algo}: {result.epochs} epochs in {result.seconds:.1f} s, val RMSE " \
           f"{np.sqrt(summary['val_mse_initial_m2']) * 1000:.2f} -> {np.sqrt(summary['val_mse_m2']) * 1000:.2f} mm"
    print(line + f" -> {out}")
    return 0
