"""Mapping with known poses: how much can a range correction change the map metric?

The RBPF's map error mixes two things: where the walls are put given a pose
(what a sensor model can change) and how well the poses are estimated (what
scan matching, particles and luck decide).  This script removes the second:
robots drive a world's routes, and every scan is integrated at the robot's
TRUE pose into one occupancy grid per range source:

    raw        what the LDS reports (bias + random part + mixed pixels)
    ann        raw corrected by the sensor model (the shipped one by default)
    debiased   true range + the same random part (perfect bias removal: the floor
               any correction can reach; needs the env's debug_truth)
    true       noise-free ray length (the discretisation floor of the metric)

Every map is scored with `cslam.metrics.map_error` against the world's wall
raster, as `cslam run` scores the SLAM maps, and against the exact wall
surfaces (`ann_effect_score.surface_error`: |distance| and signed offset).  It also reports how long the
returns are in that world (share over 1 m and 2 m) and the mean signed range
error per source.

    python scripts/experiments/ann_effect_mapping.py --world loop --sensor lds01 --seed 0
    python scripts/experiments/ann_effect_mapping.py --world office --sensor lds01_worst \
        --ann cslam/models/lds01_worst_default --seed 0 --out runs/ann_effect/map_office_worst_s0.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from ann_effect_score import surface_error  # same folder

SOURCES = ("raw", "ann", "debiased", "true")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--world", default="loop")
    p.add_argument("--sensor", default="lds01", help="sensor profile name")
    p.add_argument("--ann", default="default", help="sensor model ('default' = the profile's shipped model, or a folder)")
    p.add_argument("--robots", type=int, default=2)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--every", type=int, default=3, help="integrate every k-th scan (the RBPF's temporal update is ~0.6 s)")
    p.add_argument("--resolution", type=float, default=0.05, help="grid cell size (m); the SLAM profile's is 0.05")
    p.add_argument("--max-steps", type=int, default=1500)
    p.add_argument("--out", type=Path, default=None, help="write the figures as JSON here")
    args = p.parse_args()

    from sim.env import parallel_env
    from sim.follower import PurePursuit

    from cslam import metrics as M
    from cslam.config import GridConfig
    from cslam.grid import TiledGrids
    from cslam.runner import default_model_for_sensor, scan_spec_for, truth_raster
    from cslam.sensor_model import load_sensor_model

    env = parallel_env(world=args.world, num_robots=args.robots, seed=args.seed, kinematic=True,
                       debug_truth=True, sensor=args.sensor)
    obs, infos = env.reset(seed=args.seed)
    agents = list(env.agents)
    spec = scan_spec_for(env)
    model = load_sensor_model(default_model_for_sensor(args.ann, env.sensor_profile.name), angles_rad=spec.angles_rad)
    desc = env.robot_desc
    lx, ly, _lz, lyaw = (float(v) for v in desc.laser_offset)
    laser_in_base = np.array([lx, ly, lyaw])
    followers = {a: PurePursuit(np.asarray(env.routes[a]), v_max=desc.v_max_mps, w_max=desc.w_max_radps) for a in agents}
    grids = {s: TiledGrids(GridConfig(resolution_m=args.resolution), len(agents)) for s in SOURCES}
    max_urange = 3.0  # the turtlebot3 SLAM profile's usable range
    err_sum = {s: 0.0 for s in SOURCES}
    err_n = {s: 0 for s in SOURCES}
    bands = ((0.12, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 3.5))
    band_sum = {s: np.zeros(len(bands)) for s in SOURCES}
    band_n = np.zeros(len(bands))
    lengths: list[np.ndarray] = []
    for step in range(args.max_steps):
        poses = {a: np.asarray(infos[a]["pose"]) for a in env.agents}
        actions = {a: np.asarray(followers[a].action(poses[a], others_xy=np.array(
            [poses[b][:2] for b in env.agents if b != a]).reshape(-1, 2)), dtype=np.float32) for a in env.agents}
        obs, _r, _te, _tr, infos = env.step(actions)
        if step % args.every == 0:
            raw = np.stack([obs[a]["scan"] for a in agents]).astype(np.float64)
            inten = np.stack([obs[a]["intensity"] for a in agents]).astype(np.float64)
            by_source = {
                "raw": raw,
                "ann": model.correct(raw, inten).astype(np.float64),
                "debiased": np.stack([infos[a]["debiased_m"] for a in agents]).astype(np.float64),
                "true": np.where(raw > 0, np.stack([infos[a]["true_ranges_m"] for a in agents]), 0.0).astype(np.float64),
            }
            true_m = by_source["true"]
            ok = (raw > 0) & np.isfinite(true_m) & (true_m > 0)
            lengths.append(true_m[ok])
            for k, a in enumerate(agents):
                laser_world = M.compose(np.asarray(infos[a]["pose"], dtype=np.float64), laser_in_base)
                for s in SOURCES:
                    r = np.where(ok[k], by_source[s][k], 0.0)
                    sel = spec.valid_mask(r)
                    grids[s].integrate(laser_world[None, :], np.ascontiguousarray(r[sel]),
                                       np.ascontiguousarray(spec.cos[sel]), np.ascontiguousarray(spec.sin[sel]),
                                       max_urange, np.array([k]))
                    e = by_source[s][k][ok[k]] - true_m[k][ok[k]]
                    err_sum[s] += float(e.sum())
                    err_n[s] += int(e.size)
                    t_ok = true_m[k][ok[k]]
                    for j, (lo, hi) in enumerate(bands):
                        in_band = (t_ok >= lo) & (t_ok < hi)
                        band_sum[s][j] += float(e[in_band].sum())
                        if s == "raw":
                            band_n[j] += int(in_band.sum())
        if not env.agents or all(f.done for f in followers.values()):
            break
    env.close()

    truth_occ, truth_origin = truth_raster(env.world_spec, args.resolution)
    all_len = np.concatenate(lengths) if lengths else np.zeros(0)
    out: dict = {"world": args.world, "sensor": args.sensor, "ann": args.ann, "seed": args.seed,
                 "resolution_m": args.resolution, "steps": step + 1,
                 "returns": int(all_len.size), "frac_returns_over_1m": float(np.mean(all_len > 1.0)),
                 "frac_returns_over_2m": float(np.mean(all_len > 2.0)),
                 "median_return_m": float(np.median(all_len)) if all_len.size else float("nan"), "sources": {}}
    keys = ("map_err_mean_m", "map_err_p95_m", "map_frac_near_wall", "map_completeness_mean_m", "n_occupied_cells")
    for s in SOURCES:
        per = [M.map_error(grids[s].to_map(k), np.zeros(3), truth_occ, truth_origin, args.resolution) for k in range(len(agents))]
        out["sources"][s] = {k: float(np.mean([m[k] for m in per])) for k in keys}
        surf = [surface_error(grids[s].to_map(k), np.zeros(3), env.world_spec) for k in range(len(agents))]
        out["sources"][s].update({k: float(np.mean([m[k] for m in surf])) for k in surf[0]})
        out["sources"][s]["mean_range_err_m"] = err_sum[s] / max(err_n[s], 1)
        out["sources"][s]["mean_range_err_by_band_m"] = {
            f"{lo}-{hi}": float(band_sum[s][j] / max(band_n[j], 1)) for j, (lo, hi) in enumerate(bands)}
    out["returns_by_band"] = {f"{lo}-{hi}": int(band_n[j]) for j, (lo, hi) in enumerate(bands)}
    print(f"{args.world} {args.sensor} seed {args.seed}: {out['returns']} returns, median {out['median_return_m']:.2f} m, "
          f"{100 * out['frac_returns_over_1m']:.0f} % > 1 m, {100 * out['frac_returns_over_2m']:.0f} % > 2 m")
    print(f"{'source':9s} {'bias_mm':>8s} {'err_mean':>9s} {'err_p95':>8s} {'near_wall':>9s} {'complete':>9s} {'cells':>6s}"
          f" {'surf_err':>9s} {'surf_p95':>9s} {'offset_mm':>9s}")
    for s in SOURCES:
        f = out["sources"][s]
        print(f"{s:9s} {1000 * f['mean_range_err_m']:8.1f} {f['map_err_mean_m']:9.4f} {f['map_err_p95_m']:8.3f} "
              f"{f['map_frac_near_wall']:9.3f} {f['map_completeness_mean_m']:9.4f} {f['n_occupied_cells']:6.0f}"
              f" {f['map_surf_err_mean_m']:9.4f} {f['map_surf_err_p95_m']:9.3f} {1000 * f['map_wall_offset_m']:+9.1f}")
    print("mean range error (mm) by true-range band " + " ".join(f"{b}:{n}" for b, n in out["returns_by_band"].items()))
    for s in ("raw", "ann", "debiased"):
        print(f"  {s:8s} " + " ".join(f"{b}: {1000 * v:+.1f}" for b, v in out["sources"][s]["mean_range_err_by_band_m"].items()))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
