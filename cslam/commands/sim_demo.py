"""`cslam sim-demo`: a headless simulation, robots following their routes.

Writes into --out: `topdown.png` (walls, routes, driven trails, last beams),
`scans.npz` (per robot: ranges, intensity, odom, true poses, t), optionally
the per-robot ROS 2 bags and CARMEN logs (`--record`), and `metrics.json`
(steps, sim seconds, wall seconds, real-time factor).
"""

from __future__ import annotations

import argparse
import sys
import time

from cslam.commands.common import add_common, prepare_out, write_json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--world", default="lab", help="world name or YAML path (default lab)")
    parser.add_argument("--robots", type=int, default=2, help="number of robots (default 2)")
    parser.add_argument("--steps", type=int, default=None,
                        help="control steps of 0.2 s; default: until every robot finished its route (at most 3000)")
    parser.add_argument("--robot", default="turtlebot3_burger", help="robot model (default turtlebot3_burger)")
    parser.add_argument("--kinematic", action="store_true", help="fast kinematic mode instead of dynamics")
    parser.add_argument("--no-noise", action="store_true", help="noise-free sensor")
    parser.add_argument("--record", action="store_true", help="also write ROS 2 bags and CARMEN logs per robot")
    add_common(parser, default_out="out/sim_demo")


def main(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np
    from cslam.progress import progress_bar

    from sim.env import parallel_env
    from sim.follower import PurePursuit
    from sim.record import Recorder, ScanFormat

    if args.robots < 1:
        raise ValueError(f"--robots must be >= 1, got {args.robots}")
    if args.steps is not None and args.steps < 1:
        raise ValueError(f"--steps must be >= 1, got {args.steps}")
    out = prepare_out(args.out)
    env = parallel_env(world=args.world, num_robots=args.robots, seed=args.seed, render_mode="rgb_array",
                       robot=args.robot, kinematic=args.kinematic, noise=not args.no_noise)
    try:
        obs, infos = env.reset(seed=args.seed)
        desc = env.robot_desc
        followers = {a: PurePursuit(env.routes[a], lookahead_m=0.3, v_max=desc.v_max_mps,
                                    w_max=desc.w_max_radps, goal_tol_m=0.05) for a in env.agents}
        recorder = None
        if args.record:
            prof = env.sensor_profile
            angles = env.scan_angles_rad
            fmt = ScanFormat(float(angles[0]), float(angles[1] - angles[0]), int(prof.n_beams),
                             float(prof.min_range_m), float(prof.max_range_m), float(prof.turn_period_s),
                             tuple(float(v) for v in desc.laser_offset))
            recorder = Recorder(out, env.possible_agents, fmt)
        log = {a: {"ranges": [], "intensity": [], "odom": [], "pose": [], "t": []} for a in env.possible_agents}

        def keep(obs, infos, record=True):
            for a in obs:
                log[a]["ranges"].append(obs[a]["scan"])
                log[a]["intensity"].append(obs[a]["intensity"])
                log[a]["odom"].append(obs[a]["odom"])
                log[a]["pose"].append(infos[a]["pose"])
                log[a]["t"].append(infos[a]["t"])
                if recorder is not None and record:
                    # The LaserScan stamp is the turn's first beam, one control step back.
                    t = infos[a]["t"]
                    recorder.add(a, t, obs[a]["scan"], obs[a]["intensity"], obs[a]["odom"], infos[a]["pose"],
                                 scan_t=t - env.control_dt_s)

        keep(obs, infos, record=False)  # the reset scan is no turn in time: not recorded
        max_steps = args.steps if args.steps is not None else 3000
        wall0 = time.perf_counter()
        steps = 0
        for steps in progress_bar(range(1, max_steps + 1), desc="sim-demo", unit="step", mininterval_s=2.0):
            xy = {a: infos[a]["pose"][:2] for a in env.agents}
            actions = {a: np.array(followers[a].action(infos[a]["pose"],
                                                       np.array([xy[b] for b in env.agents if b != a])),
                                   dtype=np.float32) for a in env.agents}
            obs, _, _, _, infos = env.step(actions)
            keep(obs, infos)
            if args.steps is None and all(f.done for f in followers.values()):
                break
            if not env.agents:
                break
        wall_s = time.perf_counter() - wall0
        if recorder is not None:
            recorder.close()
        img = env.render()
        cv2.imwrite(str(out / "topdown.png"), cv2.cvtColor(img, cv2.COLOR_RGB2BGR))
        arrays = {}
        for a, d in log.items():
            for k, v in d.items():
                arrays[f"{a}/{k}"] = np.asarray(v)
        arrays["scan_angles_rad"] = env.scan_angles_rad
        np.savez_compressed(out / "scans.npz", **arrays)
        sim_s = steps * env.control_dt_s
        final_err = {a: float(np.linalg.norm(np.asarray(log[a]["pose"][-1][:2]) - env.routes[a][-1]))
                     for a in env.possible_agents}
        metrics = {
            "world": env.world_spec.name, "robots": args.robots, "seed": args.seed, "kinematic": args.kinematic,
            "steps": steps, "sim_s": sim_s, "wall_s": wall_s, "real_time_factor": sim_s / max(wall_s, 1e-9),
            "routes_done": {a: f.done for a, f in followers.items()},
            "final_dist_to_route_end_m": final_err,
            "recorded": bool(args.record),
        }
        write_json(out / "metrics.json", metrics)
        print(f"sim-demo: {steps} steps, {sim_s:.1f} sim s in {wall_s:.1f} wall s "
              f"({metrics['real_time_factor']:.1f}x real time); wrote {out}/topdown.png", file=sys.stderr)
    finally:
        env.close()
    return 0
