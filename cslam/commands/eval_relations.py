"""`cslam eval-relations TRAJ RELATIONS`: Kuemmerle relation error of a TUM trajectory.

Prints the metrics as JSON; with `--out DIR` also writes them to DIR/metrics.json.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cslam.commands.common import prepare_out, write_json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("traj", type=Path, help="trajectory in TUM format (t x y z qx qy qz qw)")
    parser.add_argument("relations", type=Path, help="relations file (t1 t2 x y z roll pitch yaw)")
    parser.add_argument("--seed", type=int, default=0, help="accepted for uniformity; nothing here is random")
    parser.add_argument("--out", type=Path, default=None, help="write metrics.json into this folder")
    parser.add_argument("--time-tol", type=float, default=1e-3, help="exact timestamp match tolerance, s (default 1e-3)")
    parser.add_argument(
        "--max-gap", type=float, default=0.1, help="largest gap to the nearest pose still used, s (default 0.1)"
    )


def main(args: argparse.Namespace) -> int:
    from cslam.io.tum import read_tum
    from cslam.relations import load_relations, relation_error

    t, poses = read_tum(args.traj)
    relations = load_relations(args.relations)
    metrics = relation_error(t, poses, relations, time_tol_s=args.time_tol, max_gap_s=args.max_gap)
    metrics = {"trajectory": str(args.traj), "relations": str(args.relations), **metrics}
    print(json.dumps(metrics, indent=2))
    if args.out is not None:
        out = prepare_out(args.out)
        write_json(out / "metrics.json", metrics)
        print(f"wrote {out / 'metrics.json'}", file=sys.stderr)
    return 0
