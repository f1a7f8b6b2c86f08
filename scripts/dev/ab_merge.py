"""Check a change to map merging: the same merges, and how much time.

Two subcommands, what BENCHMARKS.md's session-18 merge figures came from:

    # same-process A/B of merge_pair against another commit (CPU time, paired medians)
    python scripts/dev/ab_merge.py speed --base d6867ed --radius 7.5 8 --reps 10
    # the same on the first 40 pairs of the worlds set (or --set twins)
    python scripts/dev/ab_merge.py speed --base d6867ed --set worlds --pairs 40 --reps 5
    # every field of two merge benchmark runs' rows.json, row by row
    python scripts/dev/ab_merge.py rows OLD/rows.json NEW/rows.json

`speed` checks out `--base` in a temporary git worktree and loads its `cslam`
beside this checkout's in one process. The two take turns on the same pairs
(`merge.benchmark._disk_pairs`, the growth pairs), so the machine's drift,
which moved times by 2x within minutes in session 18, slows both alike. It
also says whether both gave identical results (transform, index, reason).
Each copy's modules are put back into `sys.modules` before its calls, since
some functions import lazily. The first call of each copy compiles its numba
kernels (into the worktree's own cache) and is not timed.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _git_worktree import REPO, base_worktree  # noqa: E402


def _load(root: Path) -> dict:
    """Import `cslam` from `root`; returns its modules (sys.modules is left holding them)."""
    for name in [k for k in sys.modules if k == "cslam" or k.startswith("cslam.")]:
        del sys.modules[name]
    sys.path.insert(0, str(root))
    try:
        importlib.import_module("cslam.merge.api")
        importlib.import_module("cslam.merge.benchmark")
    finally:
        sys.path.remove(str(root))
    return {k: v for k, v in sys.modules.items() if k == "cslam" or k.startswith("cslam.")}


def _use(mods: dict) -> None:
    sys.modules.update(mods)


def _merge_all(mods: dict, pairs) -> tuple[float, list]:
    _use(mods)
    api = mods["cslam.merge.api"]
    c0 = time.process_time()
    out = [api.merge_pair(p.map_a, p.map_b, method="ours", rng=np.random.default_rng(0)) for p in pairs]
    return (time.process_time() - c0) * 1000.0 / len(pairs), out


def _same(a, b) -> bool:
    return all(np.array_equal(x.transform, y.transform) and x.accepted == y.accepted and x.reason == y.reason
               and x.acceptance_index == y.acceptance_index for x, y in zip(a, b))


def _pair_sets(bench, which: str, radii: list[float], n_pairs: int) -> list[tuple[str, list]]:
    """(label, pairs) to time: the growth pairs of each radius, or the first
    `n_pairs` of the worlds or twin set (seed 0), where the wide search runs."""
    if which == "growth":
        return [(f"{r:g} m disk", bench._disk_pairs(n_pairs, 0, r, no_overlap_fraction=0.0)) for r in radii]
    if which == "worlds":
        return [("worlds set", bench.generate_pairs(n_pairs, 0, plan_source="worlds"))]
    return [("twin set", bench.twin_pairs(n_pairs, 0))]


def speed(base: str, radii: list[float], reps: int, n_pairs: int, which: str = "growth") -> int:
    with base_worktree(base, "ab_merge_") as tree:
        new = _load(REPO)
        old = _load(tree)
        for label, pairs in _pair_sets(new["cslam.merge.benchmark"], which, radii, n_pairs):
            _merge_all(new, pairs[:1])
            _merge_all(old, pairs[:1])
            ratios, t_new, t_old, same = [], [], [], True
            for _ in range(reps):
                a, ra = _merge_all(new, pairs)
                b, rb = _merge_all(old, pairs)
                ratios.append(a / b)
                t_new.append(a)
                t_old.append(b)
                same = same and _same(ra, rb)
            side = float(np.mean([np.sqrt(p.map_a.log_odds.size) for p in pairs]))
            print(f"{label}, {side:.0f} cells: this {np.median(t_new):.1f} ms, {base} {np.median(t_old):.1f} ms per pair; "
                  f"paired ratio median {np.median(ratios):.3f} ({min(ratios):.3f}-{max(ratios):.3f}), "
                  f"{reps} turns of {len(pairs)} pairs; identical results: {same}")
    return 0


EXACT = ("pair", "method", "kind", "source", "accepted", "success", "false_merge", "reason", "overlap_cells",
         "wall_agree_cells", "map_success")
TIMES = ("ms", "cpu_ms")


def rows(old_path: Path, new_path: Path) -> int:
    old, new = json.loads(old_path.read_text()), json.loads(new_path.read_text())
    if len(old) != len(new):
        print(f"{len(old)} rows against {len(new)}: not the same benchmark")
        return 1
    outcome, floats, max_diff = 0, 0, 0.0
    for a, b in zip(old, new):
        for k in EXACT:
            if a.get(k) != b.get(k):
                outcome += 1
                print(f"outcome differs: {a.get('source')} pair {a.get('pair')}: {k} {a.get(k)!r} -> {b.get(k)!r}")
                break
        for k in set(a) - set(EXACT) - set(TIMES):
            u, v = a.get(k), b.get(k)
            if isinstance(u, float) and isinstance(v, float):
                if not (u == v or (u != u and v != v)):
                    floats += 1
                    max_diff = max(max_diff, abs(u - v))
            elif u != v:
                floats += 1
    print(f"{len(old)} rows: {outcome} with another outcome, {floats} other fields differ "
          f"(largest float difference {max_diff:.3g}); times not compared")
    return 0 if outcome == 0 and floats == 0 else 1


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    sp = sub.add_parser("speed", help="same-process A/B of merge_pair against another commit")
    sp.add_argument("--base", required=True, help="commit (or branch) to compare with")
    sp.add_argument("--radius", type=float, nargs="+", default=[7.5, 8.0], help="growth pair radii, m")
    sp.add_argument("--reps", type=int, default=10, help="turns of each copy over the pairs")
    sp.add_argument("--pairs", type=int, default=5, help="pairs per radius (or of the set)")
    sp.add_argument("--set", dest="which", choices=("growth", "worlds", "twins"), default="growth",
                    help="growth pairs of each --radius (default), or the worlds or twin set's first --pairs")
    rp = sub.add_parser("rows", help="compare two merge benchmark rows.json files")
    rp.add_argument("old", type=Path)
    rp.add_argument("new", type=Path)
    args = ap.parse_args(argv)
    if args.cmd == "speed":
        return speed(args.base, args.radius, args.reps, args.pairs, args.which)
    return rows(args.old, args.new)


if __name__ == "__main__":
    sys.exit(main())
