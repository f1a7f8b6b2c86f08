"""`cslam slam-log LOG`: run the RBPF on a recorded log (CARMEN .clf/.log, ROS bag).

Writes into --out: map.pgm + map.yaml (map_server), trajectory.tum (one pose per
laser reading, input timestamps), map.png (map with the path), metrics.json.

A long run saves its state to `checkpoint.npz` in --out as it goes (every
`--checkpoint-every` seconds, after a processed scan) and writes the map and
trajectory so far beside it (metrics.json `"complete": false`; map.png only at
the end). After a crash or a killed job, the same command with `--resume`
continues from there and gives the same files as a run that never stopped.
The checkpoint is removed when the run completes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cslam.commands.common import add_common, prepare_out, write_json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, help="CARMEN log (.clf/.log) or ROS bag")
    parser.add_argument("--particles", type=int, default=None, help="number of particles (default: the profile's)")
    parser.add_argument("--profile", choices=("sick", "turtlebot3"), default="sick",
                        help="default parameters (default sick, for SICK-type CARMEN logs)")
    parser.add_argument("--config", type=Path, default=None, help="YAML overriding the profile (see cslam/config.py)")
    parser.add_argument("--relations", type=Path, default=None, help="Kuemmerle relations file: report relation error")
    parser.add_argument("--skip-bad", action="store_true", help="skip malformed lines and count them")
    parser.add_argument("--scan-topic", default="/scan", help="LaserScan topic of a bag (default /scan)")
    parser.add_argument("--odom-topic", default="/odom", help="Odometry topic of a bag (default /odom)")
    parser.add_argument("--no-odom-repair", action="store_true",
                        help="keep CARMEN odometry steps logged forward while tv < 0 (default: flip them)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--checkpoint-every", type=float, default=60.0, metavar="SECONDS",
                        help="save the filter state and the results so far every SECONDS of wall time, "
                             "or less often where saving would take over 5%% of the run (default 60; "
                             "0: after every processed scan)")
    parser.add_argument("--no-checkpoint", action="store_true", help="save no checkpoints")
    parser.add_argument("--resume", action="store_true",
                        help="continue from --out/checkpoint.npz if it is there (same input, config and seed)")
    add_common(parser, default_out="out/slam_log")


def main(args: argparse.Namespace) -> int:
    from cslam.checkpoint import Checkpoints, code_digest, readings_digest
    from cslam.config import get_profile, load_config
    from cslam.errors import InputError
    from cslam.io.logs import read_log
    from cslam.slam_log import filter_trajectory, run_filter

    config = get_profile(args.profile)
    if args.config is not None:
        config = load_config(args.config, base=config)
    if args.particles is not None:
        if args.particles < 1:
            raise InputError(f"--particles: must be >= 1, got {args.particles}")
        config = config.with_particles(args.particles)
    if args.resume and args.no_checkpoint:
        raise InputError("--resume needs checkpoints: drop --no-checkpoint")
    log = read_log(args.log, skip_bad=args.skip_bad, scan_topic=args.scan_topic, odom_topic=args.odom_topic,
                   repair_reversed_odometry=not args.no_odom_repair)
    out = prepare_out(args.out)
    relations = None
    if args.relations is not None:  # read before the run: a bad file must not cost the run
        from cslam.relations import load_relations

        relations = load_relations(args.relations)
    checkpoints = None

    def write(f, run: dict, complete: bool) -> dict:
        n_saved = 0 if checkpoints is None else checkpoints.n_saved
        return _write_outputs(out, f, run, _metrics(args, config, log, f, run, complete, n_saved, relations),
                              picture=complete)

    if not args.no_checkpoint:
        identity = {"input": readings_digest(log.readings), "config": config.to_dict(), "seed": args.seed,
                    "spec_beams": log.spec.n_beams, "code": code_digest()}

        def write_so_far(f, progress: dict) -> None:
            t, poses = filter_trajectory(f)
            write(f, {"t": t, "poses": poses, **progress}, complete=False)

        checkpoints = Checkpoints(out / "checkpoint.npz", args.checkpoint_every, identity, on_save=write_so_far)
    run = run_filter(log.readings, log.spec, config, seed=args.seed, progress=not args.no_progress,
                     checkpoints=checkpoints, resume=args.resume)
    f = run["rbpf"]
    metrics = write(f, run, complete=True)
    if checkpoints is not None:
        checkpoints.remove()
    rel = metrics.get("relations")
    summary = f"processed {f.n_processed}/{len(log.readings)} scans in {run['wall_s']:.1f} s"
    if rel:
        summary += f"; relation error {rel['trans_err_mean_m']:.3f} +/- {rel['trans_err_std_m']:.3f} m"
    print(f"{summary}; wrote {out}", file=sys.stderr)
    return 0


def _metrics(args, config, log, f, run: dict, complete: bool, n_checkpoints: int, relations) -> dict:
    """metrics.json of a run, finished (`complete`) or as it stands at a checkpoint."""
    from cslam.relations import relation_error
    from cslam.slam_log import peak_rss_mb, recovery_counts

    m = {
        "log": str(args.log),
        "complete": complete,
        "particles": config.filter.particles,
        "profile": args.profile,
        "seed": args.seed,
        "scans_read": len(log.readings),
        "scans_fed": f.n_readings,
        "scans_processed": f.n_processed,
        "skipped_lines": log.skipped_lines,
        "odom_reversed_steps_repaired": int(log.stats.get("odom_reversed_steps_repaired", 0)),
        "resamples": f.n_resamples,
        "matches_refused": f.n_match_refused,
        **recovery_counts(f),
        "wall_s": run["wall_s"],
        "cpu_s": run["cpu_s"],
        "ms_per_processed_scan": 1e3 * run["wall_s"] / max(f.n_processed, 1),
        "peak_rss_mb": peak_rss_mb(),
        "map_memory_mb": f.memory_bytes() / 1e6,
        "resumed_at_reading": run.get("resumed_at_reading"),
        "checkpoints_written": n_checkpoints,
        "config": config.to_dict(),
    }
    if relations is not None:
        try:
            m["relations"] = relation_error(run["t"], run["poses"], relations)
        except ValueError as exc:  # a trajectory so far may cover no relation yet
            if complete:
                raise
            m["relations"] = {"error": str(exc)}
    return m


def _write_outputs(out: Path, f, run: dict, metrics: dict, *, picture: bool) -> dict:
    """The best particle's map and the trajectory, the PNG (if `picture`: matplotlib
    costs more than the rest of a checkpoint, ~0.7 s) and metrics.json; returns the metrics."""
    from cslam.io.mapserver import save_map
    from cslam.io.tum import write_tum
    from cslam.slam_log import save_png

    occ_map = f.best_map()
    save_map(out / "map.yaml", occ_map)
    write_tum(out / "trajectory.tum", run["t"], run["poses"])
    if picture:
        save_png(out / "map.png", occ_map, run["poses"])
    write_json(out / "metrics.json", metrics)
    return metrics
