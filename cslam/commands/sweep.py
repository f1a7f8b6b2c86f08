"""`cslam sweep CONFIG.yaml`: an experiment grid, resumable, local pool or Ray."""

from __future__ import annotations

import argparse
from pathlib import Path

from cslam.commands.common import add_common, prepare_out, write_json


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", type=Path, help="sweep YAML (see cslam/sweep.py for the keys)")
    p.add_argument("--backend", choices=["local", "ray"], default="local", help="local process pool (default) or Ray")
    p.add_argument("--address", default=None, help="Ray cluster address (default: start a local instance)")
    p.add_argument("--workers", type=int, default=None, help="parallel runs (default: CPU count)")
    p.add_argument("--limit", type=int, default=None, help="run at most this many new grid points")
    add_common(p, default_out="runs/sweep")


def main(args: argparse.Namespace) -> int:
    import time

    from cslam.sweep import load_sweep_config, run_sweep, summarize

    cfg = load_sweep_config(args.config)
    out = prepare_out(args.out)
    t0 = time.perf_counter()
    rows = run_sweep(cfg, out, backend=args.backend, workers=args.workers, address=args.address, limit=args.limit)
    summary = summarize(rows, out)
    summary["sweep_wall_s"] = time.perf_counter() - t0
    summary["grid_size"] = len(cfg.grid())
    write_json(out / "metrics.json", summary)
    print(f"cslam sweep: {summary['runs_ok']} runs ok, {summary['runs_failed']} failed of {len(cfg.grid())} -> {out}")
    return 0
