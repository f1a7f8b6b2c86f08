"""Relation error of a CARMEN log with the filter's start heading turned (the grid turned against the building).

Relations are relative, so a turned start changes only how the building's walls lie
on the map's grid. Same reading as `cslam slam-log LOG --particles 30` otherwise.

    NUMBA_NUM_THREADS=1 python scripts/experiments/turned_log.py ../shared/datasets/aces/aces.clf \
        ../shared/datasets/aces/aces.relations --angle 2 --seed 0
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from cslam.config import profile_or_file
from cslam.io.logs import read_log
from cslam.relations import load_relations, relation_error
from cslam.slam_log import run_filter


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log")
    ap.add_argument("relations")
    ap.add_argument("--angle", type=float, default=0.0, help="start heading, deg (0: as slam-log)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--particles", type=int, default=30)
    ap.add_argument("--profile", default="sick", help="profile name or SLAM config YAML")
    args = ap.parse_args()
    log = read_log(args.log)
    run = run_filter(log.readings, log.spec, profile_or_file(args.profile).with_particles(args.particles), seed=args.seed,
                     progress=False, initial_pose=(0.0, 0.0, np.deg2rad(args.angle)))
    e = relation_error(run["t"], run["poses"], load_relations(args.relations))
    print(json.dumps({"angle_deg": args.angle, "seed": args.seed, "trans_err_mean_m": e["trans_err_mean_m"],
                      "rot_err_mean_deg": e["rot_err_mean_deg"]}))


if __name__ == "__main__":
    main()
