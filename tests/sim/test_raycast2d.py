"""The 2-D ray caster of the kinematic mode against PyBullet's rayTestBatch."""

from __future__ import annotations

import numpy as np
import pybullet as p
import pytest

from sim.errors import SimInputError
from sim.lds import cast_rays
from sim.raycast2d import RayCaster2D
from sim.robot import DiffDriveRobot
from sim.urdf import load_robot_description
from sim.world import World
from sim.worlds import load_world

SCAN_Z = 0.18


@pytest.fixture
def client():
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(physicsClientId=cid)


def _random_rays(spec, m, rng):
    xmin, ymin, xmax, ymax = spec.bounds
    starts = np.stack([rng.uniform(xmin, xmax, m), rng.uniform(ymin, ymax, m), np.full(m, SCAN_Z)], axis=1)
    a = rng.uniform(0.0, 2 * np.pi, m)
    dirs = np.stack([np.cos(a), np.sin(a), np.zeros(m)], axis=1)
    return starts, starts + 4.0 * dirs, dirs


@pytest.mark.parametrize("name", ["lab", "loop", "maze", "office"])
def test_matches_ray_test_batch_within_1mm(client, name):
    spec = load_world(name, num_robots=2)
    world = World(client, spec)
    desc = load_robot_description("turtlebot3_burger")
    robots = [DiffDriveRobot(client, desc, spec.spawns[i], kinematic=True, rng=0) for i in range(2)]
    laser = np.stack([r.laser_pose_world() for r in robots])
    caster = RayCaster2D(spec, float(laser[0, 2]), world.obstacle_ids, [r.body_id for r in robots],
                         robots[0].housing_radius_m)
    caster.set_robot_positions(laser[:, :2])
    starts, ends, dirs = _random_rays(spec, 6000, np.random.default_rng(1))
    ref, got = cast_rays(client, starts, ends), caster.cast(starts, ends)
    outside = ref.fraction > 1e-9  # Bullet reports a hit at the start for rays born inside a shape
    same = outside & (ref.body_id == got.body_id)
    err_m = np.linalg.norm(ref.position - got.position, axis=1)
    close = same & (err_m <= 1e-3)
    assert close.sum() >= 0.985 * outside.sum()
    # Boxes (walls, furniture): all but a few grazing corner hits (Bullet's collision margin) agree within 1 mm.
    box_ids = world.obstacle_ids[:len(spec.boxes)]
    on_box = same & np.isin(ref.body_id, box_ids)
    assert on_box.sum() > 2000 and np.mean(err_m[on_box] <= 1e-3) >= 0.998
    assert np.median(err_m[on_box]) < 1e-9
    exact = on_box & (err_m <= 1e-3)
    assert np.mean(np.abs(got.normal[exact] - ref.normal[exact]).max(axis=1) < 1e-6) >= 0.998
    # The rest are cylinders, where Bullet's GJK cast is off by mm at oblique incidence: ours lie on the circle.
    cyl = np.isin(got.body_id, world.obstacle_ids[len(spec.boxes):])
    for j, c in enumerate(spec.cylinders):
        on = got.body_id == world.obstacle_ids[len(spec.boxes) + j]
        r_m = np.hypot(got.position[on, 0] - c.x, got.position[on, 1] - c.y)
        np.testing.assert_allclose(r_m, c.radius, atol=1e-9)
    assert (ref.body_id[outside] >= 0).mean() > 0.5 and cyl.any() == bool(spec.cylinders)
    # A scan from robot 0's laser sees robot 1's housing where Bullet does, not its own.
    ang = np.deg2rad(np.arange(360.0))
    d = np.stack([np.cos(ang), np.sin(ang), np.zeros(360)], axis=1)
    s, e = laser[0, :3] + 0.04 * d, laser[0, :3] + 4.0 * d
    ref2, got2 = cast_rays(client, s, e), caster.cast(s, e, np.zeros(360, np.int64))
    agree = ref2.body_id == got2.body_id
    assert agree.mean() >= 0.99 and robots[0].body_id not in got2.body_id
    rng_ref = np.einsum("ij,ij->i", ref2.position - laser[0, :3], d)
    rng_got = np.einsum("ij,ij->i", got2.position - laser[0, :3], d)
    assert np.median(np.abs(rng_ref - rng_got)[agree]) < 1e-6


def test_other_robot_housing_is_seen_at_its_distance(client):
    spec = load_world("lab")
    world = World(client, spec)
    caster = RayCaster2D(spec, SCAN_Z, world.obstacle_ids, [101, 102], 0.035)
    caster.set_robot_positions(np.array([[2.0, 2.5], [3.0, 2.5]]))
    starts = np.array([[2.04, 2.5, SCAN_Z]])
    hits = caster.cast(starts, starts + [[3.0, 0.0, 0.0]], np.array([0]))
    assert hits.body_id[0] == 102
    assert hits.position[0, 0] == pytest.approx(3.0 - 0.035, abs=1e-12)  # 0.965 m from the laser at x = 2.0
    np.testing.assert_allclose(hits.normal[0], [-1.0, 0.0, 0.0], atol=1e-12)


def test_short_primitives_are_below_the_beam_and_bad_input_is_refused(client):
    spec = load_world("lab")
    world = World(client, spec)
    low = max(c.height for c in spec.cylinders) + 0.01  # above every cylinder
    caster = RayCaster2D(spec, low, world.obstacle_ids, [], 0.035)
    c = spec.cylinders[0]
    starts = np.array([[c.x - 0.5, c.y, low]])
    hits = caster.cast(starts, starts + [[1.0, 0.0, 0.0]])
    assert hits.body_id[0] not in world.obstacle_ids[len(spec.boxes):]
    with pytest.raises(SimInputError, match="obstacle ids"):
        RayCaster2D(spec, SCAN_Z, world.obstacle_ids[:-1], [], 0.035)
    with pytest.raises(SimInputError, match="NaN"):
        caster.cast(np.array([[np.nan, 0, 0.1]]), np.array([[1.0, 0, 0.1]]))
    with pytest.raises(SimInputError, match="robot_positions"):
        caster.set_robot_positions(np.zeros((2, 2)))


def test_nothing_tall_enough_means_no_hits(client):
    spec = load_world("lab")
    world = World(client, spec)
    caster = RayCaster2D(spec, 10.0, world.obstacle_ids, [], 0.035)  # above every primitive, no robots
    starts = np.array([[1.0, 1.0, 10.0], [2.0, 2.0, 10.0]])
    hits = caster.cast(starts, starts + [[4.0, 0.0, 0.0], [0.0, 4.0, 0.0]])
    np.testing.assert_array_equal(hits.body_id, [-1, -1])
    np.testing.assert_array_equal(hits.fraction, [1.0, 1.0])
