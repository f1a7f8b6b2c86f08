"""sim.robot: driving, limits, odometry against truth, collisions, determinism."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pybullet as pb
import pytest

from sim.errors import SimInputError
from sim.odometry import OdomNoise
from sim.paths import ROBOTS_URDF_DIR
from sim.robot import DiffDriveRobot
from sim.urdf import load_robot_description

DT = 1.0 / 240.0
BURGER = load_robot_description("turtlebot3_burger")


@pytest.fixture
def client():
    cid = pb.connect(pb.DIRECT)
    pb.setGravity(0, 0, -9.81, physicsClientId=cid)
    pb.setTimeStep(DT, physicsClientId=cid)
    plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=cid)
    pb.createMultiBody(0, plane, physicsClientId=cid)
    yield cid
    pb.disconnect(cid)


def add_box(cid: int, centre_xy, half_xy, height: float = 0.5) -> int:
    shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[*half_xy, height / 2], physicsClientId=cid)
    return pb.createMultiBody(0, shape, basePosition=[*centre_xy, height / 2], physicsClientId=cid)


def step(cid: int, robots, n: int = 1, physics: bool = True) -> None:
    for _ in range(n):
        for r in robots:
            r.pre_physics_step(DT)
        if physics:
            pb.stepSimulation(physicsClientId=cid)
        for r in robots:
            r.post_physics_step(DT)


def truth_in_odom_frame(start: np.ndarray, pose: np.ndarray) -> np.ndarray:
    c, s = math.cos(start[2]), math.sin(start[2])
    dx, dy = pose[0] - start[0], pose[1] - start[1]
    dyaw = (pose[2] - start[2] + math.pi) % (2 * math.pi) - math.pi
    return np.array([c * dx + s * dy, -s * dx + c * dy, dyaw])


def drive_straight(cid, robot, distance_m: float, v: float, physics: bool = True) -> None:
    """Drive, then brake so that the robot stops about `distance_m` from its start."""
    start = robot.true_pose()
    robot.set_command(v, 0.0)
    brake_m = v * v / (2 * robot.desc.a_max_mps2)
    braking_steps = 0
    for _ in range(int(3 * distance_m / v / DT)):
        if braking_steps or np.hypot(*(robot.true_pose()[:2] - start[:2])) >= distance_m - brake_m:
            robot.set_command(0.0, 0.0)
            braking_steps += 1
        step(cid, [robot], physics=physics)
        if braking_steps > 240:  # a second after braking: at rest
            break


@pytest.mark.parametrize("model", ["turtlebot3_burger", "turtlebot3_waffle"])
@pytest.mark.parametrize("kinematic", [False, True])
def test_straight_2m_noise_free_odometry_matches_truth(client, model, kinematic):
    desc = load_robot_description(model)
    start = np.array([0.5, -1.0, 0.6])
    robot = DiffDriveRobot(client, desc, start, kinematic=kinematic, rng=0)
    drive_straight(client, robot, 2.0, 0.8 * desc.v_max_mps)
    truth = truth_in_odom_frame(start, robot.true_pose())
    odom = robot.odom_pose()
    assert truth[0] == pytest.approx(2.0, abs=0.02)
    assert np.hypot(*(truth[:2] - odom[:2])) < 0.01
    assert abs(truth[2] - odom[2]) < 0.005
    assert not robot.in_collision()


@pytest.mark.parametrize("kinematic", [False, True])
def test_speed_limits_are_clipped(client, kinematic):
    robot = DiffDriveRobot(client, BURGER, (0, 0, 0), kinematic=kinematic, rng=0)
    assert robot.set_command(1.0, -10.0) == (0.22, -2.84)
    robot.set_command(1.0, 0.0)
    step(client, [robot], 240)
    x0 = robot.true_pose()[0]
    step(client, [robot], 480)
    speed = (robot.true_pose()[0] - x0) / 2.0
    assert speed == pytest.approx(0.22, rel=0.01)
    robot.set_command(0.0, 10.0)
    step(client, [robot], 240)
    yaw0 = robot.true_pose()[2]
    step(client, [robot], 60)  # 0.25 s at 2.84 rad/s: 0.71 rad, no wrap
    rate = ((robot.true_pose()[2] - yaw0 + math.pi) % (2 * math.pi) - math.pi) / 0.25
    assert rate == pytest.approx(2.84, rel=0.03)


def test_wheel_speed_limit_scales_combined_commands_keeping_curvature(client):
    robot = DiffDriveRobot(client, BURGER, (0, 0, 0), kinematic=True, rng=0)
    robot.set_command(0.22, 2.84)
    step(client, [robot], 480, physics=False)
    left, right = robot.wheel_speeds_radps
    assert max(abs(left), abs(right)) == pytest.approx(BURGER.wheel_speed_max_radps, rel=1e-9)
    r, b = BURGER.wheel_radius_m, BURGER.wheel_separation_m
    v, w = r * (left + right) / 2, r * (right - left) / b
    assert w / v == pytest.approx(2.84 / 0.22, rel=1e-9)


def test_acceleration_is_ramped(client):
    robot = DiffDriveRobot(client, BURGER, (0, 0, 0), kinematic=True, rng=0)
    robot.set_command(0.22, 0.0)
    n = 36  # 0.15 s, under the 0.22 s it takes to reach full speed at 1 m/s^2
    step(client, [robot], n, physics=False)
    t = n * DT
    a = BURGER.a_max_mps2
    # Discrete ramp: speed a*k*dt during step k.
    assert robot.true_pose()[0] == pytest.approx(a * DT * DT * n * (n + 1) / 2, rel=1e-9)
    assert robot.true_pose()[0] < 0.22 * t / 2 + 1e-3


def test_bad_commands_and_poses_are_refused(client):
    robot = DiffDriveRobot(client, BURGER, (0, 0, 0), rng=0)
    with pytest.raises(SimInputError, match=r"turtlebot3_burger: command must be finite, got v=nan"):
        robot.set_command(float("nan"), 0.0)
    with pytest.raises(SimInputError, match=r"command must be finite.*w=inf"):
        robot.set_command(0.0, float("inf"))
    with pytest.raises(SimInputError, match="dt must be a positive number"):
        robot.pre_physics_step(0.0)
    with pytest.raises(SimInputError, match="pose must be 3 finite numbers"):
        robot.reset((0.0, float("nan"), 0.0))
    with pytest.raises(SimInputError, match="pose must be 3 finite numbers"):
        DiffDriveRobot(client, BURGER, (0.0, 0.0), rng=0)


def _odom_error_after_2m(seed: int, noise: OdomNoise, client) -> np.ndarray:
    start = np.zeros(3)
    robot = DiffDriveRobot(client, BURGER, start, kinematic=True, odom_noise=noise, rng=seed)
    drive_straight(client, robot, 2.0, 0.22, physics=False)
    truth = truth_in_odom_frame(start, robot.true_pose())
    err = robot.odom_pose() - truth
    pb.removeBody(robot.body_id, physicsClientId=client)
    return np.array([err[0], err[2], truth[0]])


def test_noisy_odometry_drifts_by_the_configured_amount(client):
    s, k = 0.005, 0.01
    noise = OdomNoise(slip_std_per_m=k, radius_error_std=s)
    errs = np.array([_odom_error_after_2m(seed, noise, client) for seed in range(40)])
    d = float(np.mean(errs[:, 2]))
    b = BURGER.wheel_separation_m
    heading_std = math.sqrt(2 * d * d * s * s + 2 * k * k * d) / b
    # 40 robots: the sample std is within +-35 % of the true one at about 3 sigma.
    assert np.std(errs[:, 1]) == pytest.approx(heading_std, rel=0.35)
    assert abs(np.mean(errs[:, 1])) < 4 * heading_std / math.sqrt(len(errs))
    # The truth itself does not drift: every run drove the same straight line.
    assert np.std(errs[:, 2]) < 1e-9


def test_robot_driving_into_a_box_stops_and_reports_it(client):
    face_x = 1.0
    add_box(client, (face_x + 0.1, 0.0), (0.1, 0.5))
    front = 0.037  # chassis front edge ahead of the base origin in the burger URDF
    robot = DiffDriveRobot(client, BURGER, (0.0, 0.0, 0.0), rng=0)
    robot.set_command(0.2, 0.0)
    hit = False
    for _ in range(240 * 8):
        step(client, [robot])
        hit = hit or robot.in_collision()
    x = robot.true_pose()[0]
    assert hit and robot.in_collision()
    assert face_x - front - 0.01 < x < face_x - front + 0.003
    # Wheels spun against the wall, so odometry overshoots the truth: it cannot see walls.
    assert robot.odom_pose()[0] > x + 0.05


def test_kinematic_robot_stops_at_a_box_and_backs_off(client):
    face_x = 1.0
    add_box(client, (face_x + 0.1, 0.0), (0.1, 0.5))
    front = 0.037
    robot = DiffDriveRobot(client, BURGER, (0.0, 0.0, 0.0), kinematic=True, rng=0)
    robot.set_command(0.2, 0.0)
    step(client, [robot], 240 * 8)
    x = robot.true_pose()[0]
    assert robot.in_collision()
    assert face_x - front - 0.2 * DT - 1e-9 <= x <= face_x - front
    assert robot.odom_pose()[0] == pytest.approx(x, abs=1e-3)  # no wheel spin in this mode
    robot.set_command(-0.1, 0.0)
    step(client, [robot], 24)
    assert not robot.in_collision() and robot.true_pose()[0] < x


def test_kinematic_robots_collide_with_each_other(client):
    a = DiffDriveRobot(client, BURGER, (0.0, 0.0, 0.0), kinematic=True, rng=0)
    b = DiffDriveRobot(client, BURGER, (1.0, 0.0, math.pi), kinematic=True, rng=1)
    a.set_command(0.2, 0.0)
    b.set_command(0.2, 0.0)
    step(client, [a, b], 240 * 6, physics=False)
    assert a.in_collision() and b.in_collision()
    gap = b.true_pose()[0] - a.true_pose()[0]
    # Chassis spans x in [-0.101, 0.037]: facing robots touch front to front.
    assert 2 * 0.037 <= gap < 2 * 0.037 + 0.01
    assert all(pt[8] >= 0.0 for pt in pb.getClosestPoints(a.body_id, b.body_id, 0.0, physicsClientId=client))


def test_dynamic_robots_collide_with_each_other(client):
    a = DiffDriveRobot(client, BURGER, (0.0, 0.0, 0.0), rng=0)
    b = DiffDriveRobot(client, BURGER, (1.0, 0.0, math.pi), rng=1)
    a.set_command(0.2, 0.0)
    b.set_command(0.2, 0.0)
    touched = False
    for _ in range(240 * 6):
        step(client, [a, b])
        touched = touched or (a.in_collision() and b.in_collision())
    gap = np.hypot(*(b.true_pose()[:2] - a.true_pose()[:2]))
    assert touched
    assert 2 * 0.037 - 0.005 < gap < 2 * 0.037 + 0.03


def test_same_seed_same_run_other_seed_other_odometry():
    noise = OdomNoise(slip_std_per_m=0.02, radius_error_std=0.01)

    def run(seed: int) -> tuple[np.ndarray, np.ndarray]:
        cid = pb.connect(pb.DIRECT)
        try:
            pb.setGravity(0, 0, -9.81, physicsClientId=cid)
            pb.createMultiBody(0, pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=cid), physicsClientId=cid)
            robot = DiffDriveRobot(cid, BURGER, (0, 0, 0.3), odom_noise=noise, rng=seed)
            truth, odom = [], []
            for i in range(480):
                robot.set_command(0.2, 1.5 * math.sin(i / 60))
                step(cid, [robot])
                truth.append(robot.true_pose())
                odom.append(robot.odom_pose())
            return np.array(truth), np.array(odom)
        finally:
            pb.disconnect(cid)

    t1, o1 = run(5)
    t2, o2 = run(5)
    t3, o3 = run(6)
    assert np.array_equal(t1, t2) and np.array_equal(o1, o2)
    assert np.array_equal(t1, t3)  # the truth does not depend on the odometry's errors
    assert np.abs(o1 - o3).max() > 1e-3


def test_motion_follows_an_edited_urdf(client, tmp_path):
    urdf = tmp_path / "bigwheels.urdf"
    text = (ROBOTS_URDF_DIR / "turtlebot3_burger.urdf").read_text()
    text = text.replace('radius="0.033"', 'radius="0.045"').replace('xyz="0 0 0.033"', 'xyz="0 0 0.045"')
    text = text.replace('xyz="0 0.080 0"', 'xyz="0 0.110 0"').replace('xyz="0 -0.080 0"', 'xyz="0 -0.110 0"')
    text = text.replace('xyz="-0.081 0 -0.023"', 'xyz="-0.081 0 -0.035"')  # caster still on the floor
    urdf.write_text(text)
    shutil.copy(ROBOTS_URDF_DIR / "turtlebot3_burger.yaml", tmp_path / "bigwheels.yaml")
    desc = load_robot_description(urdf)
    assert (desc.wheel_radius_m, desc.wheel_separation_m) == (0.045, 0.220)

    robot = DiffDriveRobot(client, desc, (0, 0, 0), rng=0)
    robot.set_command(0.2, 0.0)
    step(client, [robot], 240 * 4)
    expected_m = 0.2 * 4 - 0.2 * 0.2 / (2 * desc.a_max_mps2)  # minus the ramp
    travelled = robot.true_pose()[0]
    assert travelled == pytest.approx(expected_m, rel=0.01)
    # The wheels turned by travel / 0.045, not / 0.033.
    assert np.mean(robot.wheel_angles_rad) == pytest.approx(travelled / 0.045, rel=0.01)
    assert robot.odom_pose()[0] == pytest.approx(travelled, abs=0.005)

    robot.reset((0, 0, 0))
    robot.set_command(0.0, 1.0)
    step(client, [robot], 240)
    yaw_expected = 1.0 - 1.0 / (2 * desc.alpha_max_radps2)
    assert robot.true_pose()[2] == pytest.approx(yaw_expected, rel=0.03)
    assert robot.odom_pose()[2] == pytest.approx(robot.true_pose()[2], abs=0.02)


def test_laser_pose_and_housing_seen_by_other_lasers(client):
    robot = DiffDriveRobot(client, BURGER, (1.0, 2.0, math.pi / 2), kinematic=True, rng=0)
    lx, ly, lz, _ = BURGER.laser_offset
    assert robot.laser_pose_world() == pytest.approx([1.0 - ly, 2.0 + lx, lz, math.pi / 2], abs=1e-12)
    centre = robot.laser_pose_world()[:3]
    origin = centre + np.array([1.5, 0.0, 0.0])
    hit = pb.rayTest(origin.tolist(), centre.tolist(), physicsClientId=client)[0]
    assert hit[0] == robot.body_id
    assert 1.5 * hit[2] == pytest.approx(1.5 - 0.035, abs=0.002)
    dyn = DiffDriveRobot(client, BURGER, (-1.0, 0.0, 0.0), rng=0)
    step(client, [dyn], 24)
    assert dyn.laser_pose_world() == pytest.approx([-1.0 + lx, 0.0, lz, 0.0], abs=2e-3)


def test_reset_places_the_robot_and_restarts_odometry(client):
    robot = DiffDriveRobot(client, BURGER, (0, 0, 0), rng=0)
    robot.set_command(0.2, 0.5)
    step(client, [robot], 240)
    assert np.hypot(*robot.odom_pose()[:2]) > 0.1
    robot.reset((2.0, 1.0, -1.0))
    assert robot.true_pose() == pytest.approx([2.0, 1.0, -1.0], abs=1e-9)
    assert np.all(robot.odom_pose() == 0.0)
    step(client, [robot], 120)  # reset also zeroes the command
    assert robot.true_pose() == pytest.approx([2.0, 1.0, -1.0], abs=2e-3)
    assert np.hypot(*robot.odom_pose()[:2]) < 1e-3


def test_kinematic_laser_pose_along_the_last_move(client):
    from sim.robot import arc_step

    desc = load_robot_description("turtlebot3_burger")
    robot = DiffDriveRobot(client, desc, (1.0, 1.0, 0.3), kinematic=True, rng=0)
    np.testing.assert_allclose(robot.laser_pose_tuple(0.5), robot.laser_pose_world())  # no move yet
    robot._ramped = (0.2, 1.0)  # at speed, so the move is one known arc
    robot.set_command(0.2, 1.0)
    robot.pre_physics_step(0.2)
    r, b = desc.wheel_radius_m, desc.wheel_separation_m
    left, right = robot.wheel_speeds_radps
    v, w = 0.5 * r * (left + right), r * (right - left) / b
    mid = arc_step((1.0, 1.0, 0.3), v, w, 0.1)
    lx = desc.laser_offset[0]
    expect = (mid[0] + np.cos(mid[2]) * lx, mid[1] + np.sin(mid[2]) * lx)
    np.testing.assert_allclose(robot.laser_pose_tuple(0.5)[:2], expect, atol=1e-12)
    np.testing.assert_allclose(robot.laser_pose_tuple(1.0), robot.laser_pose_world())
    assert robot.laser_pose_tuple(0.5)[3] == pytest.approx(0.3 + 0.5 * w * 0.2)
