"""`cslam slam-log LOG`: run the RBPF on a recorded log (CARMEN .clf/.log, ROS bag).

Writes into --out: map.pgm + map.yaml (map_server), trajectory.tum (one pose per
laser reading, input timestamps), map.png (map with the path), metrics.json.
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
    add_common(parser, default_out="out/slam_log")


def main(args: argparse.Namespace) -> int:
    from cslam.config import get_profile, load_config
    from cslam.errors import InputError
    from cslam.io.logs import read_log
    from cslam.io.mapserver import save_map
    from cslam.io.tum import write_tum
    from cslam.slam_log import peak_rss_mb, recovery_counts, run_filter, save_png

    config = get_profile(args.profile)
    if args.config is not None:
        config = load_config(args.config, base=config)
    if args.particles is not None:
        if args.particles < 1:
            raise InputError(f"--particles: must be >= 1, got {args.particles}")
        config = config.with_particles(args.particles)
    log = read_log(args.log, skip_bad=args.skip_bad, scan_topic=args.scan_topic, odom_topic=args.odom_topic,
                   repair_reversed_odometry=not args.no_odom_repair)
    out = prepare_out(args.out)
    run = run_filter(log.readings, log.spec, config, seed=args.seed, progress=not args.no_progress)
    f = run["rbpf"]
    occ_map = f.best_map()
    save_map(out / "map.yaml", occ_map)
    write_tum(out / "trajectory.tum", run["t"], run["poses"])
    save_png(out / "map.png", occ_map, run["poses"])
    metrics = {
        "log": str(args.log),
        "particles": config.filter.particles,
        "profile": args.profile,
        "seed": args.seed,
        "scans_read": len(log.readings),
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
        "config": config.to_dict(),
    }
    if args.relations is not None:
        from cslam.relations import load_relations, relation_error

        metrics["relations"] = relation_error(run["t"], run["poses"], load_relations(args.relations))
    write_json(out / "metrics.json", metrics)
    rel = metrics.get("relations")
    summary = f"processed {f.n_processed}/{len(log.readings)} scans in {run['wall_s']:.1f} s"
    if rel:
        summary += f"; relation error {rel['trans_err_mean_m']:.3f} +/- {rel['trans_err_std_m']:.3f} m"
    print(f"{summary}; wrote {out}", file=sys.stderr)
    return 0
