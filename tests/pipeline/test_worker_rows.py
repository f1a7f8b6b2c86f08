"""The SLAM worker's result comes from the filter's own per-reading rows."""

from dataclasses import replace

import numpy as np

from cslam.bench_rbpf import room_segments, square_route, synthetic_log
from cslam.config import get_profile
from cslam.rbpf import Rbpf
from cslam.scan import ScanSpec
from cslam.trajectory import poses_at_readings
from cslam.worker import LocalSlamWorker, ProcessSlamWorker


def _lds_room(particles: int):
    """(spec, turtlebot3 config with `particles`, synthetic room log (t, true, odom, ranges))."""
    spec = ScanSpec.lds01()
    cfg = get_profile("turtlebot3")
    cfg = replace(cfg, filter=replace(cfg.filter, particles=particles)).validate()
    log = synthetic_log(spec, room_segments(6.0, 4.0), square_route(6.0, 4.0), np.random.default_rng(3),
                        step_m=0.1, range_std_m=0.01)
    return spec, cfg, log


def test_worker_result_is_the_filters_rows_and_best_path():
    spec, cfg, (t, _, odom, ranges) = _lds_room(5)
    n = 120
    worker = LocalSlamWorker(spec, cfg, seed=4)
    # The same filter, fed by hand, says which readings it processed.
    ref = Rbpf(spec, cfg, np.random.default_rng(4), initial_pose=odom[0])
    processed = []
    for k in range(n):
        worker.submit(odom[k], ranges[k], t[k])
        if ref.update(odom[k], ranges[k], t[k]):
            processed.append(k)
    snap = worker.snapshot()
    assert (snap.n_read, snap.n_processed) == (n, len(processed))
    out = worker.result()
    assert len(processed) >= 5
    assert out.processed_idx.tolist() == processed
    assert np.array_equal(out.t, t[:n]) and np.array_equal(out.odom, odom[:n])
    assert out.poses.shape == (n, 3) and np.isfinite(out.poses).all()
    # Processed readings carry the best particle's path; the rest are filled from odometry
    # off the nearest processed reading in time.
    readings, _, traj = ref.trajectory_of(ref.best_particle)
    assert np.array_equal(out.poses, poses_at_readings(odom[:n], readings, traj, t[:n]))


def test_worker_threads_share_the_cores_out():
    import numba

    from cslam.pipeline import worker_threads

    top = numba.config.NUMBA_NUM_THREADS
    assert worker_threads(2, cpus=2) == 1
    assert worker_threads(4, cpus=2) == 1  # never below one
    assert worker_threads(1, cpus=2) == min(top, 2)
    assert worker_threads(2, cpus=16) == min(top, 8)


def test_worker_process_runs_with_the_threads_it_was_given():
    spec, cfg, (t, _, odom, ranges) = _lds_room(3)
    w = ProcessSlamWorker("robot_0", spec, cfg, seed=1, threads=1)
    try:
        for k in range(5):
            w.submit(odom[k], ranges[k], t[k])
        snap = w.snapshot()
    finally:
        w.close()
    assert snap.memory["numba_threads"] == 1 and snap.n_read == 5
