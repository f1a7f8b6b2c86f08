"""Fault schedule: validation, robot failure times, sensor degradation, wheel slip."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from sim.errors import SimInputError
from sim.faults import FaultSchedule

AGENTS = ["robot_0", "robot_1"]

DOC_EXAMPLE = """
faults:
  robot_failures: {robot_1: 30.0}
  sensor:
    robot_0: {t_start: 20.0, t_end: null, dropout_rate: 0.3, stuck_sector_deg: [90, 120], stuck_value_m: 0.0}
  wheel_slip:
    robot_1: {t_start: 15, t_end: 25, wheel: left, slip_factor: 0.5}
"""


def _scan(n: int = 360, value: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    return np.full(n, value, np.float32), np.full(n, 100.0, np.float32)


def test_doc_example_loads_from_yaml_and_round_trips() -> None:
    cfg = yaml.safe_load(DOC_EXAMPLE)["faults"]
    sched = FaultSchedule.from_config(cfg, AGENTS)
    assert not sched.empty
    assert sched.failure_time("robot_1") == 30.0
    assert sched.failure_time("robot_0") is None
    again = FaultSchedule.from_config(sched.to_dict(), AGENTS)
    assert again.to_dict() == sched.to_dict()
    assert again.to_dict()["sensor"]["robot_0"][0]["stuck_sector_deg"] == [90.0, 120.0]


@pytest.mark.parametrize(
    "cfg, field",
    [
        ({"robot_failure": {"robot_0": 1.0}}, "faults: unknown keys ['robot_failure']"),
        ({"robot_failures": {"robot_9": 1.0}}, "faults.robot_failures.robot_9: unknown agent"),
        ({"robot_failures": {"robot_0": -1.0}}, "faults.robot_failures.robot_0: a time must be >= 0"),
        ({"robot_failures": {"robot_0": "soon"}}, "faults.robot_failures.robot_0: expected a number"),
        ({"robot_failures": {"robot_0": float("nan")}}, "faults.robot_failures.robot_0: must be finite"),
        ({"robot_failures": [1.0]}, "faults.robot_failures: expected a mapping"),
        ({"sensor": {"robot_0": {"dropout_rate": 1.5}}}, "faults.sensor.robot_0.dropout_rate: must be in [0, 1]"),
        ({"sensor": {"robot_0": {"dropout_rate": -0.1}}}, "faults.sensor.robot_0.dropout_rate: must be in [0, 1]"),
        ({"sensor": {"robot_0": {"dropout": 0.1}}}, "faults.sensor.robot_0: unknown keys ['dropout']"),
        ({"sensor": {"robot_0": {"t_start": -2}}}, "faults.sensor.robot_0.t_start: a time must be >= 0"),
        ({"sensor": {"robot_0": {"t_start": 5, "t_end": 5}}}, "faults.sensor.robot_0.t_end: must be > t_start"),
        ({"sensor": {"robot_0": {"stuck_sector_deg": [120, 90]}}}, "faults.sensor.robot_0.stuck_sector_deg: need from <= to"),
        ({"sensor": {"robot_0": {"stuck_sector_deg": [0, 400]}}}, "faults.sensor.robot_0.stuck_sector_deg: need from <= to"),
        ({"sensor": {"robot_0": {"stuck_sector_deg": 90}}}, "faults.sensor.robot_0.stuck_sector_deg: expected [from_deg, to_deg]"),
        ({"sensor": {"robot_0": {"stuck_value_m": -1}}}, "faults.sensor.robot_0.stuck_value_m: must be >= 0"),
        ({"sensor": {"robot_0": [{"dropout_rate": 0.1}, {"dropout_rate": 2}]}}, "faults.sensor.robot_0[1].dropout_rate"),
        ({"sensor": {"robot_0": 0.3}}, "faults.sensor.robot_0: expected a mapping"),
        ({"wheel_slip": {"robot_1": {"wheel": "front", "slip_factor": 0.5}}}, "faults.wheel_slip.robot_1.wheel: must be one of"),
        ({"wheel_slip": {"robot_1": {"slip_factor": 1.0}}}, "faults.wheel_slip.robot_1.slip_factor: must be in [0, 1)"),
        ({"wheel_slip": {"robot_1": {"slip_factor": True}}}, "faults.wheel_slip.robot_1.slip_factor: expected a number"),
        ({"wheel_slip": {"robot_1": {"wheel": "left"}}}, "faults.wheel_slip.robot_1.slip_factor: missing"),
        ({"wheel_slip": {"robot_7": {"slip_factor": 0.2}}}, "faults.wheel_slip.robot_7: unknown agent"),
    ],
)
def test_bad_configs_are_refused_naming_the_field(cfg: dict, field: str) -> None:
    with pytest.raises(SimInputError) as err:
        FaultSchedule.from_config(cfg, AGENTS)
    assert field in str(err.value)


def test_source_prefixes_the_message_and_non_mapping_is_refused() -> None:
    with pytest.raises(SimInputError, match=r"^run.yaml: faults.sensor.robot_0.dropout_rate"):
        FaultSchedule.from_config({"sensor": {"robot_0": {"dropout_rate": 3}}}, AGENTS, source="run.yaml: faults")
    with pytest.raises(SimInputError, match="faults: expected a mapping, got list"):
        FaultSchedule.from_config([], AGENTS)


@pytest.mark.parametrize("cfg", [None, {}])
def test_no_faults_is_the_identity(cfg: dict | None) -> None:
    sched = FaultSchedule.from_config(cfg, AGENTS)
    assert sched.empty
    ranges, intensity = _scan()
    rng = np.random.default_rng(0)
    state = rng.bit_generator.state
    out_r, out_i = sched.apply_scan("robot_0", 50.0, ranges, intensity, rng)
    assert out_r is ranges and out_i is intensity
    assert rng.bit_generator.state == state  # nothing drawn
    assert sched.encoder_increments("robot_0", 50.0, 0.25, -0.5) == (0.25, -0.5)
    assert not sched.failed("robot_0", 1e6)
    assert sched.events(1e6) == []


def test_robot_fails_exactly_at_its_time() -> None:
    sched = FaultSchedule.from_config({"robot_failures": {"robot_1": 30.0}}, AGENTS)
    assert not sched.failed("robot_1", 29.8)
    assert not sched.failed("robot_1", 30.0 - 1e-6)
    assert sched.failed("robot_1", 30.0)
    assert sched.failed("robot_1", 30.2)
    # 150 steps of 0.2 s summed in floats land a hair below 30 s: still the failing step.
    t = 0.0
    steps_alive = 0
    while not sched.failed("robot_1", t):
        t += 0.2
        steps_alive += 1
    assert steps_alive == 150
    assert abs(t - 30.0) < 1e-9
    assert not any(sched.failed("robot_0", k * 0.2) for k in range(1000))


def test_dropout_rate_gives_that_fraction_of_extra_zeros() -> None:
    sched = FaultSchedule.from_config({"sensor": {"robot_0": {"t_start": 20.0, "dropout_rate": 0.3}}}, AGENTS)
    rng = np.random.default_rng(7)
    ranges, intensity = _scan()
    ranges[::2] = 0.0  # half the beams see nothing already: they must not count
    intensity[::2] = 0.0
    before = (ranges.copy(), intensity.copy())
    returns = ranges != 0.0
    extra_zeros = 0
    for _ in range(200):
        out_r, out_i = sched.apply_scan("robot_0", 25.0, ranges, intensity, rng)
        assert out_r.dtype == np.float32 and out_i.dtype == np.float32
        assert np.all(out_r[~returns] == 0.0)
        assert np.all((out_r == 0.0) == (out_i == 0.0))  # a dropout has no intensity either
        assert np.all(out_r[out_r != 0.0] == 2.0)  # survivors untouched
        extra_zeros += int(np.count_nonzero(out_r[returns] == 0.0))
    fraction = extra_zeros / (200 * returns.sum())
    assert 0.27 <= fraction <= 0.33
    # binomial: n = 36000, std 0.0024; 4 sigma
    assert abs(fraction - 0.3) < 0.01
    np.testing.assert_array_equal(ranges, before[0])  # inputs untouched
    np.testing.assert_array_equal(intensity, before[1])
    # before the window: identity, nothing drawn
    state = rng.bit_generator.state
    out_r, _ = sched.apply_scan("robot_0", 19.9, ranges, intensity, rng)
    assert out_r is ranges and rng.bit_generator.state == state
    # another robot is not affected
    assert sched.apply_scan("robot_1", 25.0, ranges, intensity, rng)[0] is ranges


def test_same_seed_same_dropouts() -> None:
    sched = FaultSchedule.from_config({"sensor": {"robot_0": {"dropout_rate": 0.5}}}, AGENTS)
    ranges, intensity = _scan()
    a = sched.apply_scan("robot_0", 1.0, ranges, intensity, np.random.default_rng(3))[0]
    b = sched.apply_scan("robot_0", 1.0, ranges, intensity, np.random.default_rng(3))[0]
    c = sched.apply_scan("robot_0", 1.0, ranges, intensity, np.random.default_rng(4))[0]
    np.testing.assert_array_equal(a, b)
    assert np.count_nonzero(a != c) > 100


def test_stuck_sector_reads_the_stuck_value_on_exactly_those_beams() -> None:
    cfg = {"sensor": {"robot_0": {"t_start": 20.0, "t_end": 40.0, "dropout_rate": 0.3,
                                  "stuck_sector_deg": [90, 120], "stuck_value_m": 0.0}}}
    sched = FaultSchedule.from_config(cfg, AGENTS)
    ranges, intensity = _scan()
    rng = np.random.default_rng(1)
    out_r, out_i = sched.apply_scan("robot_0", 20.0, ranges, intensity, rng)
    stuck = np.arange(90, 121)  # 1-degree beams, both ends included: 31 beams
    assert np.all(out_r[stuck] == 0.0) and np.all(out_i[stuck] == 0.0)
    others = np.setdiff1d(np.arange(360), stuck)
    # outside the sector only dropouts (0.0) or the true value
    assert set(np.unique(out_r[others]).tolist()) == {0.0, 2.0}
    assert sched.apply_scan("robot_0", 40.0, ranges, intensity, rng)[0] is ranges  # t_end excluded

    cfg = {"sensor": {"robot_0": {"stuck_sector_deg": [350, 370], "stuck_value_m": 5.5}}}
    out_r, out_i = FaultSchedule.from_config(cfg, AGENTS).apply_scan("robot_0", 0.0, ranges, intensity, rng)
    stuck = np.r_[350:360, 0:11]  # wraps through the forward beam: 21 beams
    assert np.all(out_r[stuck] == np.float32(5.5))
    assert np.all(out_i[stuck] == 100.0)  # a non-zero stuck value keeps its intensity
    assert np.count_nonzero(out_r == np.float32(5.5)) == 21
    assert np.all(np.delete(out_r, stuck) == 2.0)


def test_stuck_sector_uses_the_given_beam_bearings() -> None:
    angles = np.radians(-180.0 + np.arange(360.0))  # beam 0 points backwards
    cfg = {"sensor": {"robot_0": {"stuck_sector_deg": [-10, 10]}}}
    sched = FaultSchedule.from_config(cfg, AGENTS, scan_angles_rad=angles)
    ranges, intensity = _scan()
    out_r, _ = sched.apply_scan("robot_0", 0.0, ranges, intensity, np.random.default_rng(0))
    np.testing.assert_array_equal(np.flatnonzero(out_r == 0.0), np.arange(170, 191))
    with pytest.raises(SimInputError, match="180 beams, scan_angles_rad has 360"):
        sched.apply_scan("robot_0", 0.0, *_scan(180), np.random.default_rng(0))
    with pytest.raises(SimInputError, match="must be 1-D and of equal shape"):
        sched.apply_scan("robot_0", 0.0, ranges, intensity[:10], np.random.default_rng(0))


def test_wheel_slip_only_in_its_window_and_only_on_that_wheel() -> None:
    cfg = {"wheel_slip": {"robot_1": {"t_start": 15, "t_end": 25, "wheel": "left", "slip_factor": 0.5}}}
    sched = FaultSchedule.from_config(cfg, AGENTS)
    d_l, d_r = 0.125, 0.25
    assert sched.encoder_increments("robot_1", 14.99, d_l, d_r) == (d_l, d_r)
    for t in (15.0, 20.0, 24.99):
        assert sched.encoder_increments("robot_1", t, d_l, d_r) == pytest.approx((0.25, 0.25), abs=1e-15)
    assert sched.encoder_increments("robot_1", 20.0, -d_l, -d_r) == pytest.approx((-0.25, -0.25), abs=1e-15)
    assert sched.encoder_increments("robot_1", 25.0, d_l, d_r) == (d_l, d_r)
    assert sched.encoder_increments("robot_0", 20.0, d_l, d_r) == (d_l, d_r)
    # the summed encoder travel over the window: ground travel x 1 / (1 - 0.2)
    both = FaultSchedule.from_config({"wheel_slip": {"robot_0": {"wheel": "both", "slip_factor": 0.2}}}, AGENTS)
    totals = np.sum([both.encoder_increments("robot_0", k * 0.01, 0.01, 0.02) for k in range(100)], axis=0)
    np.testing.assert_allclose(totals, [1.0 / 0.8, 2.0 / 0.8], rtol=1e-12)


def test_events_report_each_transition_once() -> None:
    sched = FaultSchedule.from_config(yaml.safe_load(DOC_EXAMPLE)["faults"], AGENTS)
    seen = []
    t = 0.0
    for _ in range(200):  # 40 s at 0.2 s, accumulated in floats
        seen += [(round(t, 6), line) for line in sched.events(t)]
        t += 0.2
    assert [s[0] for s in seen] == [15.0, 20.0, 25.0, 30.0]
    assert seen[0][1] == "t=15.000 s robot_1: wheel slip starts (left wheel, slip_factor 0.5)"
    assert seen[1][1] == "t=20.000 s robot_0: sensor fault starts (dropout_rate 0.3, stuck sector [90, 120] deg at 0 m)"
    assert seen[2][1] == "t=25.000 s robot_1: wheel slip ends"
    assert seen[3][1] == "t=30.000 s robot_1: failed"
    assert sched.events(40.0, t_prev=0.0) == [line for _, line in seen]
    sched.reset_events()
    assert len(sched.events(100.0)) == 4


def test_faults_cost_little_when_absent() -> None:
    """Not a timing: the empty schedule returns before touching the arrays."""
    sched = FaultSchedule.none(AGENTS)
    bad_shapes = (np.zeros(3), np.zeros(5))  # would raise if they were looked at
    assert sched.apply_scan("robot_0", 0.0, *bad_shapes, None)[0] is bad_shapes[0]
    assert math.isnan(sched.encoder_increments("robot_0", 0.0, math.nan, 1.0)[0])
