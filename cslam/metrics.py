"""Quality figures measured the same way everywhere (DESIGN.md section 6).

Map error is Chamfer-style: from each occupied cell of the estimated map (put in
the world frame with a known transform, e.g. the robot's true start pose) to the
nearest true wall cell (accuracy), and from each true wall cell to the nearest
estimated occupied cell (completeness), both via Euclidean distance transforms.
`surface_error` measures the occupied cells against the exact obstacle faces
instead: the raster rewards a range bias that reads long, the faces do not.
Completeness is over the walls the robot could have seen (cells of the truth
raster within the estimated map's known area) and, separately, over all walls.

Trajectory error follows evo's conventions in SE(2): ATE is the RMSE of the
translation part of `T_est^-1 * T_true` after the given alignment (here the
known start pose, not a best fit, so a map frame error counts); RPE compares
relative motions over a fixed step. evo itself is not used: it is an SE(3)
toolkit that pulls pandas/seaborn/argcomplete for what is a few lines of numpy
here, and its TUM reader needs no help from us; trajectories we write are TUM
files that evo reads directly, so users can cross-check with `evo_ape`.

A loop is closed when the robot, back near its start, has a pose error of at
most 0.10 m and 3 degrees, and at least 95 % of its map's occupied cells lie
within 0.10 m of a true wall (no doubled walls).
"""

from __future__ import annotations

from typing import Callable, Mapping, Sequence

import numpy as np
from scipy import ndimage

from cslam.maps import OccupancyMap


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to [-pi, pi)."""
    w = (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi
    # Rounding can give +pi for inputs just below -pi; keep the interval half-open.
    return np.where(w >= np.pi, w - 2.0 * np.pi, w)


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """SE(2) composition a * b for poses [..., 3]."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def inverse(a: np.ndarray) -> np.ndarray:
    """SE(2) inverse for poses [..., 3]."""
    a = np.asarray(a, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = -(c * a[..., 0] + s * a[..., 1])
    y = -(-s * a[..., 0] + c * a[..., 1])
    return np.stack([x, y, wrap_angle(-a[..., 2])], axis=-1)


def transform_points(pose: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Apply SE(2) `pose` to points [K, 2]."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    rot = np.array([[c, -s], [s, c]])
    return np.asarray(pts, dtype=np.float64) @ rot.T + np.asarray(pose[:2])


def _distance_field(occ: np.ndarray, resolution_m: float) -> np.ndarray:
    """Distance (m) from each cell centre to the nearest True cell centre."""
    if not occ.any():
        return np.full(occ.shape, np.inf)
    return ndimage.distance_transform_edt(~occ) * resolution_m


def grid_lookup(field: np.ndarray, origin_xy, res: float, pts: np.ndarray, outside: float) -> np.ndarray:
    """Values of a grid `field` (origin `origin_xy`, cell size `res`) at world points
    `pts` [K, 2], as float64; `outside` for points off the grid."""
    ix = np.floor((pts[:, 0] - origin_xy[0]) / res).astype(np.int64)
    iy = np.floor((pts[:, 1] - origin_xy[1]) / res).astype(np.int64)
    inside = (ix >= 0) & (iy >= 0) & (ix < field.shape[1]) & (iy < field.shape[0])
    out = np.full(len(pts), outside, dtype=np.float64)
    out[inside] = field[iy[inside], ix[inside]]
    return out


def _stats(d: np.ndarray, prefix: str) -> dict[str, float]:
    d = d[np.isfinite(d)]
    if d.size == 0:
        return {f"{prefix}_mean_m": float("nan"), f"{prefix}_p95_m": float("nan")}
    return {f"{prefix}_mean_m": float(d.mean()), f"{prefix}_p95_m": float(np.percentile(d, 95))}


def map_error(
    est: OccupancyMap,
    pose_world_map: np.ndarray,
    truth_occ: np.ndarray,
    truth_origin_xy: tuple[float, float],
    truth_resolution_m: float,
    *,
    near_m: float = 0.10,
) -> dict[str, float]:
    """Chamfer-style map error of `est` against a ground-truth wall raster.

    Args:
        est: the estimated map, in its own frame.
        pose_world_map: SE(2) pose of the map frame in the world (e.g. the true start pose).
        truth_occ: bool [ny, nx] ground-truth walls, row = y from the lower-left.
        truth_origin_xy: world position of the lower-left corner of truth cell [0, 0].
        truth_resolution_m: truth cell size.
        near_m: distance within which an occupied cell counts as "on a wall".

    Returns:
        map_err_mean_m / map_err_p95_m (accuracy: estimated occupied -> true walls),
        map_completeness_mean_m / _p95_m (seen true walls -> estimated occupied),
        map_completeness_all_mean_m (over all true walls), map_frac_near_wall
        (share of occupied cells within `near_m` of a wall), map_wall_coverage
        (share of seen true walls within `near_m` of an occupied cell),
        iou_occupied, iou_free, ssim, n_occupied_cells.
    """
    pose = np.asarray(pose_world_map, dtype=np.float64)
    truth_field = _distance_field(truth_occ, truth_resolution_m)
    occ_pts_map = est.occupied_points()
    out: dict[str, float] = {"n_occupied_cells": int(len(occ_pts_map))}
    if len(occ_pts_map):
        pts_world = transform_points(pose, occ_pts_map)
        d_acc = grid_lookup(truth_field, truth_origin_xy, truth_resolution_m, pts_world, np.inf)
        # Cells outside the truth raster are far from every wall by construction.
        finite_max = float(np.nanmax(truth_field[np.isfinite(truth_field)])) if np.isfinite(truth_field).any() else np.inf
        d_acc = np.where(np.isfinite(d_acc), d_acc, finite_max)
        out.update(_stats(d_acc, "map_err"))
        out["map_frac_near_wall"] = float(np.mean(d_acc <= near_m + 1e-9))
    else:
        out.update(_stats(np.array([]), "map_err"))
        out["map_frac_near_wall"] = float("nan")

    # Completeness: true wall cells -> nearest estimated occupied cell.
    iy, ix = np.nonzero(truth_occ)
    wall_world = (np.stack([ix, iy], axis=1) + 0.5) * truth_resolution_m + np.asarray(truth_origin_xy)
    wall_map = transform_points(inverse(pose), wall_world)
    est_field = _distance_field(est.occupied(), est.resolution_m)
    d_comp = grid_lookup(est_field, est.origin_xy, est.resolution_m, wall_map, np.inf)
    # "Seen" walls: those inside the estimated map's known area (dilated by one cell,
    # since walls are often just beyond the last free cell).
    known = ndimage.binary_dilation(est.known(), iterations=2)
    seen = grid_lookup(known.astype(np.float64), est.origin_xy, est.resolution_m, wall_map, 0.0) > 0.5
    if np.isfinite(d_comp).any():
        out.update(_stats(d_comp[seen], "map_completeness"))
        all_stats = _stats(d_comp, "map_completeness_all")
        out["map_completeness_all_mean_m"] = all_stats["map_completeness_all_mean_m"]
        out["map_wall_coverage"] = float(np.mean(d_comp[seen] <= near_m + 1e-9)) if seen.any() else float("nan")
    else:
        out.update(_stats(np.array([]), "map_completeness"))
        out["map_completeness_all_mean_m"] = float("nan")
        out["map_wall_coverage"] = 0.0
    out.update(_overlap_scores(est, pose, truth_occ, truth_origin_xy, truth_resolution_m))
    return out


def surface_error(
    est: OccupancyMap,
    pose_world_map: np.ndarray,
    distance_m: Callable[[np.ndarray], np.ndarray],
    *,
    near_m: float = 0.10,
) -> dict[str, float]:
    """Map error of `est` against the exact obstacle surfaces, not a raster.

    `map_error` measures each occupied cell against the wall raster, where every
    cell a wall covers is a wall: a return read a little long lands in a wall
    cell (error 0), an exact return on a face lying on a cell border half the
    time in the free cell before it (one cell): the raster rewards a range bias
    that reads long (EXPERIMENTS.md, "Why the ANN does not show"). Here each
    occupied cell centre is measured to the nearest face of the true geometry.

    Args:
        est: the estimated map, in its own frame.
        pose_world_map: SE(2) pose of the map frame in the world.
        distance_m: world points [N, 2] -> signed distance (m) to the nearest
            obstacle surface, negative inside one (e.g. `sim.raster.distance_to_obstacles`).
        near_m: cells farther than this from every face are left out of the offset.

    Returns:
        map_surf_err_mean_m / map_surf_err_p95_m (|distance| of occupied cells to
        the nearest face), map_wall_offset_m (mean depth behind the face of the
        cells within `near_m`; positive: walls drawn too far, ranges read long)
        and map_surf_frac_near (share of occupied cells within `near_m` of a face).
    """
    pts = est.occupied_points()
    nan = float("nan")
    none = {"map_surf_err_mean_m": nan, "map_surf_err_p95_m": nan, "map_wall_offset_m": nan, "map_surf_frac_near": nan}
    if not len(pts):
        return none
    d = np.asarray(distance_m(transform_points(np.asarray(pose_world_map, dtype=np.float64), pts)), dtype=np.float64)
    a = np.abs(d[np.isfinite(d)])
    if not a.size:
        return none
    near = np.isfinite(d) & (np.abs(d) <= near_m)
    return {
        "map_surf_err_mean_m": float(a.mean()),
        "map_surf_err_p95_m": float(np.percentile(a, 95)),
        "map_wall_offset_m": float(-d[near].mean()) if near.any() else nan,
        "map_surf_frac_near": float(near.mean()),
    }


def _overlap_scores(est, pose, truth_occ, truth_origin_xy, truth_res) -> dict[str, float]:
    """IoU of occupied and free cells and SSIM, in the truth raster's frame.

    The estimated map is resampled (nearest cell) at every truth cell centre
    inside its known area; truth "free" is every non-wall cell there.
    """
    from skimage.metrics import structural_similarity

    ny, nx = truth_occ.shape
    jx, jy = np.meshgrid(np.arange(nx), np.arange(ny))
    centres = (np.stack([jx.ravel(), jy.ravel()], axis=1) + 0.5) * truth_res + np.asarray(truth_origin_xy)
    in_map = transform_points(inverse(pose), centres)
    lo = est.log_odds
    ix = np.floor((in_map[:, 0] - est.origin_xy[0]) / est.resolution_m).astype(np.int64)
    iy = np.floor((in_map[:, 1] - est.origin_xy[1]) / est.resolution_m).astype(np.int64)
    inside = (ix >= 0) & (iy >= 0) & (ix < lo.shape[1]) & (iy < lo.shape[0])
    vals = np.zeros(len(centres), dtype=np.float32)
    vals[inside] = lo[iy[inside], ix[inside]]
    vals = vals.reshape(ny, nx)
    known = vals != 0
    prob = 1.0 / (1.0 + np.exp(-vals.astype(np.float64)))
    est_occ = known & (prob > 0.65)
    est_free = known & (prob < 0.196)
    truth_free = ~truth_occ

    def iou(a: np.ndarray, b: np.ndarray) -> float:
        union = np.count_nonzero(a | b)
        return float(np.count_nonzero(a & b) / union) if union else float("nan")

    region = ndimage.binary_dilation(known, iterations=2)
    # Trinary renderings (1 occupied, 0 free, 0.5 unknown / not in the region), as
    # map_server would show them, so SSIM compares structure and not log-odds scale.
    est_img = np.full(vals.shape, 0.5)
    est_img[est_free] = 0.0
    est_img[est_occ] = 1.0
    truth_img = np.where(truth_occ, 1.0, 0.0)
    truth_img = np.where(region, truth_img, 0.5)
    try:
        ssim = float(structural_similarity(est_img, truth_img, data_range=1.0))
    except ValueError:  # map smaller than the SSIM window
        ssim = float("nan")
    return {
        "iou_occupied": iou(est_occ, truth_occ & region),
        "iou_free": iou(est_free, truth_free & region),
        "ssim": ssim,
    }


def ate_rmse(poses_est: np.ndarray, poses_true: np.ndarray, pose_world_map: np.ndarray | None = None) -> dict[str, float]:
    """Absolute trajectory error (translation RMSE, rotation RMSE) in SE(2).

    Args:
        poses_est: [N, 3] estimated poses in the map frame.
        poses_true: [N, 3] true poses in the world, same timestamps.
        pose_world_map: map frame in the world; default: the first true pose
            composed with the inverse of the first estimate (start-pose alignment).
    """
    est = np.asarray(poses_est, dtype=np.float64)
    tru = np.asarray(poses_true, dtype=np.float64)
    if est.shape != tru.shape or est.ndim != 2 or est.shape[1] != 3:
        raise ValueError(f"ate_rmse: shapes {est.shape} and {tru.shape} differ or are not [N, 3]")
    if len(est) == 0:
        return {"ate_rmse_m": float("nan"), "ate_rot_rmse_deg": float("nan")}
    if pose_world_map is None:
        pose_world_map = compose(tru[0], inverse(est[0]))
    est_w = compose(np.broadcast_to(pose_world_map, est.shape), est)
    err = compose(inverse(est_w), tru)
    return {
        "ate_rmse_m": float(np.sqrt(np.mean(np.sum(err[:, :2] ** 2, axis=1)))),
        "ate_rot_rmse_deg": float(np.rad2deg(np.sqrt(np.mean(err[:, 2] ** 2)))),
    }


def trajectory_scale(xy_est: np.ndarray, xy_true: np.ndarray) -> float:
    """Size of the estimated path against the true one: the scale s of the
    similarity (Umeyama's least squares, rotation and translation free) that
    best takes the true positions onto the estimated ones.

    A range scale error shows here rather than in a map's mean error: a laser
    that reads long draws the map, and the path through it, too large (s > 1;
    a unit reading 4.8 % long gave 1.03 in the `loop` world, EXPERIMENTS.md),
    while each wall stays near its neighbours.

    Args:
        xy_est: [N, 2] estimated positions (any frame).
        xy_true: [N, 2] true positions at the same timestamps (any frame).

    Returns:
        s (> 1: the estimate is too large); NaN for fewer than 3 positions or a
        true path that does not move.

    Raises:
        ValueError: shapes that differ or are not [N, 2].
    """
    est = np.asarray(xy_est, dtype=np.float64)
    tru = np.asarray(xy_true, dtype=np.float64)
    if est.shape != tru.shape or est.ndim != 2 or est.shape[1] != 2:
        raise ValueError(f"trajectory_scale: shapes {est.shape} and {tru.shape} differ or are not [N, 2]")
    if len(est) < 3:
        return float("nan")
    e = est - est.mean(axis=0)
    t = tru - tru.mean(axis=0)
    var_true = float(np.mean(np.sum(t * t, axis=1)))
    if not var_true > 1e-12:
        return float("nan")
    u, sv, vt = np.linalg.svd(e.T @ t / len(t))
    # a reflection is not a motion: flip the weakest axis instead (Umeyama 1991)
    d = np.array([1.0, np.sign(np.linalg.det(u @ vt)) or 1.0])
    return float(np.sum(sv * d) / var_true)


def rpe(poses_est: np.ndarray, poses_true: np.ndarray, delta: int = 1) -> dict[str, float]:
    """Relative pose error over `delta` poses (evo's RPE, SE(2)): RMSE of translation and rotation."""
    est = np.asarray(poses_est, dtype=np.float64)
    tru = np.asarray(poses_true, dtype=np.float64)
    if len(est) <= delta:
        return {"rpe_trans_rmse_m": float("nan"), "rpe_rot_rmse_deg": float("nan")}
    d_est = compose(inverse(est[:-delta]), est[delta:])
    d_tru = compose(inverse(tru[:-delta]), tru[delta:])
    err = compose(inverse(d_est), d_tru)
    return {
        "rpe_trans_rmse_m": float(np.sqrt(np.mean(np.sum(err[:, :2] ** 2, axis=1)))),
        "rpe_rot_rmse_deg": float(np.rad2deg(np.sqrt(np.mean(err[:, 2] ** 2)))),
    }


def loop_closed(
    final_pose_err_m: float,
    final_yaw_err_deg: float,
    frac_occupied_near_wall: float,
    *,
    max_pose_err_m: float = 0.10,
    max_yaw_err_deg: float = 3.0,
    min_frac_near_wall: float = 0.95,
) -> bool:
    """DESIGN.md's rule: back near the start, pose error <= 0.10 m and 3 deg, >= 95 % of cells on walls."""
    return bool(
        np.isfinite(final_pose_err_m)
        and final_pose_err_m <= max_pose_err_m
        and abs(final_yaw_err_deg) <= max_yaw_err_deg
        and np.isfinite(frac_occupied_near_wall)
        and frac_occupied_near_wall >= min_frac_near_wall
    )


def transform_error(est: np.ndarray, true: np.ndarray) -> dict[str, float]:
    """Error of an estimated SE(2) transform against the true one."""
    err = compose(inverse(np.asarray(est, dtype=np.float64)), np.asarray(true, dtype=np.float64))
    return {
        "trans_err_m": float(np.hypot(err[0], err[1])),
        "rot_err_deg": float(abs(np.rad2deg(wrap_angle(err[2])))),
    }


# A merge is false when an accepted transform is this far from the truth: the
# merge benchmark's rule (`cslam.merge.benchmark`, which measures the
# translation at map B's centroid; here it is at the robot's start, the origin
# of its map's frame).
FALSE_MERGE_ROT_DEG = 5.0
FALSE_MERGE_TRANS_M = 0.25


def placement_error(place: Sequence[float], name: str, reference: str,
                    start_pose_world: Mapping[str, np.ndarray]) -> dict[str, float]:
    """`transform_error` of robot `name`'s map placed at `place` (dx, dy, dyaw) in
    robot `reference`'s map frame, against their true start poses."""
    true_rel = compose(inverse(np.asarray(start_pose_world[reference], dtype=np.float64)),
                       np.asarray(start_pose_world[name], dtype=np.float64))
    return transform_error(np.asarray(place, dtype=np.float64), true_rel)


def is_false_placement(err: Mapping[str, float]) -> bool:
    """Whether a `placement_error` makes an accepted merge false (more than
    `FALSE_MERGE_ROT_DEG` or `FALSE_MERGE_TRANS_M` off)."""
    return bool(err["trans_err_m"] > FALSE_MERGE_TRANS_M or err["rot_err_deg"] > FALSE_MERGE_ROT_DEG)


def merge_errors(places: Sequence[tuple[str, float, float, float, bool]],
                 start_pose_world: Mapping[str, np.ndarray]) -> dict[str, float | int | None]:
    """One map exchange's merge against the robots' true start poses.

    Args:
        places: per robot (name, dx, dy, dyaw, accepted), its map's place in the
            merged frame; the first is the reference robot.
        start_pose_world: {name: true start pose (x, y, yaw) in the world}.

    Returns:
        {"n_accepted", "n_false"} over the robots but the reference, with
        "max_trans_err_m" and "max_rot_err_deg" over the accepted ones (None when
        none: null in JSON); a robot is false when its error exceeds `FALSE_MERGE_ROT_DEG` or
        `FALSE_MERGE_TRANS_M`.

    Raises:
        KeyError: a robot without a start pose.
    """
    errs = [placement_error((dx, dy, dyaw), name, places[0][0], start_pose_world)
            for name, dx, dy, dyaw, accepted in places[1:] if accepted]
    return {
        "n_accepted": len(errs),
        "n_false": sum(1 for e in errs if is_false_placement(e)),
        "max_trans_err_m": max(e["trans_err_m"] for e in errs) if errs else None,
        "max_rot_err_deg": max(e["rot_err_deg"] for e in errs) if errs else None,
    }
