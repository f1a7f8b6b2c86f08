"""`cslam gen-data`: ANN training data from the simulator, or imported from a CSV.

    cslam gen-data --mode rig --units 8 --samples 20000 --out data/rig
    cslam gen-data --mode route --worlds lab,loop --units 4 --samples 20000 --out data/route
    cslam gen-data --import-csv calib.csv --unit-id 1 --out data/real

Writes `data.npz` + `manifest.json` (format: `cslam.ann.dataset`) and `metrics.json`.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from cslam.commands.common import add_common, prepare_out, write_json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--mode", choices=("rig", "route"), default="rig",
                        help="rig: calibration board at known distances/angles (fast, no pybullet); route: robots driving worlds")
    parser.add_argument("--worlds", default="lab", help="route mode: comma-separated world names or map_server YAML paths")
    parser.add_argument("--units", type=int, default=4, help="sensor units (rig), or per world (route)")
    parser.add_argument("--samples", type=int, default=20000, help="rows (beams) per unit")
    parser.add_argument("--session", type=int, default=0,
                        help="rig mode: calibration session (same units as another session, new poses and noise)")
    parser.add_argument("--profile", default="lds01", help="sensor profile (rig and route modes; default lds01)")
    parser.add_argument("--robots-per-episode", type=int, default=2, help="route mode: robots in a world at once")
    parser.add_argument("--max-steps", type=int, default=3000, help="route mode: step cap per episode")
    parser.add_argument("--import-csv", type=Path, default=None, metavar="CSV",
                        help="import real calibration data (true_m,raw_m,intensity,angle_deg) instead of simulating")
    parser.add_argument("--unit-id", type=int, default=0, help="unit id given to imported CSV rows")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_common(parser, default_out="out/ann_data")


def main(args: argparse.Namespace) -> int:
    from cslam.ann.dataset import import_csv, save_dataset
    from cslam.errors import InputError

    for name in ("units", "samples", "robots_per_episode", "max_steps"):
        if getattr(args, name) < 1:
            raise InputError(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    t0 = time.perf_counter()
    if args.import_csv is not None:
        ds = import_csv(args.import_csv, unit_id=args.unit_id, profile=args.profile)
    elif args.mode == "rig":
        from cslam.ann.gendata import generate_rig

        ds = generate_rig(args.profile, units=args.units, samples=args.samples, seed=args.seed, session=args.session,
                          progress=not args.no_progress)
    else:
        from cslam.ann.gendata import generate_route

        worlds = [w.strip() for w in str(args.worlds).split(",") if w.strip()]
        if not worlds:
            raise InputError("--worlds: give at least one world name or map YAML")
        ds = generate_route(worlds, units=args.units, samples=args.samples, seed=args.seed,
                            robots_per_episode=args.robots_per_episode, max_steps=args.max_steps,
                            progress=not args.no_progress, profile_name=args.profile)
    out = prepare_out(args.out)
    save_dataset(out, ds)
    man = ds.manifest()
    write_json(out / "metrics.json", {"rows": len(ds), "units": len(man["units"]), "worlds": ds.world_names,
                                      "mode": ds.mode, "seconds": round(time.perf_counter() - t0, 3)})
    print(f"gen-data: {len(ds)} rows, {len(man['units'])} units, worlds {ds.world_names} -> {out}")
    return 0
