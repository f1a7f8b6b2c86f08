"""One robot's SLAM, in this process or in a worker process of its own.

Both kinds keep one interface: `submit(odom, ranges, t)` queues a reading and
returns at once; `snapshot()` waits until every queued reading is processed and
returns the best map so far (a synchronisation point, so merges happen on the
same data whatever the scheduling, and runs stay deterministic); `result()`
ends the worker and returns the map and a pose for every reading.

A worker process that dies is reported as `WorkerDied` naming the robot; the
pipeline keeps that robot's last snapshot and carries on with the others.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import time
import traceback
from dataclasses import dataclass

import numpy as np

from cslam.maps import OccupancyMap
from cslam.scan import ScanSpec


class WorkerDied(RuntimeError):
    """A SLAM worker process ended without being asked to."""


@dataclass
class Snapshot:
    """The state of one robot's SLAM at a merge."""

    map: OccupancyMap
    pose: np.ndarray
    n_read: int
    n_processed: int
    pose_std_m: float


@dataclass
class SlamResult:
    """What one robot's SLAM produced over a run."""

    map: OccupancyMap
    t: np.ndarray  # [N] time of every reading
    poses: np.ndarray  # [N, 3] pose of every reading, map frame
    odom: np.ndarray  # [N, 3] odometry of every reading
    processed_idx: np.ndarray  # [K] readings the filter processed
    n_read: int
    n_processed: int
    cpu_s: float
    pose_std_m: float


class LocalSlamWorker:
    """The RBPF of one robot, run in the caller's process."""

    def __init__(self, spec: ScanSpec, config, seed: int) -> None:
        self._spec, self._config, self._seed = spec, config, seed
        self._rbpf = None  # made at the first reading, so the map frame is the odometry frame
        self._t: list[float] = []
        self._odom: list[np.ndarray] = []
        self._processed: list[int] = []
        self._cpu_s = 0.0

    def submit(self, odom: np.ndarray, ranges_m: np.ndarray, t: float) -> None:
        if self._rbpf is None:
            from cslam.rbpf import Rbpf

            self._rbpf = Rbpf(self._spec, self._config, np.random.default_rng(self._seed),
                              initial_pose=np.asarray(odom, dtype=np.float64))
        t0 = time.process_time()
        processed = self._rbpf.update(np.asarray(odom, dtype=np.float64), ranges_m, float(t))
        self._cpu_s += time.process_time() - t0
        if processed:
            self._processed.append(len(self._t))
        self._t.append(float(t))
        self._odom.append(np.asarray(odom, dtype=np.float64))

    def _pose_std(self) -> float:
        cov = np.asarray(self._rbpf.uncertainty)
        return float(np.sqrt(max(cov[0, 0] + cov[1, 1], 0.0)))

    def snapshot(self) -> Snapshot:
        return Snapshot(
            self._rbpf.best_map(), np.asarray(self._rbpf.pose()), len(self._t), len(self._processed), self._pose_std()
        )

    def result(self) -> SlamResult:
        from cslam.trajectory import poses_at_readings

        odom = np.array(self._odom).reshape(-1, 3)
        t = np.array(self._t)
        idx = np.array(self._processed, dtype=np.int64)
        if self._rbpf is None or not len(idx):
            raise RuntimeError("SLAM worker finished before any reading was processed")
        # The best particle's own path (its ancestry), not the online estimates.
        readings, _, traj = self._rbpf.trajectory_of(self._rbpf.best_particle)
        poses = poses_at_readings(odom, readings, traj)
        return SlamResult(
            self._rbpf.best_map(), t, poses, odom, idx, len(t), len(idx), self._cpu_s, self._pose_std()
        )

    def close(self) -> None:
        pass


def _worker_main(spec, config, seed, inbox, outbox) -> None:
    try:
        worker = LocalSlamWorker(spec, config, seed)
        while True:
            msg = inbox.get()
            kind = msg[0]
            if kind == "scan":
                worker.submit(msg[1], msg[2], msg[3])
            elif kind == "snapshot":
                outbox.put(("ok", worker.snapshot()))
            elif kind == "result":
                outbox.put(("ok", worker.result()))
                return
            elif kind == "stop":
                return
    except BaseException:  # report anything, the parent decides
        outbox.put(("error", traceback.format_exc()))


class ProcessSlamWorker:
    """The RBPF of one robot in a worker process of its own.

    Readings go through an unbounded queue, so the simulation never waits for a
    slow filter; `snapshot` and `result` wait for the queue to drain.
    """

    def __init__(self, name: str, spec: ScanSpec, config, seed: int, *, start_method: str | None = None) -> None:
        self.name = name
        # spawn, not fork: the parent may already run OpenMP threads (torch, numba),
        # and a forked child of such a process can deadlock or be terminated.
        ctx = mp.get_context(start_method or "spawn")
        self._inbox = ctx.Queue()
        self._outbox = ctx.Queue()
        self.process = ctx.Process(
            target=_worker_main, args=(spec, config, seed, self._inbox, self._outbox), name=f"slam-{name}", daemon=True
        )
        self.process.start()

    def submit(self, odom: np.ndarray, ranges_m: np.ndarray, t: float) -> None:
        if not self.process.is_alive():
            raise WorkerDied(f"SLAM worker of {self.name} died (exit code {self.process.exitcode})")
        self._inbox.put(("scan", np.asarray(odom, dtype=np.float64), np.asarray(ranges_m, dtype=np.float32), float(t)))

    def _call(self, kind: str):
        self._inbox.put((kind,))
        while True:
            try:
                status, payload = self._outbox.get(timeout=1.0)
                break
            except queue.Empty:
                if not self.process.is_alive():
                    raise WorkerDied(
                        f"SLAM worker of {self.name} died (exit code {self.process.exitcode})"
                    ) from None
        if status == "error":
            raise WorkerDied(f"SLAM worker of {self.name} failed:\n{payload}")
        return payload

    def snapshot(self) -> Snapshot:
        return self._call("snapshot")

    def result(self) -> SlamResult:
        out = self._call("result")
        self.process.join(timeout=10)
        return out

    def close(self) -> None:
        if self.process.is_alive():
            try:
                self._inbox.put(("stop",))
            except (OSError, ValueError):
                pass
            self.process.join(timeout=2)
            if self.process.is_alive():
                self.process.terminate()
