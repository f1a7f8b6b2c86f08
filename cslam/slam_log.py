"""Run the RBPF over a recorded log and write map, trajectory, picture and metrics.

The trajectory has one pose per laser reading of the input, with the input's
timestamps: a processed reading gets the best particle's pose at that scan (from
its ancestry, so poses that resampling later corrected are the corrected ones);
any other reading gets the pose of the processed scan nearest to it in time
composed with the odometry between the two (`cslam.trajectory.poses_at_readings`).
"""

from __future__ import annotations

import resource
import sys
import time
from pathlib import Path

import numpy as np

from cslam.config import SlamConfig
from cslam.rbpf import Rbpf
from cslam.trajectory import poses_at_readings


def run_filter(readings, spec, config: SlamConfig, *, seed: int = 0, progress: bool = True,
               initial_pose=(0.0, 0.0, 0.0), checkpoints=None, resume: bool = False) -> dict:
    """Feed every reading to a new Rbpf (or one restored from a checkpoint).

    Args:
        readings: sequence with `.t`, `.ranges_m`, `.odom_pose`.
        spec: the log's ScanSpec.
        config: filter parameters.
        seed: seed of the filter's generator.
        progress: tqdm bar on stderr.
        initial_pose: the filter's start pose in its map frame (a heading other
            than 0 turns the map's grid against the building).
        checkpoints: a `cslam.checkpoint.Checkpoints`: the state is saved as it
            goes (after a processed scan, every `every_s` seconds).
        resume: start from the checkpoint if there is one (same result as a run
            that never stopped).
    Returns:
        dict with the filter (`rbpf`), `t` (N,), `poses` (N, 3), timing figures
        (over all sessions of a resumed run) and `resumed_at_reading` (or None).
    Raises:
        InputError: a checkpoint that does not match this run (see `cslam.checkpoint`).
    """
    from cslam.progress import progress_bar

    if len(readings) == 0:
        raise ValueError("slam-log: the log holds no laser readings")
    restored = checkpoints.load(spec, config) if (resume and checkpoints is not None) else None
    if resume and restored is None:
        print(f"slam-log: no checkpoint at {checkpoints.path}: starting from the first reading", file=sys.stderr)
    if restored is None:
        f, start, wall0, cpu0 = Rbpf(spec, config, np.random.default_rng(seed), initial_pose=initial_pose), 0, 0.0, 0.0
    else:
        f, done = restored
        start, wall0, cpu0 = int(done["readings_done"]), float(done["wall_s"]), float(done["cpu_s"])
        print(f"slam-log: resuming from {checkpoints.path} at reading {start} of {len(readings)}", file=sys.stderr)
    t0 = time.perf_counter()
    c0 = time.process_time()
    todo = range(start, len(readings))
    for i in progress_bar(todo, total=len(readings), initial=start, desc="slam", unit="scan", enabled=progress,
                          mininterval_s=1.0):
        r = readings[i]
        processed = f.update(r.odom_pose, r.ranges_m, r.t)
        if processed and checkpoints is not None and checkpoints.due():
            checkpoints.save(f, {"readings_done": i + 1, "wall_s": wall0 + time.perf_counter() - t0,
                                 "cpu_s": cpu0 + time.process_time() - c0})
    wall = wall0 + time.perf_counter() - t0
    cpu = cpu0 + time.process_time() - c0
    t, poses = filter_trajectory(f)
    return {
        "rbpf": f,
        "t": t,
        "poses": poses,
        "wall_s": wall,
        "cpu_s": cpu,
        "resumed_at_reading": None if restored is None else start,
    }


def filter_trajectory(f: Rbpf) -> tuple[np.ndarray, np.ndarray]:
    """(t, poses) of every reading fed so far, from the best particle (see module docstring)."""
    idx, _, poses_k = f.trajectory_of(f.best_particle)
    # the odometry the filter used (lag-corrected), so unprocessed readings
    # extrapolate along the same odometry as the processed ones
    odom = f.scan_odometry()
    t = f.reading_times()
    return t, poses_at_readings(odom, idx, poses_k, t)


def recovery_counts(f: Rbpf) -> dict[str, int]:
    """The recovery search's counts for metrics.json (see `cslam.recovery`).

    Returns:
        `recovery_triggers` (scans whose best match was poor, searched),
        `recovery_taken` (of those, scans where the search was taken),
        `recovery_particles_replaced` (particle matches replaced in them).
    """
    r = f.recovery
    return {"recovery_triggers": int(r.n_triggers), "recovery_taken": int(r.n_recovered),
            "recovery_particles_replaced": int(r.n_improved)}


def peak_rss_mb() -> float:
    """Peak resident memory of this process in MB (Linux reports kB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def save_png(path: Path, occ_map, poses: np.ndarray) -> None:
    """The map (unknown grey, free white, occupied black) with the path in red."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tri = occ_map.trinary()
    img = np.full(tri.shape, 0.8)
    img[tri == 0] = 1.0
    img[tri == 100] = 0.0
    ny, nx = tri.shape
    ox, oy = occ_map.origin_xy
    res = occ_map.resolution_m
    fig, ax = plt.subplots(figsize=(8, 8 * ny / max(nx, 1) + 0.5), dpi=120)
    ax.imshow(img, cmap="gray", vmin=0, vmax=1, origin="lower", extent=(ox, ox + nx * res, oy, oy + ny * res))
    ax.plot(poses[:, 0], poses[:, 1], "r-", lw=0.6)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
