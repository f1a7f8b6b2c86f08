"""Score maps against the true wall SURFACES, and re-score `cslam run` folders.

`cslam.metrics.map_error` measures each occupied cell against the wall raster
(every cell an obstacle covers with positive area).  A cell that holds the
wall's face is a wall cell, so a return read a little long lands in a wall
cell (error 0) while an exact return on a face that lies on a cell border
lands half the time in the free cell in front (error one cell, 0.05 m): the
raster metric rewards a positive range bias.  Here each occupied cell centre
is measured with the exact geometry instead (`sim.raster.distance_to_obstacles`,
negative inside an obstacle):

    map_surf_err_mean_m / _p95_m  mean / 95th percentile of |distance to the nearest face|
    map_wall_offset_m             mean signed depth behind the face (+: walls drawn too far,
                                  i.e. ranges read long); only cells within near_m of a face

    python scripts/experiments/ann_effect_score.py runs/ann_effect/loop_*      (one table row per folder)
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np


def surface_error(est, pose_world_map: np.ndarray, spec, *, near_m: float = 0.10) -> dict[str, float]:
    """Distances of the occupied cell centres of `est` to the true obstacle surfaces.

    Args:
        est: OccupancyMap in its own frame.
        pose_world_map: SE(2) pose of the map frame in the world.
        spec: the world (sim WorldSpec).
        near_m: cells farther than this from every face are outliers for the offset.

    Returns:
        map_surf_err_mean_m, map_surf_err_p95_m, map_wall_offset_m, map_surf_frac_near.
    """
    from sim.raster import distance_to_obstacles

    from cslam import metrics as M

    return M.surface_error(est, pose_world_map, lambda xy: distance_to_obstacles(spec, xy), near_m=near_m)


def score_run(folder: Path) -> dict:
    """Surface figures for every robot map and the merged map of one `cslam run` folder."""
    from sim.worlds import load_world

    from cslam.io.mapserver import load_map

    m = json.loads((folder / "metrics.json").read_text())
    spec = load_world(m["run"]["world"], num_robots=int(m["run"]["robots"]), seed=int(m["run"]["seed"]))
    out: dict = {"run": m["run"], "robots": {}}
    for a, r in m["robots"].items():
        if "start_pose_world" not in r or not (folder / a / "map.yaml").exists():
            continue
        s = surface_error(load_map(folder / a / "map.yaml"), np.asarray(r["start_pose_world"]), spec)
        out["robots"][a] = {**{k: r.get(k) for k in ("map_err_mean_m", "map_err_p95_m", "map_frac_near_wall",
                                                       "map_completeness_mean_m", "ate_rmse_m", "loop_closed")}, **s}
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path, help="cslam run output folders")
    p.add_argument("--json", type=Path, default=None, help="write all figures here")
    args = p.parse_args()
    rows = {}
    print(f"{'run':34s} {'err':>6s} {'p95':>5s} {'near':>5s} {'compl':>6s} {'surf':>6s} {'s_p95':>6s} "
          f"{'offset':>7s} {'ATE':>6s} loops")
    for f in args.runs:
        if not (f / "metrics.json").exists():
            continue
        s = score_run(f)
        rows[f.name] = s
        rr = list(s["robots"].values())
        mean = lambda k: float(np.mean([r[k] for r in rr if r.get(k) is not None]))  # noqa: E731
        print(f"{f.name:34s} {mean('map_err_mean_m'):6.3f} {mean('map_err_p95_m'):5.3f} {mean('map_frac_near_wall'):5.3f} "
              f"{mean('map_completeness_mean_m'):6.3f} {mean('map_surf_err_mean_m'):6.4f} {mean('map_surf_err_p95_m'):6.3f} "
              f"{1000 * mean('map_wall_offset_m'):+6.1f}mm {mean('ate_rmse_m'):6.3f} {sum(bool(r['loop_closed']) for r in rr)}/{len(rr)}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
