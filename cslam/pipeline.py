"""The CSLAM pipeline: per-robot RBPF on corrected scans, and periodic map merging.

Written against the PettingZoo parallel API and the observation contract
(`scan`, `intensity`, `odom` per agent; DESIGN.md section 4), not against `sim`:
any ParallelEnv that keeps the contract can feed it. Ground truth never enters.

    for each env step:
        ranges = sensor_model.correct(scans, intensities)   # ANN, identity when off
        each robot's SLAM worker <- (odom, ranges, t)       # own process, never waits
        every merge_every_s of sim time: ask every worker for its map
        once every map asked for has come: merge them

A robot's filter does not wait for the others at an exchange: the simulation
goes on feeding every worker while the maps are on their way (at most
`PipelineConfig.exchanges_in_flight` exchanges), and the merge happens once the
slowest robot's map has come. Each map is that robot's after the readings up to
the exchange, so the merges are those of a run that stopped every worker there
(and runs stay deterministic); the workers no longer idle at every exchange
while the slowest one catches up and the merge runs.

A robot whose agent leaves the env (failure, termination) is finished: its map
so far stays in every later merge.

Maps travel to the merger, hosted on the reference robot (the first agent),
over a `cslam.link.Link`: each exchange a robot sends its latest map, which may
be lost (drop rate, out of range) or arrive late; the merger always uses the
latest map it has received from each robot, so a lossy link makes merges late,
never wrong. Distances between robots for the link's range come from the
caller (in simulation, the true positions: the radio lives in the real world),
and never reach SLAM.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from cslam.merge.confirm import ConfirmConfig, PairConfirmation
from cslam.scan import ScanSpec
from cslam.worker import LocalSlamWorker, ProcessSlamWorker, SlamResult, Snapshot, WorkerDied


@dataclass
class _Exchange:
    """An exchange asked for and not yet merged: its time, the robots' positions
    then (the link's range), and the maps that have come so far."""

    t: float
    positions: dict
    asked: list
    maps: dict = field(default_factory=dict)


@dataclass
class PipelineConfig:
    """Settings of the pipeline itself (the RBPF has its own config).

    Attributes:
        merge_every_s: sim seconds between map exchanges.
        merge_method: "ours" or "mexplore".
        workers: "process" (one worker process per robot) or "local" (in-process, for tests).
        link: the map-sharing link from each robot to the merger, which runs on
            the reference robot (the first agent); None is a perfect link.
        exchanges_in_flight: exchanges whose maps may still be on their way when the
            next is due; then the simulation waits for the oldest. Two leave every
            worker two exchanges' readings queued, so a robot whose filter runs
            ahead does not idle while another catches up; 0 merges each exchange in
            the step it is due.
        confirm: how many consecutive exchanges must accept a pair's alignment
            before it is fused (`merge.confirm`).
    """

    merge_every_s: float = 10.0
    merge_method: str = "ours"
    workers: str = "process"
    link: object = None  # cslam.link.LinkConfig; None = a perfect link
    exchanges_in_flight: int = 2
    confirm: ConfirmConfig = field(default_factory=ConfirmConfig)

    def __post_init__(self) -> None:
        if not (self.merge_every_s > 0):
            raise ValueError(f"pipeline.merge_every_s must be > 0, got {self.merge_every_s}")
        if self.merge_method not in ("ours", "mexplore"):
            raise ValueError(f"pipeline.merge_method must be 'ours' or 'mexplore', got {self.merge_method!r}")
        if self.workers not in ("process", "local"):
            raise ValueError(f"pipeline.workers must be 'process' or 'local', got {self.workers!r}")
        if not (isinstance(self.exchanges_in_flight, int) and self.exchanges_in_flight >= 0):
            raise ValueError(f"pipeline.exchanges_in_flight must be an integer >= 0, got {self.exchanges_in_flight!r}")


@dataclass
class MergeRecord:
    """One map exchange: when, and what the merger made of it.

    Only the latest record keeps the merged map (`result.merged`); once the next
    exchange is recorded it becomes None, while transforms and pair results stay,
    so a long run keeps one whole map, not one per exchange. `transforms` keeps
    each robot's place in that exchange's merged frame, (name, dx, dy, dyaw,
    accepted), through a checkpoint too (where `result` is not kept), so every
    exchange can be checked against the truth afterwards.
    """

    t: float
    result: object  # cslam.merge.api.MergeResult
    n_accepted: int
    transforms: tuple[tuple[str, float, float, float, bool], ...] = ()


@dataclass
class PipelineResult:
    robots: dict[str, SlamResult]
    merges: list[MergeRecord]
    failed_workers: dict[str, str] = field(default_factory=dict)
    link_stats: dict = field(default_factory=dict)


def worker_threads(n_workers: int, cpus: int | None = None) -> int:
    """Numba threads for each of `n_workers` SLAM worker processes: the cores shared
    out, at least one (each filter is parallel over its particles, and more threads
    than cores only make them wait on each other)."""
    import os

    import numba

    cpus = (os.cpu_count() or 1) if cpus is None else cpus
    return max(1, min(int(numba.config.NUMBA_NUM_THREADS), cpus // max(1, int(n_workers))))


def merge_exchange(maps: list, names: list[str], confirmation: PairConfirmation,
                   method: str, seed: int, index: int):
    """Merge one map exchange as a run does (no start poses given).

    A robot's map keeps its frame (its start pose) for the whole run, so an
    alignment accepted at one exchange is tried again at the later ones,
    beside the search's own hypotheses and judged like them: the search
    starts afresh on every pair and can miss, on grown maps, what it found
    before (loop, lds01_worst, seed 0: accepted at 7 of 16 exchanges, the
    last one refused, with the truth's acceptance index 0.9997 on the final
    maps and none of its 12 hypotheses near it). An alignment a pair shows
    for the first time is held until the next exchange accepts it again
    (`merge.confirm`); one fused before is kept at a slightly lower
    acceptance index (`merge.api.KEEP_MIN_ACCEPTANCE`), as maps bend a
    little while they grow.

    Args:
        maps, names: the robots' maps at this exchange and their names, in the
            run's agent order (the first is the reference).
        confirmation: the pairs' fused and held alignments from earlier
            exchanges; updated with this exchange's.
        method: the merge method (`merge.api.METHODS`).
        seed, index: the run's seed and the exchange's index among the merges so
            far, which seed the merger's generator.

    Returns:
        The `merge.api.MergeResult`; a held pair's result is not accepted and
        its reason starts with "held".
    """
    from cslam.merge.api import merge_maps

    priors, kept = {}, {}
    for i, a in enumerate(names):
        for j, b in enumerate(names[i + 1:], start=i + 1):
            if tried := confirmation.priors((a, b)):
                priors[(i, j)] = np.array(tried)
            if (a, b) in confirmation.fused:
                kept[(i, j)] = confirmation.fused[(a, b)]

    def review(i: int, j: int, pair, grid_b):
        return confirmation.review((names[i], names[j]), pair, grid_b)

    return merge_maps(maps, names, method=method, rng=np.random.default_rng(seed + 7 + index),
                      prior_pairs=priors, review=review, kept_pairs=kept)


def get_worker(name: str, spec: ScanSpec, slam_config, seed: int, kind: str, threads: int | None = None):
    """Factory for a robot's SLAM worker (`threads`: numba threads of a worker process; None: numba's default)."""
    if kind == "process":
        return ProcessSlamWorker(name, spec, slam_config, seed, threads=threads)
    return LocalSlamWorker(spec, slam_config, seed)


class CslamPipeline:
    """Cooperative SLAM over the agents of a parallel env.

    Args:
        agents: agent names, in a fixed order (the merge's reference is the first).
        spec: the scan geometry every agent's `scan` follows.
        slam_config: the RBPF's `SlamConfig`.
        sensor_models: one `SensorModel` for all, or a mapping agent -> model.
        config: pipeline settings.
        seed: seeds each robot's filter (seed + index) and the merger.
    """

    def __init__(self, agents, spec: ScanSpec, slam_config, sensor_models, config: PipelineConfig, seed: int) -> None:
        self.agents = list(agents)
        self.spec = spec
        self.config = config
        self._models = sensor_models if isinstance(sensor_models, dict) else {a: sensor_models for a in self.agents}
        self._seed = int(seed)
        threads = worker_threads(len(self.agents))
        self.slam = {
            a: get_worker(a, spec, slam_config, self._seed + 1000 * i + 1, config.workers, threads)
            for i, a in enumerate(self.agents)
        }
        self._last: dict[str, Snapshot] = {}
        self._finished: dict[str, SlamResult] = {}
        self.failed_workers: dict[str, str] = {}
        self.merges: list[MergeRecord] = []
        self._next_merge_t = config.merge_every_s
        self.n_exchanges = 0  # map exchanges so far (a merge may come of each, or not)
        self._pending: list[_Exchange] = []  # oldest first
        # Called with each exchange's MergeRecord right after it is merged, while the
        # pipeline still holds that exchange's maps (`latest_maps`, `memory_parts`).
        self.on_merged = None
        from cslam.link import Link, LinkConfig

        self.link = Link(config.link or LinkConfig(), np.random.default_rng(self._seed + 99))
        self._received: dict[str, Snapshot] = {}
        self._positions: dict[str, np.ndarray] = {}
        # each pair's fused and held alignments (b's map into a's, a before b in
        # `agents`): tried again at every later merge
        self._confirmation = PairConfirmation(config.confirm)

    # -- the step, as pseudocode ---------------------------------------------------
    def step(self, observations: dict, t: float, positions: dict | None = None) -> list[MergeRecord]:
        """Feed one env step's observations taken at sim time `t`; exchange maps when due.

        Args:
            observations: {agent: {"scan", "intensity", "odom"}} of the agents still alive.
            t: sim time of the observations.
            positions: {agent: (x, y)} for the link's range model only (optional).
        Returns:
            The exchanges merged during this step (usually none or one; an exchange
            is merged once every map it asked for has come). `on_merged` sees each
            while the pipeline still holds its maps.
        """
        if positions:
            self._positions.update({a: np.asarray(p, dtype=np.float64)[:2] for a, p in positions.items()})
        ranges = self._correct(observations)
        for agent in observations:
            self._submit(agent, observations[agent]["odom"], ranges[agent], t)
        done: list[MergeRecord] = []
        for agent in self.active_agents():
            if agent not in observations:
                done += self.drain()
                self.finish_agent(agent)
        if t + 1e-9 >= self._next_merge_t:
            self._next_merge_t += self.config.merge_every_s
            self.n_exchanges += 1
            self._ask_for_maps(t)
        # At most one exchange is merged per step: waiting for the oldest once too many are
        # in flight, else only if its maps have all come.
        if self._pending and (len(self._pending) > self.config.exchanges_in_flight
                              or self._maps_in(self._pending[0])):
            done.append(self._merge_oldest())
        return [rec for rec in done if rec is not None]

    def drain(self) -> list[MergeRecord]:
        """Wait for the maps of every exchange in flight and merge them, oldest first."""
        done = []
        while self._pending:
            done.append(self._merge_oldest())
        return [rec for rec in done if rec is not None]

    def _merge_oldest(self) -> MergeRecord | None:
        """Wait for the rest of the oldest exchange's maps and merge them."""
        ex = self._pending.pop(0)
        self._maps_in(ex, block=True)
        self._last.update(ex.maps)
        rec = self._merge_received(ex.t, ex.positions)
        if rec is not None and self.on_merged is not None:
            self.on_merged(rec)
        return rec

    def _ask_for_maps(self, t: float) -> None:
        asked = []
        for agent in self.active_agents():
            try:
                self.slam[agent].request_snapshot()
                asked.append(agent)
            except (WorkerDied, OSError, ValueError) as exc:
                self._mark_failed(agent, exc)
        self._pending.append(_Exchange(float(t), dict(self._positions), asked))

    def _maps_in(self, ex: _Exchange, block: bool = False) -> bool:
        """Collect what has come of `ex`'s maps; True once nothing is owed (a worker that
        died owes nothing: its robot keeps its last map)."""
        for agent in ex.asked:
            if agent in ex.maps or agent in self.failed_workers:
                continue
            try:
                snap = self.slam[agent].poll_snapshot(block)
            except WorkerDied as exc:
                self._mark_failed(agent, exc)
                continue
            if snap is None:
                return False
            ex.maps[agent] = snap
        return True

    def _correct(self, observations: dict) -> dict[str, np.ndarray]:
        """Apply each robot's sensor model; robots sharing one model go in one batch."""
        out: dict[str, np.ndarray] = {}
        groups: dict[int, list[str]] = {}
        for agent in observations:
            groups.setdefault(id(self._models[agent]), []).append(agent)
        for agents in groups.values():
            model = self._models[agents[0]]
            scans = np.stack([np.asarray(observations[a]["scan"], dtype=np.float32) for a in agents])
            intens = np.stack([np.asarray(observations[a]["intensity"], dtype=np.float32) for a in agents])
            corrected = model.correct(scans, intens)
            for a, r in zip(agents, corrected):
                out[a] = r
        return out

    def _submit(self, agent: str, odom, ranges, t: float) -> None:
        if agent in self._finished or agent in self.failed_workers:
            return
        try:
            self.slam[agent].submit(odom, ranges, t)
        except WorkerDied as exc:
            self._mark_failed(agent, exc)

    def _mark_failed(self, agent: str, exc: Exception) -> None:
        self.failed_workers[agent] = str(exc).splitlines()[0]
        self.slam[agent].close()

    def active_agents(self) -> list[str]:
        return [a for a in self.agents if a not in self._finished and a not in self.failed_workers]

    def finish_agent(self, agent: str) -> None:
        """End a robot's SLAM (its agent left the env); its map stays in later merges.

        Raises:
            RuntimeError: exchanges still in flight (merge them first: `drain`).
        """
        if agent in self._finished or agent in self.failed_workers:
            return
        if self._pending:
            raise RuntimeError("finish_agent: exchanges in flight; call drain() first")
        try:
            res = self.slam[agent].result()
        except WorkerDied as exc:
            self._mark_failed(agent, exc)
            return
        self._finished[agent] = res
        self._last[agent] = Snapshot(res.map, res.poses[-1] if len(res.poses) else np.zeros(3),
                                     res.n_read, res.n_processed, res.pose_std_m)

    def snapshots(self) -> dict[str, Snapshot]:
        """The latest map of every robot, asked for now (finished and failed robots keep
        their last one); exchanges in flight are merged first."""
        self.drain()
        for agent in self.active_agents():
            try:
                self._last[agent] = self.slam[agent].snapshot()
            except WorkerDied as exc:
                self._mark_failed(agent, exc)
        return {a: self._last[a] for a in self.agents if a in self._last}

    def _exchange(self, t: float, positions: dict) -> dict[str, Snapshot]:
        """Each robot sends its latest map (`_last`) to the merger host, from where it was
        at `t` (`positions`); returns what the host has."""
        host = self.agents[0]
        snaps = {a: self._last[a] for a in self.agents if a in self._last}
        for a, snap in snaps.items():
            if a == host:
                self._received[a] = snap
                continue
            if a in self._finished and a in self._received and self._received[a] is snap:
                continue  # a finished robot's last map already arrived
            p_a, p_h = positions.get(a), positions.get(host)
            dist = float(np.hypot(*(p_a - p_h))) if p_a is not None and p_h is not None else 0.0
            self.link.send(t, a, host, snap, dist)
        for src, _dst, payload, _t_sent in self.link.deliver(t):
            self._received[src] = payload
        return dict(self._received)

    def merge(self, t: float) -> MergeRecord | None:
        """Exchange maps now, waiting for every robot's, and merge (`_merge_received`);
        exchanges in flight are merged first (`snapshots`)."""
        self.snapshots()
        return self._merge_received(t, dict(self._positions))

    def _merge_received(self, t: float, positions: dict) -> MergeRecord | None:
        """Send the robots' latest maps (`_last`) to the merger host and merge what it
        has received (`merge_exchange`: earlier alignments as priors, no start poses)."""
        snaps = self._exchange(t, positions)
        names = [a for a in self.agents if a in snaps and snaps[a].n_processed > 0]
        if len(names) < 2:
            return None
        result = merge_exchange([snaps[a].map for a in names], names, self._confirmation,
                                self.config.merge_method, self._seed, len(self.merges))
        n_acc = sum(1 for tr in result.transforms if tr.accepted) - 1  # the reference is trivially "accepted"
        places = tuple((tr.name, float(tr.dx), float(tr.dy), float(tr.dyaw), bool(tr.accepted))
                       for tr in result.transforms)
        rec = MergeRecord(t=float(t), result=result, n_accepted=max(n_acc, 0), transforms=places)
        if self.merges and self.merges[-1].result is not None:
            prev = self.merges[-1]
            self.merges[-1] = replace(prev, result=replace(prev.result, merged=None))
        self.merges.append(rec)
        return rec

    def latest_maps(self) -> dict:
        """{agent: its map at the latest exchange} (no worker is asked)."""
        return {a: self._last[a].map for a in self.agents if a in self._last}

    def scans_processed(self) -> dict[str, int]:
        """{agent: scans its filter had processed at its latest snapshot} (0 before the first)."""
        return {a: (self._last[a].n_processed if a in self._last else 0) for a in self.agents}

    def memory_parts(self) -> dict[str, dict]:
        """{agent: what its SLAM worker held at the latest snapshot} (see `Snapshot.memory`)."""
        return {a: dict(s.memory) for a, s in self._last.items() if s.memory}

    def finish(self, t: float) -> PipelineResult:
        """Finish every robot, do a last merge, and return everything (exchanges in
        flight are merged first; `drain` returns their records)."""
        final_merge = self.merge(t)
        del final_merge  # kept in self.merges
        for agent in self.active_agents():
            self.finish_agent(agent)
        return PipelineResult(robots=dict(self._finished), merges=list(self.merges),
                              failed_workers=dict(self.failed_workers), link_stats=self.link.stats())

    def state(self) -> dict:
        """Everything the pipeline holds between two steps, for a checkpoint (`cslam.io.pack` stores it).

        Each running robot's filter (its worker's `state`), the maps the merger
        host has received and those in flight on the link, finished robots'
        results, and the merge history. Earlier merges keep only their time,
        count of accepted robots and `MergeRecord.transforms` (`result` None):
        the merged map a run reports is that of its last merge.
        """
        self.drain()
        return {
            "workers": {a: self.slam[a].state() for a in self.active_agents()},
            "last": dict(self._last),
            "finished": dict(self._finished),
            "failed_workers": dict(self.failed_workers),
            "merges": [(m.t, m.n_accepted) for m in self.merges],
            "merge_transforms": [list(m.transforms) for m in self.merges],
            "next_merge_t": self._next_merge_t,
            "n_exchanges": self.n_exchanges,
            "link": self.link.state(),
            # `_exchange` tells by identity whether a finished robot's last map has
            # arrived: `cslam.io.pack` keeps a snapshot that is in `last`, `received`
            # and the link's queue one object.
            "received": dict(self._received),
            "positions": dict(self._positions),
            "confirmation": self._confirmation.state(),
        }

    def load_state(self, state: dict) -> None:
        """Continue from `state()` of a pipeline made with the same agents and settings.

        Raises:
            ValueError: a state of other agents.
        """
        known = set(self.agents)
        saved = set(state["workers"]) | set(state["finished"]) | set(state["failed_workers"])
        if not saved <= known:
            raise ValueError(f"pipeline state: agents {sorted(saved - known)} are not in this run {self.agents}")
        for a in self.agents:
            if a in state["workers"]:
                self.slam[a].load_state(state["workers"][a])
            else:  # finished or failed before the checkpoint: no filter to run
                self.slam[a].close()
        self._last = dict(state["last"])
        self._finished = dict(state["finished"])
        self.failed_workers = dict(state["failed_workers"])
        places = state.get("merge_transforms") or [()] * len(state["merges"])
        self.merges = [MergeRecord(t=float(t), result=None, n_accepted=int(n),
                                   transforms=tuple((str(a), float(x), float(y), float(th), bool(ok))
                                                    for a, x, y, th, ok in tr))
                       for (t, n), tr in zip(state["merges"], places, strict=True)]
        self._next_merge_t = float(state["next_merge_t"])
        self.n_exchanges = int(state["n_exchanges"])
        self.link.load_state(state["link"])
        self._received = dict(state["received"])
        self._positions = {a: np.asarray(p, dtype=np.float64) for a, p in state["positions"].items()}
        if "confirmation" in state:
            self._confirmation.load_state(state["confirmation"])
        else:  # a checkpoint from before merge.confirm: its alignments were fused ones
            self._confirmation.load_state({"fused": state.get("accepted_pairs", {})})

    def close(self) -> None:
        for w in self.slam.values():
            w.close()
