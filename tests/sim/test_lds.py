"""Ray casting of the LDS rig: geometry in noise-free mode, self-hits, batching."""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb
import pytest

import sim.lds as lds
from sim.errors import SimInputError
from sim.lds import LdsRig, cast_rays
from sim.noise import SensorUnit, load_profile

PROFILE = load_profile("lds01")
LASER_Z = 0.18
HOUSING_R = 0.035


@pytest.fixture
def client():
    cid = pb.connect(pb.DIRECT)
    yield cid
    pb.disconnect(physicsClientId=cid)


def _box(cid, center_xy, half_xy, yaw=0.0, reflectivity_map=None, reflectivity=0.5):
    shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[half_xy[0], half_xy[1], 0.5], physicsClientId=cid)
    body = pb.createMultiBody(0, shape, basePosition=[center_xy[0], center_xy[1], 0.5],
                              baseOrientation=pb.getQuaternionFromEuler([0, 0, yaw]), physicsClientId=cid)
    if reflectivity_map is not None:
        reflectivity_map[body] = reflectivity
    return body


def _robot(cid, xy, radius=HOUSING_R):
    """A robot-like body: a cylinder at laser height around the laser (its LDS housing)."""
    shape = pb.createCollisionShape(pb.GEOM_CYLINDER, radius=radius, height=0.3, physicsClientId=cid)
    return pb.createMultiBody(0, shape, basePosition=[xy[0], xy[1], 0.15], physicsClientId=cid)


def _refl(table):
    def reflectivity_of(body_ids):
        return np.array([table.get(int(b), 0.5) if b >= 0 else -1.0 for b in body_ids])
    return reflectivity_of


def _pose(x=0.0, y=0.0, yaw=0.0):
    return np.array([[x, y, LASER_Z, yaw]])


@pytest.mark.parametrize("d", np.linspace(0.15, 3.4, 9).round(4).tolist() + [3.49])
def test_noise_free_beam_at_a_wall_reads_its_distance(client, d):
    _box(client, (d + 0.05, 0.0), (0.05, 2.0))
    rig = LdsRig(client, PROFILE, None, _refl({}), num_robots=1, housing_radius_m=HOUSING_R)
    t = rig.scan(_pose())
    assert t.ranges_m.shape == (1, 360)
    assert abs(float(t.ranges_m[0, 0]) - d) < 0.001
    # beams +-k degrees hit the same plane at d / cos(k)
    k = 10
    oblique = d / math.cos(math.radians(k))
    expect = oblique if oblique <= PROFILE.max_range_m else 0.0
    assert abs(float(t.ranges_m[0, k]) - expect) < 0.001
    assert abs(float(t.ranges_m[0, 360 - k]) - expect) < 0.001
    assert t.incidence_rad[0, k] == pytest.approx(math.radians(k), abs=1e-3)
    np.testing.assert_array_equal(t.ranges_m, t.debiased_m)


def test_beyond_max_range_reads_zero(client):
    _box(client, (3.65, 0.0), (0.05, 2.0))
    rig = LdsRig(client, PROFILE, None, _refl({}), num_robots=1)
    t = rig.scan(_pose())
    assert t.ranges_m[0, 0] == 0.0
    assert t.true_ranges_m[0, 0] == pytest.approx(3.6, abs=1e-3)
    assert np.all(t.ranges_m[0, 120:240] == 0.0) and np.all(np.isinf(t.true_ranges_m[0, 120:240]))


def test_beams_go_ccw_from_the_laser_x_axis(client):
    wall = _box(client, (0.0, 1.05), (2.0, 0.05))  # a wall 1 m away along +y
    rig = LdsRig(client, PROFILE, None, _refl({}), num_robots=1)
    t = rig.scan(_pose())
    assert np.argmin(np.where(t.ranges_m[0] > 0, t.ranges_m[0], 9)) == 90
    assert t.body_id[0, 90] == wall
    turned = rig.scan(_pose(yaw=math.pi / 2))  # laser x axis now along +y
    assert turned.ranges_m[0, 0] == pytest.approx(1.0, abs=1e-3)
    assert turned.ranges_m[0, 270] == 0.0


def test_own_housing_is_never_hit_and_other_robots_are_seen(client):
    robots = [_robot(client, (0.0, 0.0)), _robot(client, (1.0, 0.0))]
    table = {robots[0]: 0.3, robots[1]: 0.8}
    rig = LdsRig(client, PROFILE, None, _refl(table), housing_radius_m=0.04, own_body_ids=robots)
    t = rig.scan(np.array([[0.0, 0.0, LASER_Z, 0.0], [1.0, 0.0, LASER_Z, 0.0]]))
    assert not np.any(t.body_id[0] == robots[0]) and not np.any(t.body_id[1] == robots[1])
    # robot 0 sees robot 1's housing 1 m - radius ahead, and vice versa behind
    assert t.body_id[0, 0] == robots[1] and t.body_id[1, 180] == robots[0]
    assert t.ranges_m[0, 0] == pytest.approx(1.0 - HOUSING_R, abs=0.002)
    assert t.ranges_m[1, 180] == pytest.approx(1.0 - HOUSING_R, abs=0.002)
    assert t.reflectivity[0, 0] == pytest.approx(0.8) and t.reflectivity[1, 180] == pytest.approx(0.3)
    assert np.count_nonzero(t.ranges_m[0]) < 10  # nothing else in the world


def test_own_body_wider_than_the_housing_is_skipped(client):
    me = _robot(client, (0.0, 0.0), radius=0.09)  # a body reaching past the housing radius
    wall = _box(client, (2.05, 0.0), (0.05, 3.0))
    rig = LdsRig(client, PROFILE, None, _refl({}), own_body_ids=[me], housing_radius_m=0.04)
    t = rig.scan(_pose())
    assert not np.any(t.body_id == me)
    assert t.body_id[0, 0] == wall and t.ranges_m[0, 0] == pytest.approx(2.0, abs=1e-3)


def test_no_hit_bodies_reach_the_callback_as_minus_one(client):
    _box(client, (1.05, 0.0), (0.05, 0.3))
    seen = []
    def reflectivity_of(body_ids):
        seen.append(np.asarray(body_ids).copy())
        return np.where(body_ids >= 0, 0.5, np.nan)
    t = LdsRig(client, PROFILE, None, reflectivity_of, num_robots=1).scan(_pose())
    assert len(seen) == 1 and seen[0].shape == (360,)
    assert (seen[0] == -1).sum() > 300 and np.isfinite(t.intensity).all()


def test_cast_rays_chunks_at_the_batch_limit(client, monkeypatch):
    _box(client, (1.05, 0.0), (0.05, 5.0))
    m = pb.MAX_RAY_INTERSECTION_BATCH_SIZE + 123
    y = np.linspace(-4.0, 4.0, m)
    starts = np.stack([np.zeros(m), y, np.full(m, LASER_Z)], axis=1)
    ends = starts + np.array([3.0, 0.0, 0.0])
    sizes = []
    real = pb.rayTestBatch
    def spy(*args, **kwargs):
        assert kwargs.get("physicsClientId") == client
        sizes.append(len(args[0]))
        return real(*args, **kwargs)
    monkeypatch.setattr(lds.pb, "rayTestBatch", spy)
    hits = cast_rays(client, starts, ends)
    # one below the limit: pybullet drops the last ray of a batch of exactly the limit
    assert sizes == [pb.MAX_RAY_INTERSECTION_BATCH_SIZE - 1, 124]
    assert hits.fraction.shape == (m,)
    np.testing.assert_allclose(hits.fraction * 3.0, 1.0, atol=1e-4)
    np.testing.assert_allclose(hits.position[:, 0], 1.0, atol=1e-4)
    np.testing.assert_allclose(hits.normal[:, 0], -1.0, atol=1e-6)
    # a smaller limit gives the same answer in more calls
    monkeypatch.setattr(lds.pb, "MAX_RAY_INTERSECTION_BATCH_SIZE", 1000)
    sizes.clear()
    again = cast_rays(client, starts, ends)
    assert len(sizes) == math.ceil(m / 999) and max(sizes) == 999
    np.testing.assert_array_equal(again.body_id, hits.body_id)
    np.testing.assert_allclose(again.fraction, hits.fraction)


def test_incidence_from_the_hit_normal(client):
    _box(client, (1.5, 0.0), (0.05, 3.0), yaw=math.radians(30.0))
    t = LdsRig(client, PROFILE, None, _refl({}), num_robots=1).scan(_pose())
    assert t.incidence_rad[0, 0] == pytest.approx(math.radians(30.0), abs=1e-3)


def test_a_turn_spread_over_poses_shows_motion_distortion(client):
    _box(client, (2.05, 0.0), (0.05, 3.0))
    rig = LdsRig(client, PROFILE, None, _refl({}), num_robots=1)
    rig.begin_turn()
    rig.cast_beams(np.arange(0, 180), _pose(x=0.0))
    rig.cast_beams(np.arange(180, 360), _pose(x=0.5))
    t = rig.end_turn()
    assert t.ranges_m[0, 0] == pytest.approx(2.0, abs=1e-3)
    assert t.ranges_m[0, 330] == pytest.approx(1.5 / math.cos(math.radians(30)), abs=1e-3)
    rig.begin_turn()
    rig.cast_beams(np.arange(0, 180), _pose())
    with pytest.raises(RuntimeError, match="beam 180"):
        rig.end_turn()


def test_noisy_rig_applies_each_units_model(client):
    _box(client, (3.05, 0.0), (0.05, 3.0))
    units = [SensorUnit.draw(PROFILE, np.random.default_rng(s)) for s in (1, 2)]
    rig = LdsRig(client, PROFILE, units, _refl({}), [np.random.default_rng(10), np.random.default_rng(11)])
    poses = np.array([[0.0, 0.0, LASER_Z, 0.0], [0.0, 0.5, LASER_Z, 0.0]])
    residual, wrong_unit = [[], []], [[], []]
    for _ in range(40):
        t = rig.scan(poses)
        for r in range(2):
            beams = np.flatnonzero((t.ranges_m[r] > 0) & (t.true_ranges_m[r] < 3.3) & ~t.mixed[r])
            true, inc = t.true_ranges_m[r, beams], t.incidence_rad[r, beams]
            err = t.ranges_m[r, beams] - true
            other = units[1 - r]
            wrong_unit[r].append((err - other.bias_m(true, 0.5, inc)) / other.std_m(true, 0.5, inc))
            residual[r].append((err - units[r].bias_m(true, 0.5, inc)) / units[r].std_m(true, 0.5, inc))
    for r in range(2):
        z = np.concatenate(residual[r])
        assert z.size > 1000
        assert abs(z.mean()) < 4.0 / math.sqrt(z.size) + 0.02  # + quantisation
        assert z.std() == pytest.approx(1.0, abs=0.08)
        # the other unit's curve does not explain this robot's readings
        assert abs(np.concatenate(wrong_unit[r]).mean()) > 0.2


def test_bad_input_is_rejected(client):
    rig = LdsRig(client, PROFILE, None, _refl({}), num_robots=2)
    rig.begin_turn()
    with pytest.raises(SimInputError, match="NaN"):
        rig.cast_beams(slice(None), np.array([[0, 0, LASER_Z, np.nan], [0, 0, LASER_Z, 0]]))
    with pytest.raises(SimInputError, match="2 robots"):
        rig.cast_beams(slice(None), _pose())
    with pytest.raises(SimInputError, match="beam_idx"):
        rig.cast_beams(np.array([360]), np.zeros((2, 4)))
    with pytest.raises(SimInputError, match="starts"):
        cast_rays(client, np.zeros((3, 2)), np.zeros((3, 2)))
    with pytest.raises(SimInputError, match="rngs"):
        LdsRig(client, PROFILE, [SensorUnit.nominal(PROFILE)], _refl({}), None)
