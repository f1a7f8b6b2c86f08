"""One robot's SLAM, in this process or in a worker process of its own.

Both kinds keep one interface: `submit(odom, ranges, t)` queues a reading and
returns at once; `snapshot()` waits until every queued reading is processed and
returns the best map so far (a synchronisation point, so merges happen on the
same data whatever the scheduling, and runs stay deterministic);
`request_snapshot()` asks for that map without waiting and `poll_snapshot()`
collects it once the worker has reached it (the same map: it is taken after
the readings queued before the request and before any queued after); `result()`
ends the worker and returns the map and a pose for every reading;
`state()` / `load_state()` take and restore the filter's whole state (for
`cslam run`'s checkpoints), `state()` also after the queue is drained.

A worker process that dies is reported as `WorkerDied` naming the robot; the
pipeline keeps that robot's last snapshot and carries on with the others.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import time
import traceback
from dataclasses import dataclass, field

import numpy as np

from cslam.maps import OccupancyMap
from cslam.memory import anon_rss_mb, rss_mb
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
    # What the worker holds, part by part (`Rbpf.memory_parts` plus `rss_mb` /
    # `anon_rss_mb`, its process's resident memory and the anonymous part of it).
    memory: dict = field(default_factory=dict)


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
        # The per-reading rows the TUM output needs (time and odometry of every
        # reading) are the filter's own; the worker keeps no second copy.
        self._cpu_s = 0.0
        self._requested: list[Snapshot] = []

    def submit(self, odom: np.ndarray, ranges_m: np.ndarray, t: float) -> None:
        if self._rbpf is None:
            from cslam.rbpf import Rbpf

            self._rbpf = Rbpf(self._spec, self._config, np.random.default_rng(self._seed),
                              initial_pose=np.asarray(odom, dtype=np.float64))
        t0 = time.process_time()
        self._rbpf.update(np.asarray(odom, dtype=np.float64), ranges_m, float(t))
        self._cpu_s += time.process_time() - t0

    def _pose_std(self) -> float:
        cov = np.asarray(self._rbpf.uncertainty)
        return float(np.sqrt(max(cov[0, 0] + cov[1, 1], 0.0)))

    def memory_parts(self) -> dict:
        """The filter's `memory_parts`, the worker's rows and this process's RSS and anonymous RSS (MB)."""
        import numba

        parts = dict(self._rbpf.memory_parts()) if self._rbpf is not None else {}
        parts["numba_threads"] = numba.get_num_threads()
        parts["rss_mb"] = rss_mb()
        parts["anon_rss_mb"] = anon_rss_mb()
        return parts

    def snapshot(self) -> Snapshot:
        f = self._rbpf
        return Snapshot(f.best_map(), np.asarray(f.pose()), f.n_readings, f.n_processed, self._pose_std(),
                        self.memory_parts())

    def request_snapshot(self) -> None:
        # Readings are processed as they are submitted: the map is there at once.
        self._requested.append(self.snapshot())

    def poll_snapshot(self, block: bool = False) -> Snapshot | None:
        """The oldest requested snapshot (always ready here)."""
        return self._requested.pop(0)

    def result(self) -> SlamResult:
        from cslam.trajectory import poses_at_readings

        f = self._rbpf
        if f is None or f.n_processed == 0:
            raise RuntimeError("SLAM worker finished before any reading was processed")
        # The odometry the filter used at each scan (as `cslam slam-log` does; the
        # raw odometry unless the profile sets a laser lag).
        odom = f.scan_odometry()
        t = f.reading_times()
        # The best particle's own path (its ancestry, one node per processed
        # reading), not the online estimates.
        idx, _, traj = f.trajectory_of(f.best_particle)
        poses = poses_at_readings(odom, idx, traj, t)
        return SlamResult(f.best_map(), t, poses, odom, idx, len(t), len(idx), self._cpu_s, self._pose_std())

    def state(self) -> dict:
        """The filter's state (`Rbpf.state`: arrays and JSON-able scalars) and the CPU time so far."""
        if self._rbpf is None:
            return {"cpu_s": self._cpu_s, "arrays": None, "scalars": None}
        arrays, scalars = self._rbpf.state()
        return {"cpu_s": self._cpu_s, "arrays": arrays, "scalars": scalars}

    def load_state(self, state: dict) -> None:
        """Continue from what `state` returned (on a worker of the same spec and config)."""
        self._cpu_s = float(state["cpu_s"])
        if state["arrays"] is None:
            self._rbpf = None
            return
        from cslam.rbpf import Rbpf

        f = Rbpf(self._spec, self._config, np.random.default_rng(self._seed))
        f.load_state(state["arrays"], state["scalars"])
        self._rbpf = f

    def close(self) -> None:
        pass


def _worker_main(spec, config, seed, inbox, outbox, threads=None) -> None:
    try:
        if threads is not None:
            import numba

            numba.set_num_threads(threads)
        worker = LocalSlamWorker(spec, config, seed)
        while True:
            msg = inbox.get()
            kind = msg[0]
            if kind == "scan":
                worker.submit(msg[1], msg[2], msg[3])
            elif kind == "snapshot":
                outbox.put(("ok", worker.snapshot()))
            elif kind == "state":
                outbox.put(("ok", worker.state()))
            elif kind == "load":
                worker.load_state(msg[1])
                outbox.put(("ok", None))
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

    def __init__(self, name: str, spec: ScanSpec, config, seed: int, *, start_method: str | None = None,
                 threads: int | None = None) -> None:
        self.name = name
        # spawn, not fork: the parent may already run OpenMP threads (torch, numba),
        # and a forked child of such a process can deadlock or be terminated.
        ctx = mp.get_context(start_method or "spawn")
        self._inbox = ctx.Queue()
        self._outbox = ctx.Queue()
        self.process = ctx.Process(
            target=_worker_main, args=(spec, config, seed, self._inbox, self._outbox, threads), name=f"slam-{name}",
            daemon=True
        )
        self.process.start()
        self._requested = 0  # snapshots requested and not yet collected

    def submit(self, odom: np.ndarray, ranges_m: np.ndarray, t: float) -> None:
        if not self.process.is_alive():
            raise WorkerDied(f"SLAM worker of {self.name} died (exit code {self.process.exitcode})")
        self._inbox.put(("scan", np.asarray(odom, dtype=np.float64), np.asarray(ranges_m, dtype=np.float32), float(t)))

    def _receive(self, block: bool = True):
        """The worker's next reply (None if `block` is False and none has come yet)."""
        while True:
            try:
                status, payload = self._outbox.get(timeout=1.0) if block else self._outbox.get_nowait()
                break
            except queue.Empty:
                if not self.process.is_alive():
                    raise WorkerDied(
                        f"SLAM worker of {self.name} died (exit code {self.process.exitcode})"
                    ) from None
                if not block:
                    return None
        if status == "error":
            raise WorkerDied(f"SLAM worker of {self.name} failed:\n{payload}")
        return payload

    def _call(self, kind: str, *args):
        # Replies come in the order of the requests: one still owed would be taken for this one's.
        if self._requested:
            raise RuntimeError(f"SLAM worker of {self.name}: {self._requested} snapshot(s) requested and not "
                               f"collected before {kind!r}")
        self._inbox.put((kind, *args))
        return self._receive()

    def snapshot(self) -> Snapshot:
        return self._call("snapshot")

    def request_snapshot(self) -> None:
        """Ask for the map after the readings submitted so far; collect it with `poll_snapshot`."""
        self._inbox.put(("snapshot",))
        self._requested += 1

    def poll_snapshot(self, block: bool = False) -> Snapshot | None:
        """The oldest requested snapshot, or None if the worker has not reached it (and not `block`)."""
        snap = self._receive(block)
        if snap is not None:
            self._requested -= 1
        return snap

    def state(self) -> dict:
        """`LocalSlamWorker.state` of the worker process, once its queue is drained."""
        return self._call("state")

    def load_state(self, state: dict) -> None:
        """`LocalSlamWorker.load_state` in the worker process (before any reading is submitted)."""
        self._call("load", state)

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
        # Readings still queued for a process that is gone (it died, or was stopped with
        # exchanges in flight) would keep this process's queue thread, and so its exit,
        # waiting on a full pipe that nobody reads.
        self._inbox.cancel_join_thread()
