"""Unreliable map-sharing link: losses, range, delay, order, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from cslam.errors import InputError
from cslam.link import Link, LinkConfig


def test_config_defaults_and_from_yaml() -> None:
    assert LinkConfig() == LinkConfig(0.0, 0.0, math.inf)
    cfg = LinkConfig.from_config(yaml.safe_load("{drop_rate: 0.2, delay_s: 1, range_m: .inf}"))
    assert cfg == LinkConfig(0.2, 1.0, math.inf) and isinstance(cfg.delay_s, float)
    assert LinkConfig.from_config({"range_m": None}).range_m == math.inf
    assert LinkConfig.from_config(None) == LinkConfig()


@pytest.mark.parametrize(
    "cfg, message",
    [
        ({"drop_rate": 1.5}, "link.drop_rate: must be in [0, 1], got 1.5"),
        ({"drop_rate": -0.01}, "link.drop_rate: must be in [0, 1]"),
        ({"drop_rate": float("nan")}, "link.drop_rate: must not be NaN"),
        ({"delay_s": -1}, "link.delay_s: must be a finite number >= 0 s"),
        ({"delay_s": math.inf}, "link.delay_s: must be a finite number >= 0 s"),
        ({"range_m": 0}, "link.range_m: must be > 0 m"),
        ({"range_m": "far"}, "link.range_m: expected a number"),
        ({"delay_s": True}, "link.delay_s: expected a number"),
        ({"drop": 0.1}, "link: unknown keys ['drop']"),
    ],
)
def test_bad_config_names_the_field(cfg: dict, message: str) -> None:
    with pytest.raises(InputError) as err:
        LinkConfig.from_config(cfg)
    assert message in str(err.value)


def test_direct_construction_is_validated_and_source_prefixes() -> None:
    with pytest.raises(InputError, match=r"LinkConfig.drop_rate: must be in \[0, 1\]"):
        LinkConfig(drop_rate=2.0)
    with pytest.raises(InputError, match=r"^run.yaml: link.delay_s"):
        LinkConfig.from_config({"delay_s": -3}, source="run.yaml: link")
    with pytest.raises(InputError, match="expected a mapping"):
        LinkConfig.from_config([0.1])


def test_drops_at_the_configured_rate() -> None:
    n, p = 10_000, 0.2
    link = Link(LinkConfig(drop_rate=p), np.random.default_rng(11))
    kept = [i for i in range(n) if link.send(0.01 * i, "robot_0", "robot_1", i, 1.0)]
    accepted = len(kept)
    bound = 4.0 * math.sqrt(n * p * (1 - p))  # 4 sigma of the binomial: 160
    assert abs(link.dropped_random - n * p) <= bound
    assert accepted == n - link.dropped_random
    s = link.stats()
    assert s["sent"] == n and s["dropped_range"] == 0 and s["lost"] == link.dropped_random
    assert s["lost_fraction"] == pytest.approx(link.dropped_random / n)
    assert s["in_flight"] == accepted and s["delivered"] == 0 and s["mean_delay_s"] is None
    assert [m[2] for m in link.deliver(1e9)] == kept  # the accepted ones, in send order
    assert link.delivered == accepted and link.in_flight == 0


def test_perfect_and_dead_links() -> None:
    perfect, dead = Link(LinkConfig(), 0), Link(LinkConfig(drop_rate=1.0), 0)
    for i in range(500):
        assert perfect.send(float(i), "a", "b", i, 1e6)
        assert not dead.send(float(i), "a", "b", i, 0.0)
    assert perfect.stats()["lost"] == 0 and dead.stats()["dropped_random"] == 500


def test_range_is_respected() -> None:
    link = Link(LinkConfig(range_m=8.0), np.random.default_rng(0))
    assert link.send(0.0, "robot_0", "robot_1", "near", 7.99)
    assert link.send(0.0, "robot_0", "robot_1", "edge", 8.0)
    assert not link.send(0.0, "robot_0", "robot_1", "far", 8.01)
    assert not link.send(0.0, "robot_1", "robot_0", "farther", 100.0)
    assert link.dropped_range == 2 and link.dropped_random == 0
    assert [m[2] for m in link.deliver(0.0)] == ["near", "edge"]


def test_delay_is_delay_s_and_order_is_send_time() -> None:
    link = Link(LinkConfig(delay_s=1.5), np.random.default_rng(0))
    link.send(2.0, "robot_0", "robot_1", "a", 1.0)
    link.send(2.2, "robot_1", "robot_0", "b", 1.0)
    link.send(2.2, "robot_0", "robot_1", "c", 1.0)  # same time as b: send order
    link.send(1.0, "robot_0", "robot_2", "early", 1.0)  # offered late, stamped earlier
    assert link.deliver(2.49) == []
    got = link.deliver(2.5)
    assert got == [("robot_0", "robot_2", "early", 1.0)]
    assert link.deliver(3.49) == []
    assert link.deliver(3.5) == [("robot_0", "robot_1", "a", 2.0)]
    assert link.in_flight == 2
    assert [m[2] for m in link.deliver(10.0)] == ["b", "c"]
    # latency measured at the deliver calls: 1.5, 1.5, 7.8, 7.8
    assert link.stats()["mean_delay_s"] == pytest.approx((1.5 + 1.5 + 7.8 + 7.8) / 4)
    # step boundaries accumulated in floats still deliver on time
    link2 = Link(LinkConfig(delay_s=1.0), 0)
    link2.send(0.0, "a", "b", 1, 0.0)
    t = 0.0
    for _ in range(10):
        t += 0.1
    assert t < 1.0 and len(link2.deliver(t)) == 1


def test_same_seed_same_result() -> None:
    def run(seed: int) -> tuple[list, dict]:
        link = Link(LinkConfig(drop_rate=0.3, delay_s=0.4, range_m=5.0), np.random.default_rng(seed))
        rng = np.random.default_rng(99)  # the distances: identical in every run
        out = []
        for k in range(2000):
            t = 0.1 * k
            link.send(t, f"robot_{k % 3}", f"robot_{(k + 1) % 3}", k, float(rng.uniform(0, 7)))
            out += [m[2] for m in link.deliver(t)]
        return out, link.stats()

    a, b, c = run(5), run(5), run(6)
    assert a == b
    assert a[0] != c[0] or a[1] != c[1]
    s = a[1]
    assert s["sent"] == s["dropped_random"] + s["dropped_range"] + s["delivered"] + s["in_flight"]
    assert s["mean_delay_s"] == pytest.approx(0.4, abs=1e-9)  # delivered at the first tick >= 0.4 s
    # ~2/7 out of range; of the rest ~30 % dropped
    assert abs(s["dropped_range"] / s["sent"] - 2 / 7) < 0.05
    assert abs(s["dropped_random"] / (s["sent"] - s["dropped_range"]) - 0.3) < 0.05


def test_random_losses_do_not_depend_on_range() -> None:
    def delivered(range_m: float) -> set:
        link = Link(LinkConfig(drop_rate=0.5, range_m=range_m), np.random.default_rng(1))
        for k in range(400):
            link.send(float(k), "a", "b", k, float(k % 10))
        return {m[2] for m in link.deliver(1e9)}

    near = delivered(4.5)  # distances 0..4 connect
    assert near == {k for k in delivered(math.inf) if k % 10 <= 4}


@pytest.mark.parametrize(
    "t, src, dst, distance, message",
    [
        (math.nan, "a", "b", 1.0, "t must be finite"),
        (0.0, "a", "b", math.nan, "distance_m must be >= 0"),
        (0.0, "a", "b", -1.0, "distance_m must be >= 0"),
        (0.0, "a", "a", 1.0, "src and dst are both 'a'"),
    ],
)
def test_bad_sends_are_refused(t: float, src: str, dst: str, distance: float, message: str) -> None:
    link = Link(LinkConfig(), 0)
    with pytest.raises(InputError, match=message):
        link.send(t, src, dst, None, distance)
    assert link.sent == 0
