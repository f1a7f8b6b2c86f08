"""Files a `cslam run` leaves behind: maps, trajectories, the summary figure, the GIF.

Per robot, in `robot_k/`: `map.pgm`/`map.yaml` (map_server), `trajectory.tum`
(the SLAM estimate in the robot's map frame, one row per laser reading) and
`ground_truth.tum` (the true poses expressed in the same map frame, i.e.
relative to the true start pose, so `evo_ape tum ground_truth.tum
trajectory.tum` compares them with no alignment). The merged map is in the
reference robot's map frame.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cslam import metrics as M
from cslam.maps import OccupancyMap


def write_outputs(out: Path, data, metrics: dict) -> list[Path]:
    """Write maps, trajectories and the merge's transforms; returns the files written."""
    from cslam.commands.common import write_json
    from cslam.io.mapserver import save_map
    from cslam.io.tum import write_tum

    out = Path(out)
    written: list[Path] = []
    for a in data.agents:
        res = data.result.robots.get(a)
        if res is None:
            continue
        d = out / a
        d.mkdir(parents=True, exist_ok=True)
        save_map(d / "map.yaml", res.map)
        write_tum(d / "trajectory.tum", res.t, res.poses)
        start = data.start_pose_world[a]
        tru = data.truth_poses[a]
        tru_map = M.compose(np.broadcast_to(M.inverse(start), tru.shape), tru) if len(tru) else tru
        write_tum(d / "ground_truth.tum", data.truth_t[a], tru_map)
        written += [d / "map.yaml", d / "map.pgm", d / "trajectory.tum", d / "ground_truth.tum"]
    if data.result.merges:
        mr = data.result.merges[-1].result
        save_map(out / "merged.yaml", mr.merged)
        transforms = [
            {"name": tr.name, "dx": float(tr.dx), "dy": float(tr.dy), "dyaw": float(tr.dyaw),
             "confidence": float(tr.confidence), "acceptance_index": float(tr.acceptance_index),
             "accepted": bool(tr.accepted)}
            for tr in mr.transforms
        ]
        write_json(out / "transforms.json", transforms)
        written += [out / "merged.yaml", out / "merged.pgm", out / "transforms.json"]
    return written


def _map_rgb(m: OccupancyMap) -> np.ndarray:
    """Grey map_server-like rendering: white free, black occupied, grey unknown."""
    img = np.full(m.shape, 0.8)
    img[m.free()] = 1.0
    img[m.occupied()] = 0.0
    return img


def _extent(m: OccupancyMap, pose_world_map: np.ndarray | None = None):
    ny, nx = m.shape
    x0, y0 = m.origin_xy
    return [x0, x0 + nx * m.resolution_m, y0, y0 + ny * m.resolution_m]


def _map_in_world(m: OccupancyMap, pose: np.ndarray, truth_shape, truth_origin, res) -> np.ndarray:
    """Resample a map into the truth raster's frame (nearest cell), as an RGB-able image."""
    ny, nx = truth_shape
    jx, jy = np.meshgrid(np.arange(nx), np.arange(ny))
    centres = (np.stack([jx.ravel(), jy.ravel()], axis=1) + 0.5) * res + np.asarray(truth_origin)
    pts = M.transform_points(M.inverse(pose), centres)
    ix = np.floor((pts[:, 0] - m.origin_xy[0]) / m.resolution_m).astype(np.int64)
    iy = np.floor((pts[:, 1] - m.origin_xy[1]) / m.resolution_m).astype(np.int64)
    inside = (ix >= 0) & (iy >= 0) & (ix < m.shape[1]) & (iy < m.shape[0])
    lo = np.zeros(len(centres), dtype=np.float32)
    lo[inside] = m.log_odds[iy[inside], ix[inside]]
    return _map_rgb(OccupancyMap(lo.reshape(ny, nx), res, truth_origin))


def summary_figure(path: Path, data, metrics: dict, *, resolution_m: float = 0.05) -> Path:
    """Ground truth, each robot's map with estimated and true path, merged map, error heat map."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy import ndimage
    from cslam.runner import truth_raster

    truth, origin = truth_raster(data.world_spec, resolution_m, pad_m=0.3)
    ext = [origin[0], origin[0] + truth.shape[1] * resolution_m, origin[1], origin[1] + truth.shape[0] * resolution_m]
    panels = 1 + len(data.agents) + 2
    cols = min(panels, 3)
    rows = int(np.ceil(panels / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(5 * cols, 4.6 * rows), squeeze=False)
    axes = axes.ravel()
    colours = plt.cm.tab10.colors

    ax = axes[0]
    ax.imshow(~truth, cmap="gray", origin="lower", extent=ext, vmin=0, vmax=1)
    for k, a in enumerate(data.agents):
        tp = data.truth_poses[a]
        if len(tp):
            ax.plot(tp[:, 0], tp[:, 1], color=colours[k % 10], lw=1, label=f"{a} true")
            ax.plot(*tp[0, :2], "o", color=colours[k % 10])
    ax.set_title(f"ground truth: {data.config.world}")
    ax.legend(fontsize=7, loc="upper right")

    for k, a in enumerate(data.agents, start=1):
        ax = axes[k]
        res = data.result.robots.get(a)
        name = a
        if res is None:
            ax.set_title(f"{name}: no result")
            continue
        start = data.start_pose_world[a]
        ax.imshow(_map_in_world(res.map, start, truth.shape, origin, resolution_m), cmap="gray",
                  origin="lower", extent=ext, vmin=0, vmax=1)
        est_w = M.compose(np.broadcast_to(start, res.poses.shape), res.poses)
        tp = data.truth_poses[a]
        ax.plot(tp[:, 0], tp[:, 1], color="tab:green", lw=1, label="true path")
        ax.plot(est_w[:, 0], est_w[:, 1], color="tab:red", lw=1, ls="--", label="SLAM path")
        r = metrics["robots"].get(a, {})
        ax.set_title(f"{name}: map err {r.get('map_err_mean_m', float('nan')):.3f} m, "
                     f"ATE {r.get('ate_rmse_m', float('nan')):.3f} m", fontsize=9)
        ax.legend(fontsize=7, loc="upper right")

    ax = axes[len(data.agents) + 1]
    heat_ax = axes[len(data.agents) + 2]
    if data.result.merges:
        mr = data.result.merges[-1].result
        ref = mr.transforms[0].name
        ref_start = data.start_pose_world[ref]
        ax.imshow(_map_in_world(mr.merged, ref_start, truth.shape, origin, resolution_m), cmap="gray",
                  origin="lower", extent=ext, vmin=0, vmax=1)
        mm = metrics["merged"]
        ax.set_title(f"merged ({mm.get('n_accepted', 0)} accepted), err {mm.get('map_err_mean_m', float('nan')):.3f} m",
                     fontsize=9)
        # Error heat map: each occupied cell of the merged map by its distance to the nearest true wall.
        field = ndimage.distance_transform_edt(~truth) * resolution_m
        pts = M.transform_points(ref_start, mr.merged.occupied_points())
        ix = np.clip(((pts[:, 0] - origin[0]) / resolution_m).astype(int), 0, truth.shape[1] - 1)
        iy = np.clip(((pts[:, 1] - origin[1]) / resolution_m).astype(int), 0, truth.shape[0] - 1)
        heat_ax.imshow(~truth, cmap="gray", origin="lower", extent=ext, vmin=0, vmax=1, alpha=0.35)
        sc = heat_ax.scatter(pts[:, 0], pts[:, 1], c=field[iy, ix], s=2, cmap="inferno_r", vmin=0, vmax=0.3)
        fig.colorbar(sc, ax=heat_ax, label="distance to true wall (m)")
        heat_ax.set_title("merged map error heat map", fontsize=9)
    else:
        ax.set_title("merged: no merge")
        heat_ax.set_title("error heat map: no merge")
    for a_ in axes:
        a_.set_xlabel("x (m)")
        a_.set_ylabel("y (m)")
        a_.set_aspect("equal")
    for a_ in axes[panels:]:
        a_.set_visible(False)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def mapping_gif(path: Path, data, *, resolution_m: float = 0.05) -> Path | None:
    """An animation of the mapping: each robot's map and the merged map at every exchange."""
    if not data.frames:
        return None
    import imageio.v2 as imageio

    from cslam.runner import truth_raster

    truth, origin = truth_raster(data.world_spec, resolution_m, pad_m=0.3)
    images = []
    for _t, maps, merged in data.frames:
        tiles = []
        for a in data.agents:
            if a in maps:
                tiles.append(_map_in_world(maps[a], data.start_pose_world[a], truth.shape, origin, resolution_m))
        if merged is not None:
            ref = data.agents[0]
            tiles.append(_map_in_world(merged, data.start_pose_world[ref], truth.shape, origin, resolution_m))
        row = np.concatenate([np.pad(t_, 2, constant_values=0.5) for t_ in tiles], axis=1)
        images.append((np.flipud(row) * 255).astype(np.uint8))
    imageio.mimsave(path, images, duration=0.5)
    return Path(path)
