"""A WorldSpec built in PyBullet: rays hit its walls where the YAML says, with its reflectivity."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from sim.errors import SimInputError
from sim.world import FLOOR_REFLECTIVITY, World
from sim.worlds import Box, Cylinder, WorldSpec, load_world

LASER_Z = 0.18


@pytest.fixture
def client():
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(physicsClientId=cid)


def ray(cid: int, start_xy, end_xy) -> tuple[int, float]:
    """Body id and distance (m) of the first hit of a horizontal ray at laser height."""
    a = [start_xy[0], start_xy[1], LASER_Z]
    b = [end_xy[0], end_xy[1], LASER_Z]
    body, _, frac, _, _ = p.rayTest(a, b, physicsClientId=cid)[0]
    return body, frac * math.dist(start_xy, end_xy)


@pytest.mark.parametrize(
    "start,end,dist_m,reflectivity",
    [
        ((0.6, 0.6), (0.6, -1.0), 0.55, 0.9),  # south wall, inner face at y = 0.05
        ((3.4, 2.5), (6.0, 2.5), 0.55, 0.55),  # tip of the grey partition at x = 3.95
        ((2.95, 2.5), (2.95, 5.0), 0.78, 0.6),  # metal bin, r = 0.12 at (2.95, 3.4)
        ((2.0, 0.6), (2.0, 2.5), 0.7, 0.35),  # cabinet, south face at y = 1.3
    ],
)
def test_ray_hits_lab_surfaces_at_the_yaml_distance_and_reflectivity(client, start, end, dist_m, reflectivity):
    world = World(client, load_world("lab"))
    body, d = ray(client, start, end)
    assert abs(d - dist_m) < 1e-3
    assert world.reflectivity_of(np.array([body]))[0] == pytest.approx(reflectivity)


def test_rotated_box_is_placed_with_its_yaw(client):
    box = Box(2.0, 1.0, 1.0, 0.2, math.radians(30), 0.5, 0.15)
    world = World(client, WorldSpec("t", "test", (0, 0, 4, 4), boxes=[box]))
    # a ray along the box's long axis from outside hits its end face at 0.5 m from the centre
    u = np.array([math.cos(box.yaw), math.sin(box.yaw)])
    start = np.array([2.0, 1.0]) + 2.0 * u
    body, d = ray(client, start, np.array([2.0, 1.0]))
    assert body == world.obstacle_ids[0]
    assert abs(d - 1.5) < 1e-3
    assert world.reflectivity_of(np.array([body]))[0] == pytest.approx(0.15)


def test_bodies_match_the_spec_and_unknown_ids_read_zero(client):
    spec = load_world("office")
    world = World(client, spec)
    assert len(world.obstacle_ids) == len(spec.boxes) + len(spec.cylinders)
    refl = world.reflectivity_of(world.obstacle_ids)
    expected = [b.reflectivity for b in spec.boxes] + [c.reflectivity for c in spec.cylinders]
    np.testing.assert_allclose(refl, expected)
    pos, _ = p.getBasePositionAndOrientation(int(world.obstacle_ids[-1]), physicsClientId=client)
    c = spec.cylinders[-1]
    np.testing.assert_allclose(pos, [c.x, c.y, c.height / 2], atol=1e-9)
    ids = np.array([[-1, world.floor_id], [10_000, int(world.obstacle_ids[0])]])
    np.testing.assert_allclose(world.reflectivity_of(ids), [[0.0, FLOOR_REFLECTIVITY], [0.0, spec.boxes[0].reflectivity]])
    # a ray that leaves the building upwards (no ceiling) hits nothing: id -1, reflectivity 0
    body = p.rayTest([1.0, 7.5, LASER_Z], [1.0, 7.5, 5.0], physicsClientId=client)[0][0]
    assert body == -1
    assert world.reflectivity_of(np.array([body]))[0] == 0.0


def test_register_body_gives_robots_a_reflectivity(client):
    world = World(client, WorldSpec("t", "test", (0, 0, 4, 4), cylinders=[Cylinder(1, 1, 0.2, 0.5, 0.4)]))
    shape = p.createCollisionShape(p.GEOM_CYLINDER, radius=0.1, height=0.19, physicsClientId=client)
    robot = p.createMultiBody(1.0, shape, -1, [3.0, 3.0, 0.1], physicsClientId=client)
    assert world.reflectivity_of(np.array([robot]))[0] == 0.0
    world.register_body(robot, 0.42)
    body, d = ray(client, (3.0, 2.0), (3.0, 4.0))
    assert body == robot and abs(d - 0.9) < 1e-3
    np.testing.assert_allclose(world.reflectivity_of(np.array([robot, world.obstacle_ids[0]])), [0.42, 0.4])
    with pytest.raises(SimInputError, match="reflectivity"):
        world.register_body(robot, float("nan"))
    with pytest.raises(SimInputError, match="reflectivity"):
        world.register_body(robot, 1.2)


def test_mapserver_world_builds_boxes_that_rays_hit(client, tmp_path):
    import cv2
    import yaml

    img = np.full((80, 100), 254, np.uint8)  # 5 x 4 m at 0.05 m
    img[:, :2] = 0  # west wall: columns 0-1, x = 0 .. 0.1 m
    img[:2, :] = 0
    img[-2:, :] = 0
    img[:, -2:] = 0
    cv2.imwrite(str(tmp_path / "m.pgm"), img)
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(dict(image="m.pgm", resolution=0.05, origin=[0.0, 0.0, 0.0],
                                                         negate=0, occupied_thresh=0.65, free_thresh=0.196)))
    spec = load_world(tmp_path / "m.yaml", num_robots=1)
    world = World(client, spec, floor=False)
    assert world.floor_id == -1 and len(world.obstacle_ids) == len(spec.boxes) <= 4
    body, d = ray(client, (2.0, 2.0), (-1.0, 2.0))
    assert abs(d - 1.9) < 1e-3
    assert world.reflectivity_of(np.array([body]))[0] == pytest.approx(0.7)
