"""Heading error of the RBPF in a bare corridor at an angle to the grid's axes.

A 12 x 1.3 m corridor with four pilasters (like one side of the `loop` world), turned
by ANGLE about the map origin, driven once along its centre line; LDS-01 scans from
`cslam.bench_rbpf.cast_scan` with 1 cm range noise, odometry 3 % long; the
turtlebot3 profile, 30 particles. Prints, per angle, the mean over seeds of the best
particle's heading error and its error across and along the corridor. With the walls
along a grid axis (0 deg) the heading holds; turned by 1-2 deg the filter's heading
drifts back towards the grid's axis (EXPERIMENTS.md, "Start poses off the world's
lattice"): GMapping's free-cell test does it ("The free-cell test and the heading";
`--config` a YAML with `matcher: {free_cell_test: false}` to see it gone).

    NUMBA_NUM_THREADS=1 python scripts/experiments/slanted_corridor.py --angles 0,1,-1,2 --seeds 3
"""

from __future__ import annotations

import argparse

import numpy as np

from cslam.bench_rbpf import corridor_segments, synthetic_log, turn_points, turn_segments
from cslam.config import get_profile, load_config
from cslam.motion import wrap
from cslam.rbpf import Rbpf
from cslam.scan import ScanSpec


def run(angle_deg: float, seed: int, particles: int = 30, config=None) -> dict[str, float]:
    """One drive; errors of the best particle in the corridor's frame (config: a SlamConfig, default turtlebot3)."""
    a = np.deg2rad(angle_deg)
    segs = turn_segments(corridor_segments(), a)
    route = turn_points(np.array([[0.7, 0.65], [11.3, 0.65]]), a)
    spec = ScanSpec.lds01()
    t, true, odom, ranges = synthetic_log(spec, segs, route, np.random.default_rng(seed), step_m=0.05,
                                          range_std_m=0.01, odom_scale_err=0.03)
    f = Rbpf(spec, (config or get_profile("turtlebot3")).with_particles(particles), np.random.default_rng(seed),
             initial_pose=odom[0])
    est = []
    for k in range(len(t)):
        f.update(odom[k], ranges[k], t[k])
        est.append(f.poses[f.best_particle].copy())
    est = np.array(est)
    d = turn_points(est[:, :2], -a) - turn_points(true[:, :2], -a)
    dyaw = wrap(est[:, 2] - true[:, 2])
    return {"yaw_err_mean_deg": float(np.rad2deg(dyaw.mean())), "across_rmse_m": float(np.sqrt((d[:, 1] ** 2).mean())),
            "along_rmse_m": float(np.sqrt((d[:, 0] ** 2).mean()))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--angles", default="0,1,-1,2", help="corridor angles to the grid, deg, comma-separated")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--particles", type=int, default=30)
    ap.add_argument("--config", default=None, help="SLAM config YAML (e.g. `profile: turtlebot3` plus overrides)")
    args = ap.parse_args()
    config = load_config(args.config) if args.config else None
    for ang in (float(v) for v in args.angles.split(",")):
        rows = [run(ang, s, args.particles, config) for s in range(args.seeds)]
        mean = {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}
        print(f"angle {ang:+.2f} deg: heading error {mean['yaw_err_mean_deg']:+.2f} deg, across {mean['across_rmse_m']:.3f} m,"
              f" along {mean['along_rmse_m']:.3f} m RMSE (seeds 0-{args.seeds - 1}: "
              + ", ".join(f"{r['yaw_err_mean_deg']:+.2f}" for r in rows) + " deg)", flush=True)


if __name__ == "__main__":
    main()
