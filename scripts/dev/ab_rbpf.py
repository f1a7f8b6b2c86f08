"""Check a change to the RBPF's hot loops: the same filter, and how much time.

    # digests of the bench rooms' final poses and weights (equal digests: the same run, bit for bit)
    python scripts/dev/ab_rbpf.py digests
    # same-process A/B of ScanMatcher.match against another commit's cslam/matcher.py
    python scripts/dev/ab_rbpf.py speed --base d6867ed --particles 300 --reps 20

`digests` runs `cslam.bench_rbpf.time_per_scan` on the bench rooms (LDS 30 /
300 / 600 particles, `turtlebot3` profile; SICK 30 / 100, `sick` profile, a
20 x 15 m room), one thread, 20 processed scans, seed 0, and prints the
two digests of each with its time. Session 17's digests are in its closing
note (LDS 300: 67f68312cd / d0f824a45d).

`speed` builds the bench room's filter (15 scans), loads `cslam/matcher.py`
of `--base` (from a temporary git worktree) as a second module beside this
checkout's, checks that both matchers give the same poses, scores and
likelihoods on that filter state, then calls the two in turn and prints the
median of the paired ratios (the machine's speed drifts between runs, so only
a ratio taken this way means much). Only the matcher module is swapped: the
grid, config and the rest are this checkout's, so it suits changes confined to
`matcher.py`.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _git_worktree import REPO, base_worktree  # noqa: E402

sys.path.insert(0, str(REPO))

from cslam import bench_rbpf as br  # noqa: E402
from cslam.config import get_profile  # noqa: E402
from cslam.scan import ScanSpec  # noqa: E402

SICK = ScanSpec.uniform(180, -np.pi / 2, np.pi / 180, 0.0, 50.0)


def digests(lds: list[int], sick: list[int]) -> int:
    runs = [("lds", ScanSpec.lds01(), get_profile("turtlebot3"), (8.0, 6.0), p) for p in lds]
    runs += [("sick", SICK, get_profile("sick"), (20.0, 15.0), p) for p in sick]
    for name, spec, cfg, room, p in runs:
        r = br.time_per_scan(spec, cfg, p, room_m=room, n_processed=20, seed=0, threads=1)
        print(f"{name} {p} particles: poses {r['poses_sha1'][:10]} weights {r['weights_sha1'][:10]} "
              f"({r['cpu_ms_per_processed_scan']:.1f} CPU ms per scan)")
    return 0


def _filter_state(particles: int):
    """The bench room's filter after 15 scans, and the arguments of its next match."""
    from cslam.rbpf import Rbpf

    spec, config = ScanSpec.lds01(), get_profile("turtlebot3")
    cfg = replace(config, filter=replace(config.filter, particles=particles, linear_update=0.0,
                                         angular_update=0.0, temporal_update=-1.0)).validate()
    segs = br.room_segments(8.0, 6.0)
    t, _, odom, ranges = br.synthetic_log(spec, segs, br.square_route(8.0, 6.0), np.random.default_rng(0),
                                          step_m=0.1, range_std_m=0.01)
    f = Rbpf(spec, cfg, np.random.default_rng(0), initial_pose=odom[0])
    captured = {}
    match = f.matcher.match

    def capture(grids, poses, *a, **k):
        captured["call"] = (grids, poses.copy(), a, k)
        return match(grids, poses, *a, **k)

    f.matcher.match = capture
    for k in range(16):
        f.update(odom[k], ranges[k], t[k])
    return cfg, captured["call"]


def speed(base: str, particles: int, reps: int) -> int:
    from cslam import matcher as new_matcher

    cfg, (grids, poses, args, kwargs) = _filter_state(particles)
    with base_worktree(base, "ab_rbpf_") as tree:
        # numba caches a module's kernels by its file; the module must be in
        # sys.modules under its name before it runs
        spec = importlib.util.spec_from_file_location("cslam_matcher_base", tree / "cslam" / "matcher.py")
        old_matcher = importlib.util.module_from_spec(spec)
        sys.modules["cslam_matcher_base"] = old_matcher
        spec.loader.exec_module(old_matcher)
        new, old = new_matcher.ScanMatcher(cfg.matcher), old_matcher.ScanMatcher(cfg.matcher)
        rn, ro = new.match(grids, poses, *args, **kwargs), old.match(grids, poses, *args, **kwargs)
        same = all(np.array_equal(getattr(rn, k), getattr(ro, k)) for k in ("poses", "score", "log_lik"))
        print(f"{particles} particles: the same poses, scores and likelihoods as {base}: {same}")
        ratios = []
        for _ in range(reps):
            c0 = time.process_time()
            new.match(grids, poses, *args, **kwargs)
            c1 = time.process_time()
            old.match(grids, poses, *args, **kwargs)
            c2 = time.process_time()
            ratios.append((c1 - c0) / (c2 - c1))
        print(f"match: this / {base} = {np.median(ratios):.3f} (paired median of {reps}, "
              f"{min(ratios):.3f}-{max(ratios):.3f})")
    return 0 if same else 1


def main(argv: list[str] | None = None) -> int:
    import numba

    numba.set_num_threads(1)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    dp = sub.add_parser("digests", help="time_per_scan digests of the bench rooms")
    dp.add_argument("--lds", type=int, nargs="*", default=[30, 300, 600], help="LDS particle counts")
    dp.add_argument("--sick", type=int, nargs="*", default=[30, 100], help="SICK particle counts")
    sp = sub.add_parser("speed", help="same-process A/B of ScanMatcher.match against another commit")
    sp.add_argument("--base", required=True, help="commit (or branch) to compare with")
    sp.add_argument("--particles", type=int, default=300)
    sp.add_argument("--reps", type=int, default=20)
    args = ap.parse_args(argv)
    if args.cmd == "digests":
        return digests(args.lds, args.sick)
    return speed(args.base, args.particles, args.reps)


if __name__ == "__main__":
    sys.exit(main())
