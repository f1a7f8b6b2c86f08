"""Every robot pair of `cslam run` outputs, merged alone and checked against the truth.

What BENCHMARKS.md's session-20 merge survey came from:

    cslam run --world office --robots 3 --particles 30 --fast --no-ann --seed 1 --out runs/office_s1
    python scripts/dev/run_pairs.py runs/office_s1 [more run folders ...]

For each pair (a, b) of a run's robots it prints one JSON line:
- the truth B -> A, compose(inverse(start_a), start_b) of the true start poses
  in `metrics.json`, refined on the two maps as the benchmark's RBPF set does
  (`benchmark.map_consistent_transform`), and its verification (acceptance
  index, overlap, agreeing wall cells, wall information, and whether it
  passes the acceptance thresholds on its own);
- `merge_pair`'s answer for the two final maps and its error against that truth;
- where the truth stands among the search's hypotheses (`search_rank`: the first
  within 0.5 m and 3 deg of it, null if none of the 12 is).

A pair whose truth passes but which `merge_pair` refuses is a merge the maps
allowed and the merger missed; `search_rank` null says the search never
proposed it.
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np

from cslam.io.mapserver import load_map
from cslam.merge import api, search
from cslam.merge import transform as tf
from cslam.merge.benchmark import map_consistent_transform
from cslam.merge.verify import Verifier


def pair_rows(run: Path) -> list[dict]:
    """One row per robot pair of the `cslam run` output folder `run`."""
    metrics = json.loads((run / "metrics.json").read_text())
    robots = metrics["robots"]
    rows = []
    for a, b in itertools.combinations(sorted(robots), 2):
        map_a, map_b = load_map(run / a / "map.yaml"), load_map(run / b / "map.yaml")
        true = tf.compose(tf.invert(np.asarray(robots[a]["start_pose_world"])),
                          np.asarray(robots[b]["start_pose_world"]))
        truth = map_consistent_transform(map_a, map_b, true)
        v = Verifier(map_a, map_b).check(truth)
        result = api.merge_pair(map_a, map_b)
        rot, trans = tf.error(result.transform, truth, map_b.known_centroid())
        near = [i for i, (t, _) in enumerate(search.PairSearch(map_a, map_b).hypotheses())
                if np.hypot(*(t[:2] - truth[:2])) < 0.5 and abs(tf.wrap_angle(t[2] - truth[2])) < np.deg2rad(3.0)]
        rows.append({
            "run": run.name, "a": a, "b": b,
            "truth_acceptance_index": round(v.acceptance_index, 4), "truth_overlap_cells": v.overlap_cells,
            "truth_wall_agree_cells": v.wall_agree_cells, "truth_wall_information_m": round(v.wall_information_m, 2),
            "truth_passes": v.passes(),
            "accepted": result.accepted, "rot_err_deg": round(float(np.rad2deg(rot)), 2),
            "trans_err_m": round(float(trans), 3), "search_rank": near[0] if near else None,
            "reason": result.reason,
        })
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", type=Path, help="`cslam run` output folders")
    args = ap.parse_args(argv)
    for run in args.runs:
        if not (run / "metrics.json").exists():
            print(f"run_pairs: {run}: no metrics.json (not a finished `cslam run` folder)", file=sys.stderr)
            return 2
        for row in pair_rows(run):
            print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
