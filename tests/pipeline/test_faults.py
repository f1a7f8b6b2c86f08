"""A CSLAM run under faults: a robot fails, the link loses maps, a worker dies, a sensor degrades."""

import json
import os
import signal

import numpy as np
import pytest

from cslam.runner import RunConfig, evaluate, load_run_config, simulate

BASE = dict(world="lab", robots=2, particles=10, ann="none", kinematic=True, merge_every_s=5.0, seed=5)


def _finite_everywhere(obj) -> bool:
    if isinstance(obj, dict):
        return all(_finite_everywhere(v) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return all(_finite_everywhere(v) for v in obj)
    if isinstance(obj, float):
        return np.isfinite(obj)
    return True


def test_robot_failure_keeps_its_map_in_the_merge():
    cfg = RunConfig(**BASE, steps=150, workers="local", faults={"robot_failures": {"robot_1": 12.0}})
    data = simulate(cfg, progress=False)
    m = evaluate(data)
    r1 = m["robots"]["robot_1"]
    # robot_1 read scans until it failed at 12 s (0.2 s per scan), robot_0 to the end.
    assert 55 <= r1["scans_read"] <= 61
    assert m["robots"]["robot_0"]["scans_read"] == 150
    assert m["run"]["sim_time_s"] == pytest.approx(30.0, abs=0.3)
    # The merges after the failure still hold robot_1's last map.
    late = [rec for rec in data.result.merges if rec.t > 12.0]
    assert late and all("robot_1" in [t.name for t in rec.result.transforms] for rec in late)
    assert "robot_1" in m["merged"]["transforms"]


def test_lossy_link_makes_merges_late_not_wrong():
    cfg = RunConfig(**BASE, steps=150, workers="local", link={"drop_rate": 0.5, "delay_s": 2.0})
    m = evaluate(simulate(cfg, progress=False))
    link = m["run"]["link"]
    assert link["sent"] >= 5 and link["lost"] >= 1
    assert link["sent"] == link["lost"] + link["delivered"] + link["in_flight"]
    tr = m["merged"]["transforms"]["robot_1"]
    if tr["accepted"]:  # a merge made from late maps is still right
        assert tr["trans_err_m"] < 0.15 and tr["rot_err_deg"] < 2.0


def test_out_of_range_link_never_merges():
    cfg = RunConfig(**BASE, steps=100, workers="local", link={"range_m": 0.01})
    m = evaluate(simulate(cfg, progress=False))
    assert m["run"]["link"]["delivered"] == 0
    assert m["merged"].get("n_accepted", 0) == 0  # robot_1's map never reached the merger


def test_degraded_sensor_and_wheel_slip_keep_the_filter_going():
    faults = {
        "sensor": {"robot_0": {"t_start": 5.0, "dropout_rate": 0.5, "stuck_sector_deg": [0, 60], "stuck_value_m": 0.0}},
        "wheel_slip": {"robot_0": {"t_start": 5.0, "t_end": 15.0, "wheel": "left", "slip_factor": 0.3}},
    }
    data = simulate(RunConfig(**BASE, steps=120, workers="local", faults=faults), progress=False)
    m = evaluate(data)
    r0 = m["robots"]["robot_0"]
    assert r0["scans_processed"] > 20
    assert _finite_everywhere(r0)
    assert np.isfinite(data.result.robots["robot_0"].poses).all()
    # SLAM still tracks the robot far better than its slipping odometry does.
    assert r0["ate_rmse_m"] < r0["odom_ate_rmse_m"]
    assert r0["map_err_mean_m"] < 0.10


def test_dead_worker_is_reported_and_the_run_finishes():
    killed = []

    def kill_robot_1(rec, pipeline):
        if not killed:
            proc = pipeline.slam["robot_1"].process
            os.kill(proc.pid, signal.SIGKILL)
            proc.join(5)
            killed.append(proc.pid)

    cfg = RunConfig(**BASE, steps=80, workers="process")
    data = simulate(cfg, progress=False, on_merge=kill_robot_1)
    m = evaluate(data)
    assert killed
    assert "robot_1" in m["run"]["failed_workers"]
    assert "died" in m["run"]["failed_workers"]["robot_1"]
    assert m["robots"]["robot_0"]["scans_read"] == 80  # the other robot carried on
    assert "failed" in m["robots"]["robot_1"]


def test_run_config_file_rejects_unknown_keys(tmp_path):
    p = tmp_path / "run.yaml"
    p.write_text("world: lab\nparticels: 30\n")
    with pytest.raises(ValueError, match="run.yaml: unknown key.*particels"):
        load_run_config(p)
    p.write_text("world: lab\nrobots: two\n")
    with pytest.raises(ValueError, match="run.yaml: robots: expected int"):
        load_run_config(p)
    p.write_text("faults:\n  robot_failures: {robot_9: 3.0}\n")
    cfg = load_run_config(p, steps=3, particles=5, ann="none", workers="local")
    with pytest.raises(ValueError, match="robot_9"):
        simulate(cfg, progress=False)


TIMING_KEYS = ("slam_cpu_s", "ms_per_processed_scan")


def _without_timing(d):
    return {a: {k: v for k, v in r.items() if k not in TIMING_KEYS} for a, r in d.items()}


def test_same_seed_same_run_bit_for_bit():
    def once():
        d = simulate(RunConfig(**BASE, steps=60, workers="local"), progress=False)
        return d.result.robots["robot_0"].poses, d.result.robots["robot_1"].map.log_odds, evaluate(d)

    a, b = once(), once()
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    dump = lambda x: json.dumps(x, sort_keys=True, default=str)  # noqa: E731
    assert dump(_without_timing(a[2]["robots"])) == dump(_without_timing(b[2]["robots"]))
    assert dump(a[2]["merged"]) == dump(b[2]["merged"])
