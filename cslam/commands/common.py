"""Options and helpers every subcommand shares (--seed, --out, metrics.json)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any


def add_common(parser: argparse.ArgumentParser, *, default_out: str) -> None:
    parser.add_argument("--seed", type=int, default=0, help="seed of every random generator (default 0)")
    parser.add_argument("--out", type=Path, default=Path(default_out), help=f"output folder (default {default_out})")


def prepare_out(out: Path) -> Path:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    return out


def safe_child(out: Path, name: str) -> Path:
    """`out / name`, refusing names that would leave `out` (from untrusted input)."""
    base = Path(out).resolve()
    target = (base / name).resolve()
    if base != target and base not in target.parents:
        raise ValueError(f"output name {name!r} would leave the output folder {out}")
    return target


def write_json(path: Path, data: Any) -> None:
    """Write JSON whole or not at all (`cslam.io.atomic`), so a crash never leaves half a file."""
    from cslam.io.atomic import atomic_file

    with atomic_file(path) as f:
        json.dump(data, f, indent=2, sort_keys=False, default=_to_builtin)
        f.write("\n")


def _to_builtin(obj: Any) -> Any:
    import numpy as np

    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")
