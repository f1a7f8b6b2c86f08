"""The PettingZoo env, its follower, renderer, recorder and conformance checks."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
from gymnasium import spaces
from pettingzoo.test import parallel_api_test

from sim.env import DEFAULT_CFG, parallel_env
from sim.errors import SimInputError
from sim.follower import PurePursuit
from sim.render import beam_hit_points, render_topdown
from sim.testing import check_observations_in_spaces, check_seed_determinism, check_spaces_are_cached

CONFIGS = {
    "1robot-kinematic": dict(num_robots=1, kinematic=True),
    "3robots-kinematic-noisefree": dict(num_robots=3, kinematic=True, noise=False),
    "2robots-dynamic": dict(num_robots=2, kinematic=False),
    "2robots-dynamic-noisefree-nodistortion": dict(num_robots=2, noise=False, motion_distortion=False),
    "waffle-kinematic": dict(num_robots=2, kinematic=True, robot="turtlebot3_waffle"),
    "1robot-dynamic-12-ray-batches": dict(num_robots=1, ray_batches=12),
}


@pytest.fixture
def make():
    envs = []

    def _make(**kw):
        env = parallel_env(**kw)
        envs.append(env)
        return env

    yield _make
    for env in envs:
        env.close()


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


@pytest.mark.parametrize("name", list(CONFIGS))
def test_parallel_api_and_spaces(make, name):
    env = make(seed=1, **CONFIGS[name])
    parallel_api_test(env, num_cycles=8)
    check_spaces_are_cached(env)
    n_run = check_observations_in_spaces(env, steps=8, seed=2)
    assert n_run == 8


def test_spaces_follow_the_model_and_profile(make):
    burger = make(num_robots=1, kinematic=True)
    waffle = make(num_robots=1, kinematic=True, robot="turtlebot3_waffle")
    for env in (burger, waffle):
        act = env.action_space("robot_0")
        d = env.robot_desc
        np.testing.assert_allclose(act.high, [d.v_max_mps, d.w_max_radps], rtol=1e-6)
        np.testing.assert_allclose(act.low, [-d.v_max_mps, -d.w_max_radps], rtol=1e-6)
        obs_space = env.observation_space("robot_0")
        assert obs_space["scan"].shape == (360,) and obs_space["scan"].high.max() == pytest.approx(3.5)
        assert env.scan_angles_rad.shape == (360,)
        assert np.diff(env.scan_angles_rad) == pytest.approx(np.deg2rad(1.0))
    assert waffle.robot_desc.wheel_separation_m == pytest.approx(0.287, abs=1e-3)
    assert burger.robot_desc.wheel_separation_m == pytest.approx(0.160, abs=1e-3)


def test_same_seed_same_100_steps_kinematic_noisy():
    check_seed_determinism(lambda: parallel_env(num_robots=2, kinematic=True), seed=7, steps=100)


def test_same_seed_same_rollout_dynamic():
    check_seed_determinism(lambda: parallel_env(num_robots=2), seed=3, steps=15)


@pytest.mark.slow
def test_same_seed_same_100_steps_dynamic_3_robots():
    check_seed_determinism(lambda: parallel_env(num_robots=3), seed=3, steps=100)


def test_reset_with_seed_replays_after_other_episodes(make):
    env = make(num_robots=2, kinematic=True)
    a = env.action_space("robot_0").high * 0.7
    obs1, _ = env.reset(seed=5)
    s1 = [env.step({ag: a for ag in env.agents})[0]["robot_0"]["scan"] for _ in range(3)]
    env.reset(seed=99)
    env.step({ag: a for ag in env.agents})
    obs2, _ = env.reset(seed=5)
    s2 = [env.step({ag: a for ag in env.agents})[0]["robot_0"]["scan"] for _ in range(3)]
    np.testing.assert_array_equal(obs1["robot_0"]["scan"], obs2["robot_0"]["scan"])
    for x, y in zip(s1, s2):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("bad, msg", [
    ({"robot_0": [np.nan, 0.0]}, "robot_0"),
    ({"robot_1": [0.1, np.inf]}, "robot_1"),
    ({"robot_0": [0.1, 0.0, 0.0]}, "shape"),
    ({"robot_0": "fast"}, "robot_0"),
    ({"robot_7": [0.1, 0.0]}, "robot_7"),
])
def test_bad_actions_raise_naming_the_agent(make, bad, msg):
    env = make(num_robots=2, kinematic=True, noise=False)
    env.reset(seed=0)
    with pytest.raises(SimInputError, match=msg):
        env.step(bad)


def test_bad_config_raises(make):
    with pytest.raises(SimInputError, match="unknown cfg keys.*wheel_size"):
        parallel_env(num_robots=1, wheel_size=3)
    with pytest.raises(SimInputError, match="render_mode"):
        parallel_env(num_robots=1, render_mode="video")
    with pytest.raises(SimInputError, match="odom_noise"):
        parallel_env(num_robots=1, odom_noise={"slip": 1.0})
    with pytest.raises(ValueError):
        parallel_env(num_robots=9)  # lab has 4 spawns
    for bad in (0, 49, 2.5):
        with pytest.raises(SimInputError, match="ray_batches"):
            parallel_env(num_robots=1, ray_batches=bad)
    env = make(num_robots=1)
    with pytest.raises(SimInputError, match="robot_3"):
        env.action_space("robot_3")
    assert "max_steps" in DEFAULT_CFG


def test_human_mode_needs_a_display(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    with pytest.raises(SimInputError, match="DISPLAY"):
        parallel_env(num_robots=1, render_mode="human")


def test_actions_are_clipped_to_the_limits(make):
    env = make(num_robots=1, kinematic=True, noise=False, odom_noise=None)
    env.reset(seed=0)
    start = env.routes["robot_0"][0]
    for _ in range(10):  # 2 s at a commanded 10 m/s
        _, _, _, _, infos = env.step({"robot_0": np.array([10.0, 0.0])})
    travelled = np.linalg.norm(infos["robot_0"]["pose"][:2] - start)
    v_max = env.robot_desc.v_max_mps
    assert travelled <= v_max * 2.0 + 1e-6
    assert travelled >= 0.8 * v_max * 2.0  # acceleration limit costs a little


def test_noise_free_odometry_tracks_truth_and_infos_have_time(make):
    env = make(num_robots=1, kinematic=True, noise=False, odom_noise=None)
    obs, infos = env.reset(seed=0)
    spawn = infos["robot_0"]["pose"].copy()
    np.testing.assert_allclose(obs["robot_0"]["odom"], 0.0, atol=1e-6)
    for k in range(15):
        obs, _, _, _, infos = env.step({"robot_0": np.array([0.2, 0.4])})
    assert infos["robot_0"]["t"] == pytest.approx(15 * 0.2)
    # odometry is in the frame of the spawn pose
    x, y, th = spawn
    c, s = np.cos(th), np.sin(th)
    ox, oy, oth = obs["robot_0"]["odom"].astype(np.float64)
    pred = np.array([x + c * ox - s * oy, y + s * ox + c * oy])
    assert np.linalg.norm(pred - infos["robot_0"]["pose"][:2]) < 0.01
    assert abs(_wrap(th + oth - infos["robot_0"]["pose"][2])) < np.deg2rad(0.5)


def test_debug_truth_and_noise_free_scans(make):
    env = make(num_robots=1, kinematic=True, noise=False, debug_truth=True)
    obs, infos = env.reset(seed=0)
    true = infos["robot_0"]["true_ranges_m"]
    scan = obs["robot_0"]["scan"]
    inside = (true >= 0.12) & (true <= 3.5)
    assert inside.sum() > 100  # the lab is small: most beams hit something
    assert np.max(np.abs(scan[inside] - true[inside])) <= 0.0015
    assert np.all(scan[true > 3.5] == 0.0)
    plain = make(num_robots=1, kinematic=True)
    _, infos2 = plain.reset(seed=0)
    assert "true_ranges_m" not in infos2["robot_0"] and "debiased_m" not in infos2["robot_0"]
    noisy = make(num_robots=1, kinematic=True, debug_truth=True)
    obs3, infos3 = noisy.reset(seed=0)
    t3, s3 = infos3["robot_0"]["true_ranges_m"], obs3["robot_0"]["scan"]
    both = (s3 > 0) & (t3 > 0.5) & (t3 < 3.0)
    err = np.abs(s3[both] - t3[both])
    assert 0.001 < np.median(err) < 0.15  # noisy, but within the datasheet's scale


def test_motion_distortion_only_when_moving(make):
    kw = dict(num_robots=1, noise=False, kinematic=True, kinematic_substeps=8)
    on, off = make(motion_distortion=True, **kw), make(motion_distortion=False, **kw)
    still = {"robot_0": np.zeros(2, np.float32)}
    for env in (on, off):
        env.reset(seed=0)
    a, b = on.step(still)[0]["robot_0"]["scan"], off.step(still)[0]["robot_0"]["scan"]
    np.testing.assert_allclose(a, b, atol=1e-6)
    spin = {"robot_0": np.array([0.0, 2.84], np.float32)}
    for _ in range(3):
        a, b = on.step(spin)[0]["robot_0"]["scan"], off.step(spin)[0]["robot_0"]["scan"]
    both = (a > 0) & (b > 0)
    assert np.max(np.abs(a[both] - b[both])) > 0.05  # beams taken at other headings


def test_one_ray_batch_equals_no_distortion(make):
    kw = dict(num_robots=1, noise=False, odom_noise=None)
    one, flat = make(ray_batches=1, **kw), make(motion_distortion=False, **kw)
    spin = {"robot_0": np.array([0.1, 2.0], np.float32)}
    for env in (one, flat):
        env.reset(seed=0)
    for _ in range(3):
        a, b = one.step(spin)[0]["robot_0"]["scan"], flat.step(spin)[0]["robot_0"]["scan"]
        np.testing.assert_array_equal(a, b)


def test_max_steps_truncates_and_removes_agents(make):
    env = make(num_robots=2, kinematic=True, noise=False, max_steps=3)
    env.reset(seed=0)
    for k in range(3):
        assert env.agents == ["robot_0", "robot_1"]
        _, _, term, trunc, _ = env.step({a: np.zeros(2) for a in env.agents})
    assert trunc == {"robot_0": True, "robot_1": True} and not any(term.values())
    assert env.agents == []
    with pytest.raises(SimInputError, match="robot_0.*done"):
        env.step({"robot_0": np.zeros(2)})


def test_collision_is_reported_and_terminates_when_asked(make):
    # robot_0 starts at (0.6, 0.6) facing +x; robot_3 at (2.5, 0.6) facing +x: drive robot_0 into the wall
    # behind it (x = 0), reversing.
    env = make(num_robots=2, kinematic=True, noise=False, terminate_on_collision=True)
    env.reset(seed=0)
    seen = None
    for k in range(40):  # up to 8 s at 0.22 m/s backwards: 0.6 m to the wall
        obs, _, term, trunc, infos = env.step({a: np.array([-0.22, 0.0]) if a == "robot_0" else np.zeros(2)
                                              for a in env.agents})
        if term.get("robot_0"):
            seen = infos["robot_0"]
            break
        assert not infos["robot_0"]["collision"]
    assert seen is not None and seen["collision"]
    assert 0.0 < seen["pose"][0] < 0.25  # within a footprint of the wall at x = 0.05
    assert env.agents == ["robot_1"]
    # the other robot goes on
    _, _, term, _, infos = env.step({"robot_1": np.zeros(2)})
    assert list(infos) == ["robot_1"] and not term["robot_1"]


def test_rgb_render_shape_and_content(make):
    env = make(num_robots=2, kinematic=True, render_mode="rgb_array", render_px_per_m=40.0)
    _, infos = env.reset(seed=0)
    img = env.render()
    xmin, ymin, xmax, ymax = env.world_spec.bounds
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    assert img.shape[1] == pytest.approx((xmax - xmin + 0.5) * 40, abs=1)
    assert img.shape[0] == pytest.approx((ymax - ymin + 0.5) * 40, abs=1)
    # the robot's disc sits at its pose (y flipped); the middle of the last box is dark
    x, y = infos["robot_1"]["pose"][:2]
    col, row = int(round((x - xmin + 0.25) * 40)), int(round((ymax + 0.25 - y) * 40))
    assert tuple(img[row + 2, col + 2]) == (214, 39, 40)
    box = env.world_spec.boxes[-1]
    col, row = int(round((box.x - xmin + 0.25) * 40)), int(round((ymax + 0.25 - box.y) * 40))
    assert img[row, col].max() < 100
    assert parallel_env(num_robots=1).render() is None


def test_render_topdown_draws_beam_hits():
    from sim.worlds import load_world

    spec = load_world("lab", num_robots=1)
    pose = np.array([1.0, 1.0, 0.0])
    angles = np.deg2rad(np.arange(360.0))
    ranges = np.zeros(360)
    ranges[0] = 1.0  # one return, 1 m straight ahead
    hits = beam_hit_points(pose, (0.0, 0.0, 0.18, 0.0), angles, ranges)
    np.testing.assert_allclose(hits, [[2.0, 1.0]], atol=1e-9)
    img = render_topdown(spec, robot_poses=pose[None], beam_hits=[hits], px_per_m=50, margin_m=0.0)
    col, row = int(round((2.0 - spec.bounds[0]) * 50)), int(round((spec.bounds[3] - 1.0) * 50))
    assert tuple(img[row, col]) == (31, 119, 180)
    with pytest.raises(ValueError, match="px_per_m"):
        render_topdown(spec, px_per_m=0)


def test_recording_round_trip(make, tmp_path):
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    from sim.record import Recorder, ScanFormat

    env = make(num_robots=2, kinematic=True)
    obs, infos = env.reset(seed=4)
    fmt = ScanFormat.lds01(env.robot_desc.laser_offset)
    scans, odoms, truths = [], [], []
    with Recorder(tmp_path, env.possible_agents, fmt) as rec:
        for k in range(5):
            obs, _, _, _, infos = env.step({a: np.array([0.2, 0.3]) for a in env.agents})
            for a in env.agents:
                rec.add(a, infos[a]["t"], obs[a]["scan"], obs[a]["intensity"], obs[a]["odom"], infos[a]["pose"],
                        scan_t=infos[a]["t"] - 0.2)
            scans.append(obs["robot_1"]["scan"])
            odoms.append(obs["robot_1"]["odom"])
            truths.append(infos["robot_1"]["pose"])
    ts = get_typestore(Stores.ROS2_HUMBLE)
    got = {"/scan": [], "/odom": [], "/ground_truth": [], "/tf": [], "/tf_static": []}
    with Reader(tmp_path / "robot_1_bag") as reader:
        for conn, stamp, raw in reader.messages():
            got[conn.topic].append((stamp, ts.deserialize_cdr(raw, conn.msgtype)))
    assert len(got["/scan"]) == 5 and len(got["/odom"]) == 5 and len(got["/tf_static"]) == 1
    stamp, scan = got["/scan"][2]
    assert stamp == int(round((3 * 0.2 - 0.2) * 1e9))
    assert scan.header.frame_id == "base_scan"
    assert scan.angle_min == 0.0 and scan.angle_increment == pytest.approx(np.deg2rad(1.0))
    assert scan.range_min == pytest.approx(0.12) and scan.range_max == pytest.approx(3.5)
    assert scan.scan_time == pytest.approx(0.2) and scan.time_increment == pytest.approx(0.2 / 360)
    np.testing.assert_array_equal(scan.ranges, scans[2])
    odom = got["/odom"][4][1]
    assert odom.header.frame_id == "odom" and odom.child_frame_id == "base_footprint"
    assert odom.pose.pose.position.x == pytest.approx(float(odoms[4][0]), abs=1e-6)
    gt = got["/ground_truth"][4][1]
    assert gt.pose.position.y == pytest.approx(truths[4][1], abs=1e-9)
    assert 2 * np.arctan2(gt.pose.orientation.z, gt.pose.orientation.w) == pytest.approx(truths[4][2], abs=1e-9)
    tf_static = got["/tf_static"][0][1].transforms[0]
    assert (tf_static.header.frame_id, tf_static.child_frame_id) == ("base_footprint", "base_scan")
    assert tf_static.transform.translation.z == pytest.approx(env.robot_desc.laser_offset[2])

    # CARMEN: parse it back with a few lines
    params, lasers, odom_lines = {}, [], []
    for line in (tmp_path / "robot_1.log").read_text().splitlines():
        tok = line.split()
        if not tok or tok[0].startswith("#"):
            continue
        if tok[0] == "PARAM":
            params[tok[1]] = float(tok[2])
        elif tok[0] == "ROBOTLASER1":
            n = int(tok[8])
            lasers.append((float(tok[2]), float(tok[4]), float(tok[5]), np.array(tok[9:9 + n], float),
                           np.array(tok[10 + n + int(tok[9 + n]) + 3:10 + n + int(tok[9 + n]) + 6], float)))
        elif tok[0] == "ODOM":
            odom_lines.append(np.array(tok[1:4], float))
    assert params["robot_front_laser_max"] == 3.5 and params["robot_front_laser_min"] == 0.12
    assert len(lasers) == 5 and len(odom_lines) == 5
    start, res, max_r, ranges, robot_pose = lasers[3]
    assert start == 0.0 and res == pytest.approx(np.deg2rad(1.0), abs=1e-6) and max_r == 3.5
    assert ranges.shape == (360,)
    np.testing.assert_allclose(ranges, scans[3], atol=5e-4)
    np.testing.assert_allclose(robot_pose, odoms[3], atol=1e-5)
    np.testing.assert_allclose(odom_lines[3], odoms[3], atol=1e-5)


def test_recorder_rejects_bad_input(tmp_path):
    from sim.record import Recorder, ScanFormat

    rec = Recorder(tmp_path, ["robot_0"], ScanFormat.lds01(), bag=False)
    with pytest.raises(SimInputError, match="robot_9"):
        rec.add("robot_9", 0.0, np.zeros(360), np.zeros(360), np.zeros(3), np.zeros(3))
    with pytest.raises(SimInputError, match="shape"):
        rec.add("robot_0", 0.0, np.zeros(180), np.zeros(180), np.zeros(3), np.zeros(3))
    rec.close()
    Recorder(tmp_path / "b", ["robot_0"], ScanFormat.lds01()).close()
    with pytest.raises(SimInputError, match="already exists"):
        Recorder(tmp_path / "b", ["robot_0"], ScanFormat.lds01())


def test_follower_on_a_unicycle_closes_the_square():
    route = np.array([[0, 0], [2, 0], [2, 1.5], [0, 1.5], [0, 0]], float)
    pp = PurePursuit(route, lookahead_m=0.3, v_max=0.22, w_max=2.84, goal_tol_m=0.05)
    pose, dt, max_dev = np.zeros(3), 0.05, 0.0
    for _ in range(4000):
        v, w = pp.action(pose)
        assert abs(v) <= 0.22 + 1e-12 and abs(w) <= 2.84 + 1e-12
        if pp.done:
            break
        pose = pose + [v * dt * np.cos(pose[2]), v * dt * np.sin(pose[2]), w * dt]
        max_dev = max(max_dev, min(abs(pose[1]), abs(pose[1] - 1.5), abs(pose[0]), abs(pose[0] - 2)))
    assert pp.done and np.linalg.norm(pose[:2]) <= 0.05
    assert max_dev < 0.2  # stays near the square's sides
    # target behind: turn in place; done: stop
    pp2 = PurePursuit(route, 0.3, 0.22, 2.84, 0.05)
    v, w = pp2.action(np.array([0.0, 0.0, np.pi]))
    assert v == 0.0 and abs(w) == pytest.approx(2.84)
    assert pp.action(pose) == (0.0, 0.0)
    with pytest.raises(SimInputError, match="route"):
        PurePursuit(np.zeros((1, 2)), 0.3, 0.2, 1.0, 0.05)
    with pytest.raises(SimInputError, match="pose"):
        pp2.action(np.array([np.nan, 0.0, 0.0]))


def test_followers_meeting_head_on_keep_right_and_pass():
    a = PurePursuit(np.array([[0.0, 0.0], [4.0, 0.0]]), 0.3, 0.22, 2.84, 0.05)
    b = PurePursuit(np.array([[4.0, 0.0], [0.0, 0.0]]), 0.3, 0.22, 2.84, 0.05)
    pa, pb, dt, closest = np.array([0.0, 0.0, 0.0]), np.array([4.0, 0.0, np.pi]), 0.05, np.inf
    for _ in range(3000):
        va, wa = a.action(pa, pb[None, :2])
        vb, wb = b.action(pb, pa[None, :2])
        pa = pa + [va * dt * np.cos(pa[2]), va * dt * np.sin(pa[2]), wa * dt]
        pb = pb + [vb * dt * np.cos(pb[2]), vb * dt * np.sin(pb[2]), wb * dt]
        closest = min(closest, np.linalg.norm(pa[:2] - pb[:2]))
        if a.done and b.done:
            break
    assert a.done and b.done
    assert closest > 0.25  # two Burger footprints (2 x 0.105 m) never touch
    assert np.linalg.norm(pa[:2] - [4.0, 0.0]) <= 0.05 and np.linalg.norm(pb[:2]) <= 0.05


def test_follower_drives_the_lab_route_back_to_start(make):
    env = make(num_robots=1, noise=False, ray_batches=2)  # dynamic: wheels, contacts, acceleration limits
    _, infos = env.reset(seed=0)
    d = env.robot_desc
    route = env.routes["robot_0"]
    pp = PurePursuit(route, lookahead_m=0.3, v_max=d.v_max_mps, w_max=d.w_max_radps, goal_tol_m=0.05)
    far = 0.0
    for _ in range(1500):
        v, w = pp.action(infos["robot_0"]["pose"])
        if pp.done:
            break
        _, _, _, _, infos = env.step({"robot_0": np.array([v, w], np.float32)})
        assert not infos["robot_0"]["collision"]
        far = max(far, np.linalg.norm(infos["robot_0"]["pose"][:2] - route[0]))
    assert pp.done
    assert far > 3.0  # it did go round
    assert np.linalg.norm(infos["robot_0"]["pose"][:2] - route[0]) <= 0.3


class _BrokenEnv:
    """A minimal parallel env whose observation leaves its space at step 2."""

    possible_agents = ["a"]

    def __init__(self):
        self._obs = spaces.Box(0.0, 1.0, (2,), np.float32)
        self._act = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.agents = []

    def observation_space(self, agent):
        return self._obs

    def action_space(self, agent):
        return spaces.Box(-1.0, 1.0, (1,), np.float32)  # rebuilt every call

    def reset(self, seed=None, options=None):
        self.agents, self.k = ["a"], 0
        return {"a": np.zeros(2, np.float32)}, {"a": {}}

    def step(self, actions):
        self.k += 1
        o = np.full(2, 0.5 if self.k < 2 else 2.0, np.float32)
        return {"a": o}, {"a": 0.0}, {"a": False}, {"a": False}, {"a": {}}


def test_conformance_checks_catch_broken_envs():
    env = _BrokenEnv()
    with pytest.raises(AssertionError, match="step 2.*a"):
        check_observations_in_spaces(env, steps=5)
    with pytest.raises(AssertionError, match="action_space not cached"):
        check_spaces_are_cached(env)
    with pytest.raises(AssertionError, match="seed is ignored"):
        check_seed_determinism(_ConstEnv, seed=0, steps=3)


class _ConstEnv(_BrokenEnv):
    """Ignores its seed and its actions."""

    def action_space(self, agent):
        return self._act

    def step(self, actions):
        return {"a": np.zeros(2, np.float32)}, {"a": 0.0}, {"a": False}, {"a": False}, {"a": {}}

    def close(self):
        pass


def test_sim_demo_command_writes_its_outputs(tmp_path):
    from cslam.commands import sim_demo

    parser = argparse.ArgumentParser()
    sim_demo.add_arguments(parser)
    args = parser.parse_args(["--steps", "4", "--kinematic", "--record", "--out", str(tmp_path), "--seed", "1"])
    assert sim_demo.main(args) == 0
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["steps"] == 4 and metrics["sim_s"] == pytest.approx(0.8)
    assert metrics["real_time_factor"] > 0
    data = np.load(tmp_path / "scans.npz")
    assert data["robot_0/ranges"].shape == (5, 360) and data["robot_1/pose"].shape == (5, 3)
    assert (tmp_path / "topdown.png").stat().st_size > 1000
    from rosbags.rosbag2 import Reader

    with Reader(tmp_path / "robot_0_bag") as reader:
        stamps = [t for c, t, _ in reader.messages() if c.topic == "/scan"]
    assert stamps == [int(round(k * 0.2e9)) for k in range(4)]  # one turn per step, stamped at its first beam
    lines = (tmp_path / "robot_1.log").read_text().splitlines()
    assert sum(line.startswith("ROBOTLASER1 ") for line in lines) == 4


def test_bench_functions_report_positive_rates():
    from sim.bench import bench_bare_loop, bench_env

    env = bench_env((1,), sim_seconds=0.4, kinematic=True)
    bare = bench_bare_loop((1,), sim_seconds=0.4, kinematic=True)
    assert set(env) == {1} and set(bare) == {1}
    assert env[1] > 0 and bare[1] > 0


# ------------------------------------------------------------------ faults
_STRAIGHT = np.array([0.1, 0.0], np.float32)


def test_failed_robot_is_terminated_at_its_time_and_the_other_goes_on(make):
    env = make(num_robots=2, kinematic=True, noise=False, faults={"robot_failures": {"robot_1": 1.0}})
    env.reset(seed=0)
    for k in range(1, 5):  # t = 0.2 .. 0.8 s: both live
        _, _, term, _, infos = env.step({a: _STRAIGHT for a in env.agents})
        assert not any(term.values()) and env.agents == ["robot_0", "robot_1"], k
        assert "faults" not in infos["robot_1"]
    _, _, term, trunc, infos = env.step({a: _STRAIGHT for a in env.agents})  # t = 1.0 s
    assert term == {"robot_0": False, "robot_1": True} and not any(trunc.values())
    assert any("robot_1: failed" in line for line in infos["robot_1"]["faults"])
    assert env.agents == ["robot_0"]
    with pytest.raises(SimInputError, match="robot_1.*done"):
        env.step({"robot_1": _STRAIGHT})
    x0 = infos["robot_0"]["pose"][0]
    for _ in range(5):
        _, _, term, _, infos = env.step({"robot_0": _STRAIGHT})
    assert list(infos) == ["robot_0"] and not term["robot_0"]
    assert infos["robot_0"]["pose"][0] - x0 == pytest.approx(0.1 * 1.0, abs=0.005)  # 1 s more at 0.1 m/s


def test_stuck_sector_reads_its_value_from_its_start_time(make):
    faults = {"sensor": {"robot_0": {"t_start": 0.4, "stuck_sector_deg": [90, 120], "stuck_value_m": 1.234}}}
    env = make(num_robots=2, kinematic=True, faults=faults)
    obs, _ = env.reset(seed=0)
    sector = np.arange(90, 121)  # 1 degree beams, ends included
    assert not np.all(obs["robot_0"]["scan"][sector] == np.float32(1.234))
    env.step({a: np.zeros(2) for a in env.agents})  # t = 0.2: not yet
    obs, _, _, _, infos = env.step({a: np.zeros(2) for a in env.agents})  # t = 0.4
    scan = obs["robot_0"]["scan"]
    np.testing.assert_array_equal(scan[sector], np.float32(1.234))
    assert np.count_nonzero(scan == np.float32(1.234)) == sector.size  # no beam outside the sector
    assert not np.all(obs["robot_1"]["scan"][sector] == np.float32(1.234))  # the other robot is healthy
    assert any("sensor fault" in line for line in infos["robot_0"]["faults"]) and "faults" not in infos["robot_1"]


def test_dropout_rate_empties_that_share_of_returns(make):
    env = make(num_robots=1, kinematic=True, noise=False, faults={"sensor": {"robot_0": {"dropout_rate": 0.5}}})
    clean = make(num_robots=1, kinematic=True, noise=False)
    obs, _ = env.reset(seed=0)
    ref, _ = clean.reset(seed=0)
    returns = ref["robot_0"]["scan"] > 0
    kept = obs["robot_0"]["scan"][returns] > 0
    assert returns.sum() > 200 and 0.4 < kept.mean() < 0.6
    np.testing.assert_array_equal(obs["robot_0"]["scan"][returns][kept], ref["robot_0"]["scan"][returns][kept])
    assert np.all(obs["robot_0"]["intensity"][returns][~kept] == 0.0)


def test_wheel_slip_fools_odometry_only_in_its_window(make):
    faults = {"wheel_slip": {"robot_0": {"t_start": 1.0, "t_end": 2.0, "wheel": "both", "slip_factor": 0.5}}}
    env = make(num_robots=1, kinematic=True, noise=False, odom_noise=None, faults=faults)
    _, infos = env.reset(seed=0)
    spawn = infos["robot_0"]["pose"][:2].copy()
    err, true_d = {}, {}
    for k in range(1, 16):  # 3 s straight at 0.1 m/s
        obs, _, _, _, infos = env.step({"robot_0": _STRAIGHT})
        true_d[k] = float(np.linalg.norm(infos["robot_0"]["pose"][:2] - spawn))
        err[k] = float(np.linalg.norm(obs["robot_0"]["odom"][:2])) - true_d[k]
    assert abs(err[5]) < 0.002  # t = 1.0: exact so far
    # Slip factor 0.5 counts double: the odometry gains the window's travel.
    assert err[10] == pytest.approx(true_d[10] - true_d[5], abs=0.003)
    assert true_d[10] - true_d[5] > 0.09
    assert err[15] == pytest.approx(err[10], abs=0.002)  # no more drift after the window
    assert np.linalg.norm(infos["robot_0"]["pose"][:2] - spawn) == pytest.approx(true_d[15])
    assert true_d[15] == pytest.approx(0.1 * 3.0, abs=0.01)  # the robot's true motion is unchanged


def test_no_fault_runs_are_unchanged_by_the_fault_machinery(make):
    # A schedule whose faults lie beyond the run, or hit another robot, must not shift any random stream.
    far = {"robot_failures": {"robot_1": 1000.0}, "sensor": {"robot_0": {"t_start": 999.0, "dropout_rate": 0.5}},
           "wheel_slip": {"robot_1": {"t_start": 999.0, "slip_factor": 0.3}}}
    runs = []
    for faults in (None, far):
        env = make(num_robots=2, kinematic=True, faults=faults)
        obs, _ = env.reset(seed=11)
        trace = [obs]
        for _ in range(6):
            trace.append(env.step({a: np.array([0.15, 0.4]) for a in env.agents})[0])
        runs.append(trace)
    for a, b in zip(*runs):
        for agent in ("robot_0", "robot_1"):
            for key in ("scan", "intensity", "odom"):
                np.testing.assert_array_equal(a[agent][key], b[agent][key])


@pytest.mark.parametrize("faults, msg", [
    ({"sensor": {"robot_5": {"dropout_rate": 0.1}}}, r"faults\.sensor\.robot_5"),
    ({"sensor": {"robot_0": {"dropout_rate": 1.5}}}, r"faults\.sensor\.robot_0\.dropout_rate"),
    ({"wheel_slip": {"robot_1": {"wheel": "left"}}}, r"faults\.wheel_slip\.robot_1\.slip_factor"),
    ({"robot_failure": {"robot_0": 3.0}}, "unknown keys"),
])
def test_bad_faults_config_names_the_field(faults, msg):
    with pytest.raises(SimInputError, match=msg):
        parallel_env(num_robots=2, kinematic=True, faults=faults)


def test_kinematic_slices_between_substeps_follow_the_arc(make):
    # One substep per turn, 8 beam slices cast along its exact arc.
    kw = dict(num_robots=1, noise=False, odom_noise=None, kinematic=True, kinematic_substeps=1)
    on, off = make(ray_batches=8, **kw), make(motion_distortion=False, **kw)
    for env in (on, off):
        env.reset(seed=0)
    still = {"robot_0": np.zeros(2, np.float32)}
    np.testing.assert_array_equal(on.step(still)[0]["robot_0"]["scan"], off.step(still)[0]["robot_0"]["scan"])
    spin = {"robot_0": np.array([0.0, 2.0], np.float32)}
    for _ in range(3):
        (a, ia), (b, ib) = [(o["robot_0"]["scan"], i["robot_0"]) for o, _, _, _, i in (on.step(spin), off.step(spin))]
    np.testing.assert_allclose(ia["pose"], ib["pose"], atol=1e-12)  # the same motion
    both = (a > 0) & (b > 0)
    assert np.max(np.abs(a[both] - b[both])) > 0.05  # but beams taken at earlier headings
    # The last slice is cast at the end of the turn, as without distortion.
    np.testing.assert_allclose(a[-45:][both[-45:]], b[-45:][both[-45:]], atol=1e-6)
    with pytest.raises(SimInputError, match="ray_batches"):
        parallel_env(num_robots=1, ray_batches=60)  # dynamic mode: at most the 48 substeps


def test_kinematic_raycast_bullet_and_2d_agree(make):
    kw = dict(num_robots=2, noise=False, kinematic=True, debug_truth=True)
    fast, ref = make(**kw), make(kinematic_raycast="bullet", **kw)
    (_, i_fast), (_, i_ref) = fast.reset(seed=0), ref.reset(seed=0)
    for agent in ("robot_0", "robot_1"):
        t_fast, t_ref = i_fast[agent]["true_ranges_m"], i_ref[agent]["true_ranges_m"]
        finite = np.isfinite(t_ref) & np.isfinite(t_fast)
        assert np.array_equal(np.isfinite(t_ref), np.isfinite(t_fast))
        assert np.mean(np.abs(t_fast[finite] - t_ref[finite]) <= 1e-3) >= 0.99
    with pytest.raises(SimInputError, match="kinematic_raycast"):
        parallel_env(num_robots=1, kinematic=True, kinematic_raycast="gpu")


def test_spawn_jitter_places_robots_off_the_spawn_within_bounds_and_repeats(make):
    # Default: exactly at the world's spawns (every documented run was made so).
    env = make(num_robots=2, kinematic=True, noise=False)
    _, infos = env.reset(seed=4)
    spawns = np.array([np.asarray(s, dtype=np.float64) for s in env.world_spec.spawns[:2]])
    exact = np.array([infos[a]["pose"] for a in env.agents])
    np.testing.assert_allclose(exact, spawns, atol=1e-6)
    poses = []
    for _ in range(2):
        env = make(num_robots=2, kinematic=True, noise=False, spawn_jitter_m=0.025, spawn_jitter_deg=1.0)
        _, infos = env.reset(seed=4)
        poses.append(np.array([infos[a]["pose"] for a in env.agents]))
    np.testing.assert_array_equal(poses[0], poses[1])  # same seed, same placement
    d = poses[0] - spawns
    d[:, 2] = _wrap(d[:, 2])
    assert np.all(np.abs(d[:, :2]) <= 0.025 + 1e-6) and np.all(np.abs(d[:, 2]) <= np.deg2rad(1.0) + 1e-6)
    assert np.all(np.abs(d[:, :2]).max(axis=1) > 1e-4)  # moved off the lattice
    env = make(num_robots=2, kinematic=True, noise=False, spawn_jitter_m=0.025, spawn_jitter_deg=1.0)
    _, infos = env.reset(seed=5)
    assert not np.allclose(np.array([infos[a]["pose"] for a in env.agents]), poses[0])
    for key, bad in (("spawn_jitter_m", -0.01), ("spawn_jitter_m", 0.5), ("spawn_jitter_deg", "1"),
                     ("spawn_jitter_deg", float("nan"))):
        with pytest.raises(SimInputError, match=key):
            parallel_env(num_robots=1, **{key: bad})
