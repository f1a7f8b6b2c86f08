"""`cslam run`: the main job. Simulate N robots, run CSLAM, merge, evaluate."""

from __future__ import annotations

import argparse

from cslam.commands.common import add_common, prepare_out, write_json


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--world", default="lab", help="world name (lab, loop, office, maze) or path (YAML world or map_server map)")
    p.add_argument("--robots", type=int, default=2, help="number of robots (default 2)")
    p.add_argument("--particles", type=int, default=100, help="particles per robot (default 100)")
    ann = p.add_mutually_exclusive_group()
    ann.add_argument("--ann", dest="ann", action="store_const", const="default", default="default",
                     help="correct ranges with the shipped ANN sensor model (default)")
    ann.add_argument("--no-ann", dest="ann", action="store_const", const="none", help="raw ranges, no correction")
    ann.add_argument("--ann-model", dest="ann", metavar="DIR[,DIR...]",
                     help="ANN model folder, or one folder per robot, comma-separated")
    p.add_argument("--steps", type=int, default=None, help="control steps (0.2 s each) to run; default: until routes are done")
    p.add_argument("--duration", type=float, default=240.0, help="max sim seconds (default 240)")
    p.add_argument("--merge-every", type=float, default=10.0, metavar="SECONDS", help="sim seconds between map exchanges")
    p.add_argument("--merge-method", choices=["ours", "mexplore"], default="ours")
    p.add_argument("--profile", default="turtlebot3", help="SLAM profile (turtlebot3, sick) or a config YAML")
    p.add_argument("--fast", action="store_true", help="kinematic fast mode of the simulator (no dynamics)")
    p.add_argument("--noise-free", action="store_true", help="noise-free sensor (ground-truth ranges)")
    p.add_argument("--local-workers", action="store_true", help="run every robot's SLAM in this process")
    p.add_argument("--gif", action="store_true", help="write mapping.gif, the maps at every exchange")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_common(p, default_out="runs/run")


def main(args: argparse.Namespace) -> int:
    from cslam.report import mapping_gif, summary_figure, write_outputs
    from cslam.runner import RunConfig, evaluate, simulate

    cfg = RunConfig(
        world=args.world, robots=args.robots, particles=args.particles, ann=args.ann,
        max_duration_s=args.duration, steps=args.steps, merge_every_s=args.merge_every, seed=args.seed,
        kinematic=args.fast, noise=not args.noise_free, slam_profile=args.profile,
        workers="local" if args.local_workers else "process", merge_method=args.merge_method, gif=args.gif,
    ).validate()
    out = prepare_out(args.out)
    data = simulate(cfg, progress=not args.quiet)
    metrics = evaluate(data)
    write_outputs(out, data, metrics)
    summary_figure(out / "summary.png", data, metrics)
    if cfg.gif:
        mapping_gif(out / "mapping.gif", data)
    write_json(out / "metrics.json", metrics)
    print(_one_line_summary(metrics, out))
    return 0


def _one_line_summary(m: dict, out) -> str:
    parts = [f"cslam run: {m['run']['sim_time_s']:.0f} s simulated in {m['run']['wall_s']:.0f} s"]
    for a, r in m["robots"].items():
        if "map_err_mean_m" in r:
            parts.append(f"{a}: map err {r['map_err_mean_m']:.3f} m, ATE {r.get('ate_rmse_m', float('nan')):.3f} m")
    mg = m.get("merged", {})
    if "map_err_mean_m" in mg:
        parts.append(f"merged: {mg.get('n_accepted', 0)} accepted, err {mg['map_err_mean_m']:.3f} m")
    parts.append(f"-> {out}")
    return "; ".join(parts)
