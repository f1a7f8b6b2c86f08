"""`cslam merge A.yaml B.yaml [C.yaml ...]`: merge map_server maps without known start poses.

Writes into --out: merged.pgm + merged.yaml (in the reference map's frame),
transforms.json (one entry per input map: name, dx, dy in m, dyaw in rad such
that p_merged = R(dyaw) p + (dx, dy), confidence, acceptance_index, accepted),
merged.png (each robot's map in its own colour) and metrics.json.

A map is named by its file stem; when stems repeat (`cslam run` writes
robot_0/map.yaml, robot_1/map.yaml, ...) and the folders' names do not, by its
folder's name, as `cslam run`'s own transforms.json names them. `--prior
transforms.json` (an earlier merge's, or a run's) adds, for each pair of maps
both accepted there, their relative alignment to the search's hypotheses: maps
that grew since are merged again from where the last merge left them, each
alignment judged as the search's own are.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from cslam.commands.common import add_common, prepare_out, write_json
from cslam.errors import InputError

# one colour (BGR) per robot in merged.png
_COLOURS = [(60, 60, 220), (60, 180, 60), (220, 120, 40), (40, 180, 220), (180, 60, 180), (120, 120, 0), (0, 120, 220), (150, 150, 150)]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("maps", nargs="+", type=Path, help="map_server YAML files, one per robot (at least two)")
    parser.add_argument("--method", choices=("ours", "mexplore"), default="ours", help="merging method (default ours)")
    parser.add_argument("--reference", default=None, help="name of the map whose frame is the merged frame (default: the first)")
    parser.add_argument("--prior", type=Path, default=None, metavar="TRANSFORMS_JSON",
                        help="transforms.json of an earlier merge or run: the alignments of its accepted maps are "
                             "tried again (matched by name), and judged as the search's own")
    add_common(parser, default_out="out/merge")


def main(args: argparse.Namespace) -> int:
    import numpy as np

    from cslam.io.mapserver import load_map, save_map
    from cslam.merge.api import merge_maps, nearest_pair

    if len(args.maps) < 2:
        raise InputError("merge: give at least two map YAML files")
    names = map_names(args.maps)
    reference = 0
    if args.reference is not None:
        if args.reference not in names:
            raise InputError(f"merge: --reference {args.reference!r} is not one of {names}")
        reference = names.index(args.reference)
    priors = prior_pairs(args.prior, names) if args.prior is not None else {}
    grids = [load_map(p) for p in args.maps]
    out = prepare_out(args.out)
    t0 = time.perf_counter()
    result = merge_maps(grids, names, method=args.method, reference=reference, rng=np.random.default_rng(args.seed),
                        prior_pairs=priors)
    elapsed = time.perf_counter() - t0
    save_map(out / "merged.yaml", result.merged)
    write_json(out / "transforms.json", [t.as_dict() for t in result.transforms])
    _write_png(out / "merged.png", grids, result, reference)
    write_json(
        out / "metrics.json",
        {
            "method": args.method,
            "reference": names[reference],
            "maps": len(grids),
            "maps_merged": int(sum(t.accepted for t in result.transforms)),
            "prior_pairs": len(priors),
            "merge_time_s": elapsed,
            "merged_cells": list(result.merged.shape),
            "pairs": [
                {
                    "a": names[i],
                    "b": names[j],
                    "accepted": p.accepted,
                    "confidence": p.confidence,
                    "acceptance_index": p.acceptance_index,
                    "overlap_cells": p.overlap_cells,
                    "reason": p.reason,
                }
                for (i, j), p in result.pairs.items()
            ],
            "inconsistent_edges": [[names[i], names[j]] for i, j in result.inconsistent_edges],
        },
    )
    for k, t in enumerate(result.transforms):
        state = "merged" if t.accepted else "not merged (no reliable overlap yet)"
        print(f"{t.name}: {state}  dx={t.dx:.3f} m dy={t.dy:.3f} m dyaw={np.rad2deg(t.dyaw):.2f} deg  acceptance={t.acceptance_index:.3f}")
        nearest = None if t.accepted else nearest_pair(result.pairs, k)
        if nearest is not None:
            # why: the reason of the pair whose confidence and index the line shows (all pairs are in metrics.json)
            print(f"  nearest: {nearest.reason}")
    print(f"wrote {out / 'merged.yaml'}, transforms.json, merged.png, metrics.json")
    return 0


def map_names(paths: list[Path]) -> list[str]:
    """File stems, or the folders' names where the stems repeat and those do not.

    Raises:
        InputError: neither is unique.
    """
    stems = [Path(p).stem for p in paths]
    if len(set(stems)) == len(stems):
        return stems
    folders = [Path(p).resolve().parent.name for p in paths]
    if len(set(folders)) == len(folders):
        return folders
    raise InputError(f"merge: map names must be unique; file stems {stems} and folder names {folders} both repeat")


def prior_pairs(path: Path, names: list[str]) -> dict:
    """{(i, j): transform of map j into map i's frame} for the pairs of `names` both
    accepted in a transforms.json (a list of {name, dx, dy, dyaw, accepted}).

    Raises:
        InputError: the file is missing or not such a list (the entry and field named).
    """
    import numpy as np

    from cslam.io.jsonfile import read_json
    from cslam.merge import transform as tf

    try:
        entries = read_json(path)
    except FileNotFoundError:
        raise InputError(f"{path}: no such file (--prior wants a transforms.json)") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read it ({exc.strerror})") from None
    if not isinstance(entries, list):
        raise InputError(f"{path}: expected a list of transforms, one per map")
    placed: dict[str, np.ndarray] = {}
    for k, e in enumerate(entries):
        if not isinstance(e, dict):
            raise InputError(f"{path}: entry {k} is not an object")
        for field in ("name", "dx", "dy", "dyaw", "accepted"):
            if field not in e:
                raise InputError(f"{path}: entry {k} has no field {field!r}")
        t = np.array([e["dx"], e["dy"], e["dyaw"]], dtype=object)
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) for v in t):
            raise InputError(f"{path}: entry {k} ({e['name']!r}): dx, dy, dyaw must be finite numbers")
        if e["accepted"] is True:
            placed[str(e["name"])] = t.astype(np.float64)
    return {
        (i, j): tf.compose(tf.invert(placed[a]), placed[b])
        for i, a in enumerate(names) for j, b in enumerate(names)
        if i < j and a in placed and b in placed
    }


def _write_png(path: Path, grids: list, result, reference: int) -> None:
    """Free space light grey, unknown mid grey, each merged robot's walls in its colour."""
    import cv2
    import numpy as np

    from cslam.merge import render
    from cslam.merge import transform as tf
    from cslam.merge.resample import resample

    merged = result.merged
    occ_all, free_all = render.masks(merged)
    img = np.full(merged.shape + (3,), 128, np.uint8)
    img[free_all] = (235, 235, 235)
    img[occ_all] = (0, 0, 0)
    ny, nx = merged.shape
    for k, (g, t) in enumerate(zip(grids, result.transforms)):
        if not t.accepted:
            continue
        g = resample(g, merged.resolution_m)
        pts = tf.apply(np.array([t.dx, t.dy, t.dyaw]), render.points_of(render.masks(g)[0], g))
        ixy = merged.cell_of(pts)
        ok = (ixy[:, 0] >= 0) & (ixy[:, 0] < nx) & (ixy[:, 1] >= 0) & (ixy[:, 1] < ny)
        img[ixy[ok, 1], ixy[ok, 0]] = _COLOURS[k % len(_COLOURS)]
    tmp = path.with_name(path.stem + ".tmp.png")
    if not cv2.imwrite(str(tmp), img[::-1]):  # PNG rows top first
        raise OSError(f"cannot write {path}")
    tmp.replace(path)
