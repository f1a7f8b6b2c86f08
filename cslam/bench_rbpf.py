"""RBPF performance figures for `cslam bench`, on synthetic rooms (no simulator needed).

A room is a set of wall segments; `cast_scan` ray-casts them in numpy, so the
same synthetic logs serve the tests (known truth) and the benchmarks (known load).
Figures: ms per processed scan for 30/100/300/600 particles with a 360-beam LDS
scan and a 180-beam SICK scan, memory of the maps, and how both grow with
particles and with map size.
"""

from __future__ import annotations

import resource
import time
from dataclasses import replace

import numpy as np

from cslam.config import SlamConfig, get_profile
from cslam.motion import compose, relative, wrap
from cslam.scan import ScanSpec


def room_segments(width_m: float = 8.0, height_m: float = 6.0, boxes: bool = True) -> np.ndarray:
    """Walls of a rectangular room with corner at (0, 0) and a few boxes inside, (S, 4) x0 y0 x1 y1."""
    w, h = width_m, height_m
    segs = [(0, 0, w, 0), (w, 0, w, h), (w, h, 0, h), (0, h, 0, 0)]
    if boxes:
        for cx, cy, sx, sy in ((0.3 * w, 0.5 * h, 0.6, 0.4), (0.7 * w, 0.35 * h, 0.4, 0.8), (0.55 * w, 0.8 * h, 0.5, 0.3)):
            x0, x1, y0, y1 = cx - sx / 2, cx + sx / 2, cy - sy / 2, cy + sy / 2
            segs += [(x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)]
    return np.asarray(segs, dtype=np.float64)


def corridor_segments(length_m: float = 12.0, width_m: float = 1.3) -> np.ndarray:
    """Wall segments (S, 4) of a closed corridor with 0.3 x 0.15 m pilasters on both sides (like a `loop` arm)."""
    segs = [(0, 0, length_m, 0), (0, width_m, length_m, width_m), (0, 0, 0, width_m), (length_m, 0, length_m, width_m)]
    for x, side in ((2.2, 0), (6.8, 0), (4.5, 1), (9.0, 1)):
        y0 = 0.0 if side == 0 else width_m - 0.15
        segs += [(x - 0.15, y0, x + 0.15, y0), (x + 0.15, y0, x + 0.15, y0 + 0.15),
                 (x - 0.15, y0 + 0.15, x + 0.15, y0 + 0.15), (x - 0.15, y0, x - 0.15, y0 + 0.15)]
    return np.array(segs, dtype=np.float64)


def turn_points(points: np.ndarray, angle_rad: float) -> np.ndarray:
    """(N, 2) points turned by angle_rad about the origin."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    return points @ np.array([[c, s], [-s, c]])


def turn_segments(segments: np.ndarray, angle_rad: float) -> np.ndarray:
    """(S, 4) segments turned by angle_rad about the origin."""
    return np.concatenate([turn_points(segments[:, :2], angle_rad), turn_points(segments[:, 2:], angle_rad)], axis=1)


def cast_scan(segments: np.ndarray, laser_pose: np.ndarray, angles_rad: np.ndarray, max_range_m: float) -> np.ndarray:
    """Exact ranges from `laser_pose` along each beam to the nearest segment; inf when none within range."""
    ang = laser_pose[2] + np.asarray(angles_rad)
    d = np.stack([np.cos(ang), np.sin(ang)], axis=1)  # (B, 2)
    p = np.asarray(laser_pose[:2])
    a = segments[:, :2]
    e = segments[:, 2:] - a  # (S, 2)
    ap = a - p  # (S, 2)
    # Solve p + t d = a + u e for t, u per (beam, segment).
    den = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ap[None, :, 0] * e[None, :, 1] - ap[None, :, 1] * e[None, :, 0]) / den
        u = (ap[None, :, 0] * d[:, None, 1] - ap[None, :, 1] * d[:, None, 0]) / den
    ok = (np.abs(den) > 1e-12) & (t > 1e-9) & (u >= 0.0) & (u <= 1.0)
    t = np.where(ok, t, np.inf).min(axis=1)
    return np.where(t < max_range_m, t, np.inf)


def square_route(width_m: float, height_m: float, margin_m: float = 1.0) -> np.ndarray:
    """Corner waypoints of a loop inside the room, back to the start, (K, 2)."""
    m = margin_m
    return np.array([[m, m], [width_m - m, m], [width_m - m, height_m - m], [m, height_m - m], [m, m]], dtype=np.float64)


def synthetic_log(spec: ScanSpec, segments: np.ndarray, route: np.ndarray, rng: np.random.Generator, *,
                  step_m: float = 0.05, turn_step_rad: float = 0.1, range_std_m: float = 0.0,
                  odom_scale_err: float = 0.0, odom_yaw_drift_rad_per_m: float = 0.0, laps: int = 1,
                  dt_s: float = 0.2):
    """A robot following `route` (drive straight, turn on the spot at corners).

    Args:
        spec: the scanner (its angles, range limits and laser offset).
        segments: walls, from `room_segments`.
        route: waypoints (K, 2); the robot starts at the first, facing the second.
        rng: noise generator.
        step_m, turn_step_rad: motion between readings.
        range_std_m: Gaussian range noise.
        odom_scale_err: odometry reports (1 + this) times the true travel.
        odom_yaw_drift_rad_per_m: systematic heading error per metre of travel.
        laps: times round the route.
        dt_s: time between readings.
    Returns:
        (t (N,), true poses (N, 3), odometry poses (N, 3), ranges (N, B)).
    """
    pts = np.vstack([route[:-1]] * laps + [route[-1:]])
    heading = np.arctan2(pts[1, 1] - pts[0, 1], pts[1, 0] - pts[0, 0])
    poses = [np.array([pts[0, 0], pts[0, 1], heading])]
    for k in range(1, len(pts)):
        target = np.arctan2(pts[k, 1] - poses[-1][1], pts[k, 0] - poses[-1][0])
        while abs(wrap(target - poses[-1][2])) > 1e-9:
            dth = float(np.clip(wrap(target - poses[-1][2]), -turn_step_rad, turn_step_rad))
            poses.append(poses[-1] + np.array([0.0, 0.0, dth]))
        dist = float(np.hypot(*(pts[k] - poses[-1][:2])))
        n = max(1, int(np.ceil(dist / step_m)))
        for i in range(n):
            p = poses[-1].copy()
            p[:2] += (pts[k] - p[:2]) / (n - i)
            poses.append(p)
    true = np.array(poses)
    true[:, 2] = wrap(true[:, 2])
    odom = [true[0].copy()]
    for k in range(1, len(true)):
        d = relative(true[k - 1], true[k])
        lin = float(np.hypot(d[0], d[1]))
        d_noisy = d * np.array([1 + odom_scale_err, 1 + odom_scale_err, 1.0])
        d_noisy[2] += odom_yaw_drift_rad_per_m * lin + rng.normal(0, 0.002) * (lin + abs(d[2]))
        d_noisy[:2] += rng.normal(0, 0.005, 2) * lin
        odom.append(compose(odom[-1], d_noisy))
    odom = np.array(odom)
    off = np.asarray(spec.laser_offset)
    ranges = np.empty((len(true), spec.n_beams))
    for k, p in enumerate(true):
        r = cast_scan(segments, compose(p, off), spec.angles_rad, spec.max_range_m)
        if range_std_m > 0:
            r = r + rng.normal(0, range_std_m, r.shape)
        ranges[k] = np.where(np.isfinite(r) & (r > spec.min_range_m), r, 0.0)
    return np.arange(len(true)) * dt_s, true, odom, ranges


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def time_per_scan(spec: ScanSpec, config: SlamConfig, particles: int, *, room_m=(8.0, 6.0),
                  n_processed: int = 20, seed: int = 0, step_m: float = 0.1,
                  threads: int | None = None, make_matcher=None) -> dict[str, float]:
    """Mean ms per processed scan and map memory for one particle count.

    Every reading is processed (update thresholds 0), after 3 warm-up scans; the
    robot moves `step_m` between readings along a loop round the room.

    Args:
        threads: numba threads for the matcher's loop over particles (at most
            NUMBA_NUM_THREADS); None keeps the current setting.
        make_matcher: optional callable(MatcherConfig) -> matcher used instead of the
            filter's own (to time another matcher in the same run).
    Returns:
        Figures, and digests of the final particle poses and accumulated weights
        (`poses_sha1`, `weights_sha1`; equal digests: the same run, bit for bit).
    Raises:
        ValueError: threads outside 1..NUMBA_NUM_THREADS.
    """
    import numba

    if threads is not None and not 1 <= threads <= numba.config.NUMBA_NUM_THREADS:
        raise ValueError(f"time_per_scan: threads must be in 1..{numba.config.NUMBA_NUM_THREADS} "
                         f"(NUMBA_NUM_THREADS), got {threads}")
    before = numba.get_num_threads()
    if threads is not None:
        numba.set_num_threads(threads)
    try:
        return _time_per_scan(spec, config, particles, room_m, n_processed, seed, step_m, make_matcher)
    finally:
        numba.set_num_threads(before)


def _time_per_scan(spec, config, particles, room_m, n_processed, seed, step_m, make_matcher) -> dict:
    import hashlib

    import numba

    from cslam.rbpf import Rbpf

    cfg = replace(config, filter=replace(config.filter, particles=particles, linear_update=0.0,
                                         angular_update=0.0, temporal_update=-1.0)).validate()
    rng = np.random.default_rng(seed)
    segs = room_segments(*room_m)
    t, _, odom, ranges = synthetic_log(spec, segs, square_route(*room_m), rng, step_m=step_m, range_std_m=0.01)
    n = min(len(t), n_processed + 3)
    f = Rbpf(spec, cfg, np.random.default_rng(seed), initial_pose=odom[0])
    if make_matcher is not None:
        f.matcher = make_matcher(cfg.matcher)
        if hasattr(getattr(f, "recovery", None), "matcher"):  # the recovery search climbs with it too
            f.recovery.matcher = f.matcher
    for k in range(3):
        f.update(odom[k], ranges[k], t[k])
    t0 = time.perf_counter()
    c0 = time.process_time()
    for k in range(3, n):
        f.update(odom[k], ranges[k], t[k])
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    return {
        "particles": particles,
        "threads": numba.get_num_threads(),
        "beams": spec.n_beams,
        "ms_per_processed_scan": 1e3 * wall / (n - 3),
        "cpu_ms_per_processed_scan": 1e3 * cpu / (n - 3),
        "processed_scans": n - 3,
        "map_mb": f.memory_bytes() / 1e6,
        "unique_tiles": f.grids.unique_tiles(),
        "peak_rss_mb": _peak_rss_mb(),
        "poses_sha1": hashlib.sha1(f.poses.tobytes()).hexdigest(),
        "weights_sha1": hashlib.sha1(f.weight_sums.tobytes()).hexdigest(),
    }


def bench_rbpf(particle_counts=(30, 100, 300, 600), *, n_processed: int = 20, seed: int = 0,
               with_memory_lap: bool = True) -> dict:
    """The figures `cslam bench` reports for the RBPF.

    Returns:
        {"lds360": [...], "sick180": [...], "lds360_climb_lskip4": [...], "map_size": [...],
        "two_threads": [...], "memory_600_particles_20m": {...}},
        one dict per run (ms per processed scan wall and CPU, map MB, peak RSS MB),
        all on one numba thread except "two_threads": per scan type and particle
        count, the same run on 1 and then 2 threads, with whether their poses and
        weights are identical (empty when NUMBA_NUM_THREADS is 1).
    """
    import numba

    lds = ScanSpec.lds01()
    sick = ScanSpec.uniform(180, -np.pi / 2, np.pi / 180, 0.0, 50.0)
    out = {"lds360": [], "sick180": [], "map_size": []}
    scans = (("lds360", lds, get_profile("turtlebot3"), (8.0, 6.0)), ("sick180", sick, get_profile("sick"), (20.0, 15.0)))
    for n in particle_counts:
        for name, spec, cfg, room in scans:
            out[name].append(time_per_scan(spec, cfg, n, room_m=room, n_processed=n_processed, seed=seed, threads=1))
    # Real time at 600 particles needs the coarse climb (matcher.climb_lskip, opt-in).
    tb3 = get_profile("turtlebot3")
    coarse = replace(tb3, matcher=replace(tb3.matcher, climb_lskip=4))
    out["lds360_climb_lskip4"] = [time_per_scan(lds, coarse, n, n_processed=n_processed, seed=seed, threads=1)
                                  for n in particle_counts]
    out["two_threads"] = []
    if numba.config.NUMBA_NUM_THREADS >= 2:
        for n in particle_counts:
            for name, spec, cfg, room in scans:
                one, two = (time_per_scan(spec, cfg, n, room_m=room, n_processed=n_processed, seed=seed, threads=k)
                            for k in (1, 2))
                same = one["poses_sha1"] == two["poses_sha1"] and one["weights_sha1"] == two["weights_sha1"]
                out["two_threads"].append({"scan": name, "particles": n, "ms_1_thread": one["ms_per_processed_scan"],
                                           "ms_2_threads": two["ms_per_processed_scan"], "identical": same})
    for side in (6.0, 12.0, 20.0):
        r = time_per_scan(lds, get_profile("turtlebot3"), 100, room_m=(side, side), n_processed=n_processed, seed=seed,
                          threads=1)
        r["room_side_m"] = side
        out["map_size"].append(r)
    if with_memory_lap:
        out["memory_600_particles_20m"] = memory_lap(seed=seed)
    return out


def memory_lap(particles: int = 600, side_m: float = 20.0, *, seed: int = 0) -> dict[str, float]:
    """Map memory after a whole lap of a side_m x side_m room, a scan processed every 0.5 m."""
    r = time_per_scan(ScanSpec.lds01(), get_profile("turtlebot3"), particles, room_m=(side_m, side_m),
                      n_processed=100_000, seed=seed, step_m=0.5)
    r["room_side_m"] = side_m
    return r
