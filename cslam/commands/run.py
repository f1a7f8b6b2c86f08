"""`cslam run`: the main job. Simulate N robots, run CSLAM, merge, evaluate.

Options left out take their value from `--config YAML` when given, else from
`cslam.runner.RunConfig`'s defaults (lab, 2 robots, 100 particles, shipped ANN).

A long run saves its state to `checkpoint.npz` in --out at map exchanges (every
`--checkpoint-every` seconds), with each robot's map and the merged map so far
and `progress.json`. After a crash or a killed job, the same command with
`--resume` continues from there (`cslam.run_checkpoint`) and writes what the
run would have written had it not stopped; the checkpoint is removed at the end.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", type=Path, default=None,
                   help="run config YAML (RunConfig keys, plus faults: and link:); options given here override it")
    p.add_argument("--world", default=None, help="world name (lab, loop, office, maze) or path (YAML world or map_server map); default lab")
    p.add_argument("--robots", type=int, default=None, help="number of robots (default 2)")
    p.add_argument("--particles", type=int, default=None, help="particles per robot (default 100)")
    ann = p.add_mutually_exclusive_group()
    ann.add_argument("--ann", dest="ann", action="store_const", const="default", default=None,
                     help="correct ranges with the shipped ANN sensor model (the default)")
    ann.add_argument("--no-ann", dest="ann", action="store_const", const="none", help="raw ranges, no correction")
    ann.add_argument("--ann-model", dest="ann", metavar="DIR[,DIR...]",
                     help="ANN model folder, or one folder per robot, comma-separated")
    p.add_argument("--steps", type=int, default=None, help="control steps (0.2 s each); default: until routes are done")
    p.add_argument("--duration", dest="max_duration_s", type=float, default=None, help="max sim seconds (default 240)")
    p.add_argument("--merge-every", dest="merge_every_s", type=float, default=None, metavar="SECONDS",
                   help="sim seconds between map exchanges (default 10)")
    p.add_argument("--merge-confirm", dest="merge_confirm", type=int, default=None, metavar="N",
                   help="map exchanges in a row that must accept a robot pair's alignment before it is "
                        "fused (default 2; 1: fuse what any exchange accepts); a pair first accepted at the last "
                        "exchange stays unmerged")
    p.add_argument("--merge-method", choices=["ours", "mexplore"], default=None)
    p.add_argument("--profile", dest="slam_profile", default=None, help="SLAM profile (turtlebot3, sick) or a config YAML")
    p.add_argument("--fast", dest="kinematic", action="store_const", const=True, default=None,
                   help="kinematic fast mode of the simulator (no dynamics)")
    p.add_argument("--sensor", default=None, metavar="PROFILE",
                   help="sensor profile name (robots/sensors/<name>.yaml) or YAML path (default lds01); "
                        "--ann then picks cslam/models/<name>_default when it exists")
    p.add_argument("--noise-free", dest="noise", action="store_const", const=False, default=None,
                   help="noise-free sensor (ground-truth ranges)")
    p.add_argument("--local-workers", dest="workers", action="store_const", const="local", default=None,
                   help="run every robot's SLAM in this process")
    p.add_argument("--laps", type=int, default=None, help="times each robot drives its route (default 1)")
    p.add_argument("--gif", action="store_const", const=True, default=None, help="write mapping.gif")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--checkpoint-every", type=float, default=60.0, metavar="SECONDS",
                   help="save the run's state to --out/checkpoint.npz at a map exchange once this many wall "
                        "seconds have passed (default 60; 0: at every exchange), with the maps so far")
    p.add_argument("--no-checkpoint", action="store_true", help="save no checkpoints")
    p.add_argument("--resume", action="store_true",
                   help="continue from --out/checkpoint.npz if it is there (same options)")
    p.add_argument("--seed", type=int, default=None, help="seed of every random generator (default 0)")
    p.add_argument("--out", type=Path, default=Path("runs/run"), help="output folder (default runs/run)")


_FIELDS = ("world", "robots", "particles", "ann", "steps", "max_duration_s", "merge_every_s", "merge_confirm", "merge_method",
           "slam_profile", "kinematic", "noise", "workers", "gif", "seed", "laps")


def main(args: argparse.Namespace) -> int:
    from cslam.commands.common import prepare_out, write_json
    from cslam.report import mapping_gif, summary_figure, write_outputs
    from cslam.errors import InputError
    from cslam.run_checkpoint import RunCheckpoints, run_identity, write_progress
    from cslam.runner import RunConfig, evaluate, load_run_config, simulate

    given = {k: getattr(args, k) for k in _FIELDS if getattr(args, k) is not None}
    cfg = load_run_config(args.config, **given) if args.config else RunConfig(**given).validate()
    if args.sensor is not None:
        cfg.env_cfg = {**cfg.env_cfg, "sensor": args.sensor}
    if args.resume and args.no_checkpoint:
        raise InputError("--resume needs checkpoints: drop --no-checkpoint")
    checkpoints = None
    if not args.no_checkpoint:
        checkpoints = RunCheckpoints(args.out, args.checkpoint_every, run_identity(cfg),
                                     on_save=lambda pipeline, progress: write_progress(args.out, pipeline, progress))
    # The output folder is made at the first checkpoint (a map exchange) or once the
    # run has succeeded: bad input writes nothing.
    data = simulate(cfg, progress=not args.quiet, checkpoints=checkpoints, resume=args.resume)
    out = prepare_out(args.out)
    metrics = evaluate(data)
    write_outputs(out, data, metrics)
    summary_figure(out / "summary.png", data, metrics)
    if cfg.gif:
        mapping_gif(out / "mapping.gif", data)
    write_json(out / "metrics.json", metrics)
    if checkpoints is not None:
        checkpoints.remove()
    print(_one_line_summary(metrics, out))
    return 0


def _one_line_summary(m: dict, out) -> str:
    parts = [f"cslam run: {m['run']['sim_time_s']:.0f} s simulated in {m['run']['wall_s']:.0f} s"]
    for a, r in m["robots"].items():
        if "map_err_mean_m" in r:
            parts.append(f"{a}: map err {r['map_err_mean_m']:.3f} m, ATE {r.get('ate_rmse_m', float('nan')):.3f} m")
    mg = m.get("merged", {})
    if "map_err_mean_m" in mg:
        parts.append(f"merged: {mg.get('n_accepted', 0)} accepted, err {mg['map_err_mean_m']:.3f} m, "
                     f"false at {mg.get('false_merge_exchanges', 0)} of {len(mg.get('exchanges', []))} exchanges")
    parts.append(f"-> {out}")
    return "; ".join(parts)
