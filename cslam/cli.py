"""The `cslam` command line.

Each subcommand lives in `cslam/commands/<name>.py` and defines
`add_arguments(parser)` and `main(args) -> int`. Those modules import heavy
things (torch, pybullet) inside `main`, so `cslam --help` and `cslam slam-log`
work where PyBullet is absent. Every command takes `--seed` and `--out`.

User errors (`cslam.errors.InputError`, `sim.errors.SimInputError`, any
ValueError raised on input) print one line and exit with status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# (subcommand, module in cslam.commands, one-line help)
COMMANDS: list[tuple[str, str, str]] = [
    ("run", "run", "simulate N robots in a world, run CSLAM, merge, evaluate (the main job)"),
    ("sim-demo", "sim_demo", "headless simulation only: top-down PNG and a log of scans"),
    ("slam-log", "slam_log", "run the RBPF on a recorded log (CARMEN .clf/.log, ROS bag)"),
    ("eval-relations", "eval_relations", "Kuemmerle relation error of a TUM trajectory"),
    ("merge", "merge", "merge ROS map_server maps without known start poses"),
    ("gen-data", "gen_data", "generate ANN training data from the simulator"),
    ("train-ann", "train_ann", "train the ANN sensor model (Levenberg-Marquardt or Adam)"),
    ("eval-ann", "eval_ann", "evaluate an ANN sensor model per range band"),
    ("sweep", "sweep", "run an experiment grid (local pool or Ray)"),
    ("bench", "bench", "performance figures (see BENCHMARKS.md)"),
    ("plot-noise", "plot_noise", "plot the LDS-01 noise model against the datasheet bands"),
]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="cslam", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module_name, help_text in COMMANDS:
        try:
            module = importlib.import_module(f"cslam.commands.{module_name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"cslam.commands.{module_name}":
                raise
            continue  # not built yet
        p = sub.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(p)
        p.set_defaults(_module=module)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "_module", None) is None:
        parser.print_help()
        return 1
    try:
        return int(args._module.main(args) or 0)
    except KeyboardInterrupt:
        print("cslam: interrupted", file=sys.stderr)
        _resume_hint(args)
        return 130
    except (ValueError, FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        # InputError and SimInputError are ValueErrors whose message names the place.
        print(f"cslam {args.command}: error: {exc}", file=sys.stderr)
        return 2


def _resume_hint(args) -> None:
    """After a stop, say how to continue when the command left a checkpoint (run, slam-log)."""
    out = getattr(args, "out", None)
    if out is None or not hasattr(args, "resume") or getattr(args, "no_checkpoint", False):
        return
    from pathlib import Path

    if (Path(out) / "checkpoint.npz").exists():
        print(f"cslam: {Path(out) / 'checkpoint.npz'} holds the run so far; "
              f"the same command with --resume continues it", file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
