"""Map exchanges in flight: a robot's filter does not wait for the others at an
exchange, and the merges are those of a run that stopped every worker there."""

import numpy as np
import pytest

import cslam.merge.api as merge_api
import cslam.pipeline as pipeline_mod
from cslam.merge.api import MergeResult
from cslam.pipeline import CslamPipeline, PipelineConfig
from cslam.runner import RunConfig, simulate
from cslam.scan import ScanSpec
from cslam.worker import Snapshot

AGENTS = ["robot_0", "robot_1"]


class LaggingWorker:
    """A SLAM worker whose maps come `lag` polls after they are asked for (a slow filter)."""

    def __init__(self, lag: int) -> None:
        self.lag = lag
        self.n_read = 0
        self.owed: list[list] = []  # [polls left, snapshot]
        self.polls_while_owed = 0

    def _snap(self) -> Snapshot:
        return Snapshot(map=("map after", self.n_read), pose=np.zeros(3), n_read=self.n_read,
                        n_processed=self.n_read, pose_std_m=0.0)

    def submit(self, odom, ranges, t) -> None:
        self.n_read += 1

    def request_snapshot(self) -> None:
        self.owed.append([self.lag, self._snap()])

    def poll_snapshot(self, block: bool = False):
        head = self.owed[0]
        if head[0] > 0 and not block:
            head[0] -= 1
            return None
        return self.owed.pop(0)[1]

    def snapshot(self) -> Snapshot:
        assert not self.owed, "a synchronous call while a snapshot is owed"
        return self._snap()

    def state(self) -> dict:
        assert not self.owed, "a synchronous call while a snapshot is owed"
        return {"n_read": self.n_read}

    def load_state(self, state: dict) -> None:
        self.n_read = int(state["n_read"])

    def close(self) -> None:
        pass


@pytest.fixture
def merges(monkeypatch):
    """Replaces the merger: records (t of the exchange, what each robot's map was made of)."""
    calls = []

    def merge_maps(maps, names, **_kw):
        calls.append(dict(zip(names, maps)))
        return MergeResult(merged=None, transforms=[])

    monkeypatch.setattr(merge_api, "merge_maps", merge_maps)
    return calls


def _pipeline(in_flight: int, lags=(0, 30)) -> CslamPipeline:
    spec = ScanSpec.lds01()
    p = CslamPipeline(AGENTS, spec, None, {}, PipelineConfig(merge_every_s=5.0, workers="local",
                                                              exchanges_in_flight=in_flight), seed=0)
    p.slam = {a: LaggingWorker(lag) for a, lag in zip(AGENTS, lags)}
    p._correct = lambda obs: {a: None for a in obs}  # no sensor model here
    return p


def _drive(p: CslamPipeline, seconds: int):
    """One step per sim second; returns (step t, exchange t) of every merge."""
    obs = {a: {"odom": np.zeros(3)} for a in AGENTS}
    out = []
    for t in range(1, seconds + 1):
        for rec in p.step(obs, float(t)):
            out.append((t, rec.t))
    return out


def test_a_slow_robot_delays_the_merge_not_the_others(merges):
    p = _pipeline(in_flight=2)
    seen = []  # what a caller sees of each exchange right after its merge
    p.on_merged = lambda rec: seen.append((rec.t, p.latest_maps()))
    done = _drive(p, 20)
    # robot_1's map of the exchange at 5 s comes 30 polls late: the simulation went on
    # until a third exchange was due (15 s), and only then waited for it.
    assert done[0] == (15, 5.0)
    assert [t_ex for _, t_ex in done] == [5.0, 10.0, 15.0][: len(done)]
    # Each merge got every robot's map as it was at its exchange (5 readings at 5 s, ...).
    for (_, t_ex), maps in zip(done, merges):
        assert maps == {a: ("map after", int(t_ex)) for a in AGENTS}
    assert len(p._pending) <= 2
    drained = p.drain()
    assert [r.t for r in drained] == [t for t in (10.0, 15.0, 20.0) if t not in [d[1] for d in done]]
    assert [r.t for r in p.merges] == [5.0, 10.0, 15.0, 20.0]
    assert [m[AGENTS[1]] for m in merges] == [("map after", t) for t in (5, 10, 15, 20)]
    # drain() merged two at once: each was seen with its own maps, not the last one's.
    assert seen == [(float(t), {a: ("map after", t) for a in AGENTS}) for t in (5, 10, 15, 20)]


def test_no_exchange_in_flight_merges_in_the_step_it_is_due(merges):
    p = _pipeline(in_flight=0)
    assert _drive(p, 20) == [(5, 5.0), (10, 10.0), (15, 15.0), (20, 20.0)]
    later = merges[:]
    merges.clear()
    p2 = _pipeline(in_flight=2)
    _drive(p2, 20)
    p2.drain()
    assert merges == later  # the same merges, whenever they happen


def test_a_checkpoint_state_merges_what_is_in_flight_first(merges):
    p = _pipeline(in_flight=2)
    _drive(p, 12)  # exchanges at 5 and 10 s, both still owed by robot_1
    assert len(p._pending) == 2 and not p.merges
    state = p.state()
    assert state["merges"] == [(5.0, 0), (10.0, 0)] and not p._pending
    assert state["workers"] == {a: {"n_read": 12} for a in AGENTS}
    p._pending.append(pipeline_mod._Exchange(13.0, {}, list(AGENTS)))
    with pytest.raises(RuntimeError, match="drain"):
        p.finish_agent("robot_0")  # a worker owing a map cannot be asked for its result


def _forced_in_flight(n: int):
    real = PipelineConfig

    def make(**kw):
        kw["exchanges_in_flight"] = n
        return real(**kw)

    return make


def test_worker_processes_give_the_same_run_with_exchanges_in_flight(monkeypatch):
    # Real worker processes: the maps, trajectories and merges of a run that lets the
    # filters run on past exchanges are those of one that stops them at each.
    cfg = RunConfig(world="lab", robots=2, particles=10, ann="none", kinematic=True, steps=60, merge_every_s=2.0,
                    workers="process", seed=3)
    runs = []
    for n in (0, 2):
        monkeypatch.setattr(pipeline_mod, "PipelineConfig", _forced_in_flight(n))
        runs.append(simulate(cfg, progress=False))
    a, b = runs
    assert [(m.t, m.n_accepted) for m in a.result.merges] == [(m.t, m.n_accepted) for m in b.result.merges]
    assert len(a.result.merges) == 7  # 6 exchanges in 12 s, and the last merge
    for agent in a.agents:
        ra, rb = a.result.robots[agent], b.result.robots[agent]
        assert np.array_equal(ra.poses, rb.poses)
        assert np.array_equal(ra.map.log_odds, rb.map.log_odds)
    ta, tb = a.result.merges[-1].result.transforms, b.result.merges[-1].result.transforms
    assert [(t.dx, t.dy, t.dyaw, t.accepted) for t in ta] == [(t.dx, t.dy, t.dyaw, t.accepted) for t in tb]


def test_each_exchange_keeps_its_transforms_through_a_checkpoint(monkeypatch):
    # every exchange's merge is checked against the truth afterwards (`metrics.merge_errors`),
    # so a resumed run must still know where each merge put each robot
    from cslam.io.pack import pack, unpack
    from cslam.merge.api import MapTransform

    def merge_maps(maps, names, **_kw):
        t = float(maps[0][1])  # the fake maps carry their reading count: one per sim second
        return MergeResult(merged=None, transforms=[MapTransform(names[0], 0.0, 0.0, 0.0, 1.0, 1.0, True),
                                                    MapTransform(names[1], t, -t, 0.5, 0.9, 0.99, t > 5)])

    monkeypatch.setattr(merge_api, "merge_maps", merge_maps)
    p = _pipeline(in_flight=0)
    _drive(p, 10)
    expected = [(("robot_0", 0.0, 0.0, 0.0, True), ("robot_1", t, -t, 0.5, t > 5)) for t in (5.0, 10.0)]
    assert [m.transforms for m in p.merges] == expected
    assert [m.n_accepted for m in p.merges] == [0, 1]
    arrays: dict = {}
    state = unpack(pack(p.state(), arrays), arrays)
    p2 = _pipeline(in_flight=0)
    p2.load_state(state)
    assert [(m.t, m.n_accepted, m.transforms) for m in p2.merges] == [(5.0, 0, expected[0]), (10.0, 1, expected[1])]
    assert all(m.result is None for m in p2.merges)
    # a state written before transforms were kept loads with none
    del state["merge_transforms"]
    p3 = _pipeline(in_flight=0)
    p3.load_state(state)
    assert [m.transforms for m in p3.merges] == [(), ()]
