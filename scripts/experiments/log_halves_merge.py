"""Merge the maps of a log's two halves, as two robots' maps of one building.

The log's readings are cut in two at the middle; each half runs through the
filter on its own (its map frame is its first reading's pose), and the two maps
go to `merge_pair` without any start pose. The reference alignment is the
whole log's run at the second half's first reading, refined on the two maps
(`map_consistent_transform`: the halves' own SLAM error is not the merger's).

    NUMBA_NUM_THREADS=1 python scripts/experiments/log_halves_merge.py ../shared/datasets/fr079/fr079.clf \
        --out runs/halves_fr079

Writes both maps (map_server files) and `result.json` to --out.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from cslam.config import profile_or_file
from cslam.io.logs import read_log
from cslam.io.mapserver import save_map
from cslam.merge import transform as tf
from cslam.merge.api import merge_pair
from cslam.merge.benchmark import map_consistent_transform
from cslam.merge.verify import Verifier
from cslam.slam_log import run_filter


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--particles", type=int, default=30)
    ap.add_argument("--profile", default="sick", help="profile name or SLAM config YAML")
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log = read_log(args.log)
    cfg = profile_or_file(args.profile).with_particles(args.particles)
    mid = len(log.readings) // 2
    runs = {}
    for name, readings in (("whole", log.readings), ("a", log.readings[:mid]), ("b", log.readings[mid:])):
        runs[name] = run_filter(readings, log.spec, cfg, seed=args.seed, progress=False)
    map_a, map_b = runs["a"]["rbpf"].best_map(), runs["b"]["rbpf"].best_map()
    save_map(out / "half_a.yaml", map_a)
    save_map(out / "half_b.yaml", map_b)
    t_whole = runs["whole"]["poses"][mid]
    reference = map_consistent_transform(map_a, map_b, t_whole)
    t0 = time.process_time()
    res = merge_pair(map_a, map_b)
    cpu = time.process_time() - t0
    rot, trans = tf.error(res.transform, reference, map_b.known_centroid())
    v_ref = Verifier(map_a, map_b).check(reference)
    result = {
        "log": str(args.log), "seed": args.seed, "particles": args.particles, "readings": len(log.readings),
        "split_reading": mid, "reference": [float(x) for x in reference],
        "reference_acceptance_index": float(v_ref.acceptance_index), "reference_overlap_cells": int(v_ref.overlap_cells),
        "accepted": bool(res.accepted), "reason": res.reason, "transform": [float(x) for x in res.transform],
        "acceptance_index": float(res.acceptance_index), "rot_err_deg": float(np.rad2deg(rot)),
        "trans_err_m": float(trans), "merge_cpu_s": cpu,
    }
    (out / "result.json").write_text(json.dumps(result, indent=1))
    print(json.dumps(result))


if __name__ == "__main__":
    main()
