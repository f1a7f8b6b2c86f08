"""`cslam bench`: the performance figures of BENCHMARKS.md, measured in one run.

Sections (`--only a,b`): `sim` (our env against a bare PyBullet loop, kinematic
fast mode), `rbpf` (ms per processed scan vs particles, LDS and SICK scans, map
memory), `logs` (parsing whole CARMEN logs from ../shared/datasets), `merge`
(ours vs the m-explore baseline on the generated pair set), `ann` (sensor
model inference against the identity model). Every section's figures are
ratios or rates measured in this same run; nothing is compared with numbers
from another machine. Results go to `--out/metrics.json`, one key per section.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from cslam.commands.common import add_common, prepare_out, write_json

SECTIONS = ("sim", "rbpf", "logs", "merge", "ann")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--only", default=",".join(SECTIONS), help=f"comma-separated sections: {', '.join(SECTIONS)}")
    p.add_argument("--quick", action="store_true", help="smaller workloads (a smoke run, figures are noisier)")
    p.add_argument("--datasets", type=Path, default=None,
                   help="folder of the CARMEN logs (default: $CSLAM_DATASETS or ../shared/datasets)")
    add_common(p, default_out="runs/bench")


def _datasets_dir(arg: Path | None) -> Path:
    if arg is not None:
        return arg
    env = os.environ.get("CSLAM_DATASETS")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2].parent / "shared" / "datasets"


def main(args: argparse.Namespace) -> int:
    wanted = [s.strip() for s in args.only.split(",") if s.strip()]
    unknown = sorted(set(wanted) - set(SECTIONS))
    if unknown:
        raise ValueError(f"--only: unknown section(s) {', '.join(unknown)}; known: {', '.join(SECTIONS)}")
    out = prepare_out(args.out)
    results: dict = {"quick": bool(args.quick), "cpu_count": os.cpu_count()}
    metrics_path = out / "metrics.json"
    for section in wanted:
        t0 = time.perf_counter()
        print(f"cslam bench: {section} ...", file=sys.stderr)
        results[section] = _run_section(section, args)
        results[section + "_bench_wall_s"] = round(time.perf_counter() - t0, 2)
        write_json(metrics_path, results)  # as we go: a long bench interrupted keeps what it measured
    print(f"cslam bench: {', '.join(wanted)} -> {metrics_path}")
    return 0


def _run_section(section: str, args: argparse.Namespace) -> dict:
    quick = args.quick
    if section == "sim":
        from sim.bench import bench_compare

        robots = (1, 2, 4) if quick else (1, 2, 4, 8)
        return bench_compare(robots, 2.0 if quick else 8.0, repeats=1 if quick else 2, clock="cpu")
    if section == "rbpf":
        from cslam.bench_rbpf import bench_rbpf

        counts = (30, 100) if quick else (30, 100, 300, 600)
        return bench_rbpf(counts, n_processed=5 if quick else 20, seed=args.seed, with_memory_lap=not quick)
    if section == "logs":
        from cslam.io.logs import bench_read_log

        root = _datasets_dir(args.datasets)
        if not root.is_dir():
            return {"skipped": f"no datasets folder at {root} (set --datasets or CSLAM_DATASETS)"}
        found = {}
        for name in ("aces", "fr079", "mit-csail"):
            path = root / name / f"{name}.clf"
            found[name] = bench_read_log(path, repeats=1 if quick else 3) if path.is_file() else {"skipped": f"{path} absent"}
        return found
    if section == "merge":
        from cslam.merge.benchmark import run_suite

        if quick:
            return run_suite(40, seed=args.seed, growth=False, show_progress=True)
        # The synthetic set, pairs from the shipped worlds' rasters, pairs of maps
        # the RBPF built in simulation (cached under --out/rbpf_maps), look-alike
        # places (every merge there is false), and large maps.
        return run_suite(300, seed=args.seed, growth=True, show_progress=True, world_pairs=100, rbpf=True,
                         rbpf_cache_dir=args.out / "rbpf_maps", twins=40, large=40)
    if section == "ann":
        from cslam.ann.bench import bench_inference

        return bench_inference("default", robots=4, beams=360, repeats=200 if quick else 2000, seed=args.seed)
    raise AssertionError(section)
