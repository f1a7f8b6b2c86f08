"""Every map exchange's pairs against the truth: record a run's maps, merge them again.

`cslam run` merges the robots' maps at every exchange; metrics.json says which
exchanges placed a robot falsely, not why. This tool keeps the maps of every
exchange so that merging can be tried again on them offline, with or without
the earlier exchanges' alignments as priors:

    # run `cslam run` with these options for seeds 0-9, save each exchange's maps
    python scripts/dev/exchanges.py record --world loop --particles 30 --ann none \\
        --seeds 0-9 --out /tmp/ex/loop30
    # merge every exchange again as the pipeline does; per exchange and pair the
    # error against the truth of what was accepted
    python scripts/dev/exchanges.py replay /tmp/ex/loop30

Merging does not feed back into a robot's SLAM, so the recorded maps are those
any merge rule would have seen. `replay` merges through the pipeline's own
`merge_exchange` (an alignment accepted at one exchange is a prior at the next
ones, the same seeds), so it also replays `--robots` 3 or 4.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from cslam.maps import OccupancyMap
from cslam.metrics import is_false_placement, placement_error


def _seeds(text: str) -> list[int]:
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def _record_one(args: tuple) -> str:
    world, robots, particles, ann, seed, duration, out = args
    from cslam.runner import RunConfig, simulate

    folder = Path(out) / f"seed{seed}"
    folder.mkdir(parents=True, exist_ok=True)
    n = [0]

    def hook(rec, pipeline) -> None:
        maps = pipeline.latest_maps()
        names = [tr[0] for tr in rec.transforms]  # the robots this exchange merged, in its order
        arrays = {}
        for name in names:
            arrays[f"{name}__log_odds"] = maps[name].log_odds
            arrays[f"{name}__meta"] = np.array([maps[name].resolution_m, *maps[name].origin_xy])
        np.savez_compressed(folder / f"ex{n[0]:02d}.npz", t_s=np.array(rec.t), names=np.array(names), **arrays)
        n[0] += 1

    cfg = RunConfig(world=world, robots=robots, particles=particles, ann=ann, seed=seed,
                    max_duration_s=duration, kinematic=True, workers="local")
    data = simulate(cfg, progress=False, on_merge=hook)
    starts = {a: [float(v) for v in p] for a, p in data.start_pose_world.items()}
    (folder / "starts.json").write_text(json.dumps(starts))
    return f"seed {seed}: {n[0]} exchanges"


def record(a) -> None:
    jobs = [(a.world, a.robots, a.particles, a.ann, s, a.duration, a.out) for s in _seeds(a.seeds)]
    with ProcessPoolExecutor(a.workers) as pool:
        for line in pool.map(_record_one, jobs):
            print(line, flush=True)


def load_exchange(path: Path) -> tuple[float, dict[str, OccupancyMap]]:
    """(t_s, {robot: map}) of one recorded exchange, robots in the order it merged them."""
    z = np.load(path)
    names = [str(a) for a in z["names"]]
    maps = {}
    for name in names:
        meta = z[f"{name}__meta"]
        maps[name] = OccupancyMap(z[f"{name}__log_odds"], float(meta[0]), (float(meta[1]), float(meta[2])))
    return float(z["t_s"]), maps


def replay_run(folder: Path, use_priors: bool = True, confirm: int = 2) -> list[dict]:
    """Merge every recorded exchange again as the pipeline does.

    Returns one row per exchange and robot but the reference: t_s, name,
    accepted, false (accepted and off the truth by the metrics' rule), the
    errors, and the pair results (index, reason) behind it. `confirm`: the
    exchanges that must accept an alignment in a row (`merge.confirm`)."""
    from cslam.merge.confirm import ConfirmConfig, PairConfirmation
    from cslam.pipeline import merge_exchange

    starts = {k: np.array(v) for k, v in json.loads((folder / "starts.json").read_text()).items()}
    seed = int(folder.name.removeprefix("seed"))
    confirmation = PairConfirmation(ConfirmConfig(exchanges=confirm))
    rows = []
    for k, path in enumerate(sorted(folder.glob("ex*.npz"))):
        t, maps = load_exchange(path)
        if not use_priors:
            confirmation = PairConfirmation(ConfirmConfig(exchanges=confirm))
        res = merge_exchange(list(maps.values()), list(maps), confirmation, "ours", seed, k)
        ref = res.transforms[0].name
        for tr in res.transforms[1:]:
            e = placement_error((tr.dx, tr.dy, tr.dyaw), tr.name, ref, starts)
            false = tr.accepted and is_false_placement(e)
            rows.append(dict(t_s=t, name=tr.name, accepted=tr.accepted, false=bool(false),
                             trans_err_m=e["trans_err_m"], rot_err_deg=e["rot_err_deg"],
                             pairs={f"{i}-{j}": (round(p.acceptance_index, 4), p.reason)
                                    for (i, j), p in res.pairs.items()}))
    return rows


def _replay_one(args: tuple) -> tuple[str, list[dict]]:
    folder, use_priors, confirm = args
    return folder.name, replay_run(folder, use_priors, confirm)


def replay(a) -> None:
    folders = sorted(p for p in Path(a.folder).glob("seed*") if (p / "starts.json").exists())
    totals = dict(placements=0, accepted=0, false=0, runs_false=0, runs=0)
    with ProcessPoolExecutor(a.workers) as pool:
        for name, rows in pool.map(_replay_one, [(f, not a.no_priors, a.confirm) for f in folders]):
            line = "".join("F" if r["false"] else ("+" if r["accepted"] else ".") for r in rows)
            print(f"{name:8s} {line}", flush=True)
            if a.verbose:
                for r in rows:
                    print(f"   t={r['t_s']:6.1f} {r['name']} acc={r['accepted']} false={r['false']} "
                          f"err={r['trans_err_m']:.2f} m {r['rot_err_deg']:.1f} deg {r['pairs']}")
            totals["placements"] += len(rows)
            totals["accepted"] += sum(r["accepted"] for r in rows)
            totals["false"] += sum(r["false"] for r in rows)
            totals["runs_false"] += any(r["false"] for r in rows)
            totals["runs"] += 1
    print(json.dumps(totals))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record")
    r.add_argument("--world", default="loop")
    r.add_argument("--robots", type=int, default=2)
    r.add_argument("--particles", type=int, default=30)
    r.add_argument("--ann", default="none")
    r.add_argument("--seeds", default="0-9")
    r.add_argument("--duration", type=float, default=240.0)
    r.add_argument("--workers", type=int, default=2)
    r.add_argument("--out", required=True)
    q = sub.add_parser("replay")
    q.add_argument("folder")
    q.add_argument("--no-priors", action="store_true", help="merge every exchange afresh")
    q.add_argument("--confirm", type=int, default=2,
                   help="exchanges in a row that must accept an alignment before it is fused (1: none held)")
    q.add_argument("--workers", type=int, default=2)
    q.add_argument("--verbose", action="store_true")
    a = p.parse_args(argv)
    record(a) if a.cmd == "record" else replay(a)
    return 0


if __name__ == "__main__":
    sys.exit(main())
