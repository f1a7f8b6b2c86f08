"""`cslam merge A.yaml B.yaml [C.yaml ...]`: merge map_server maps without known start poses.

Writes into --out: merged.pgm + merged.yaml (in the reference map's frame),
transforms.json (one entry per input map: name, dx, dy in m, dyaw in rad such
that p_merged = R(dyaw) p + (dx, dy), confidence, acceptance_index, accepted),
merged.png (each robot's map in its own colour) and metrics.json.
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
    parser.add_argument("--reference", default=None, help="stem of the map whose frame is the merged frame (default: the first)")
    add_common(parser, default_out="out/merge")


def main(args: argparse.Namespace) -> int:
    import numpy as np

    from cslam.io.mapserver import load_map, save_map
    from cslam.merge.api import merge_maps

    if len(args.maps) < 2:
        raise InputError("merge: give at least two map YAML files")
    names = [p.stem for p in args.maps]
    if len(set(names)) != len(names):
        raise InputError(f"merge: map names (file stems) must be unique, got {names}")
    reference = 0
    if args.reference is not None:
        if args.reference not in names:
            raise InputError(f"merge: --reference {args.reference!r} is not one of {names}")
        reference = names.index(args.reference)
    grids = [load_map(p) for p in args.maps]
    out = prepare_out(args.out)
    t0 = time.perf_counter()
    result = merge_maps(grids, names, method=args.method, reference=reference, rng=np.random.default_rng(args.seed))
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
    for t in result.transforms:
        state = "merged" if t.accepted else "not merged (no reliable overlap yet)"
        print(f"{t.name}: {state}  dx={t.dx:.3f} m dy={t.dy:.3f} m dyaw={np.rad2deg(t.dyaw):.2f} deg  acceptance={t.acceptance_index:.3f}")
    print(f"wrote {out / 'merged.yaml'}, transforms.json, merged.png, metrics.json")
    return 0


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
