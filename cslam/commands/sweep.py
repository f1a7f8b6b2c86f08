"""`cslam sweep CONFIG.yaml`: an experiment grid, resumable, local pool or Ray.

Exit codes: 0 done, 2 bad input (one line naming the file and field), 3 worker
processes died (the finished rows are saved; re-run the same command to resume).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cslam.commands.common import add_common, prepare_out, write_json


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", type=Path, help="sweep YAML (see cslam/sweep.py for the keys)")
    p.add_argument("--backend", choices=["local", "ray"], default="local", help="local process pool (default) or Ray")
    p.add_argument("--address", default=None, help="Ray cluster address (default: start a local instance)")
    p.add_argument("--workers", type=int, default=None, help="parallel runs (default: CPU count); each run's filter gets "
                        "cores // workers threads, so 1 worker uses every core too")
    p.add_argument("--limit", type=int, default=None, help="run at most this many new grid points")
    p.add_argument("--runner", choices=["cslam", "synthetic"], default="cslam",
                   help="cslam: a real `cslam run` per grid point (default); synthetic: simulates nothing, "
                        "deterministic rows, to check the sweep machinery or a Ray cluster")
    add_common(p, default_out="runs/sweep")


def main(args: argparse.Namespace) -> int:
    import sys
    import time

    from cslam.errors import InputError
    from cslam.sweep import RUNNERS, SweepWorkersDied, load_sweep_config, run_sweep, summarize

    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers: must be >= 1, got {args.workers}")
    if args.limit is not None and args.limit < 0:
        raise InputError(f"--limit: must be >= 0, got {args.limit}")
    cfg = load_sweep_config(args.config)
    out = prepare_out(args.out)
    t0 = time.perf_counter()
    try:
        rows = run_sweep(cfg, out, backend=args.backend, workers=args.workers, address=args.address,
                         limit=args.limit, runner=RUNNERS[args.runner])
    except SweepWorkersDied as exc:
        print(f"cslam sweep: {exc}", file=sys.stderr)
        return 3
    summary = summarize(rows, out)
    summary["sweep_wall_s"] = time.perf_counter() - t0
    summary["grid_size"] = len(cfg.grid())
    write_json(out / "metrics.json", summary)
    print(f"cslam sweep: {summary['runs_ok']} runs ok, {summary['runs_failed']} failed of {len(cfg.grid())} -> {out}")
    return 0
