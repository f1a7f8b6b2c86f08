"""sim.odometry: encoder ticks, firmware integration, and the configured drift."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.errors import SimInputError
from sim.odometry import OdomNoise, WheelOdometry

R, B = 0.033, 0.160
TICK = 2 * math.pi / 4096


def run_wheels(odo: WheelOdometry, left_m: np.ndarray, right_m: np.ndarray) -> np.ndarray:
    """Feed wheel travel profiles (metres, cumulative) as joint angles; return final pose."""
    odo.reset((0, 0, 0), 0.0, 0.0)
    for l, r in zip(left_m / odo.wheel_radius_m, right_m / odo.wheel_radius_m):
        odo.update(l, r)
    return odo.pose


def straight(distance_m: float, n: int) -> np.ndarray:
    return np.linspace(0.0, distance_m, n + 1)[1:]


def test_noise_free_straight_line_is_exact_to_a_tick():
    odo = WheelOdometry(R, B)
    pose = run_wheels(odo, straight(2.0, 500), straight(2.0, 500))
    assert pose[0] == pytest.approx(2.0, abs=R * TICK)
    assert abs(pose[1]) < 1e-12 and abs(pose[2]) < 1e-12


def test_spin_in_place_turns_by_travel_over_half_separation():
    odo = WheelOdometry(R, B)
    arc = 0.5 * B * math.pi / 2  # a quarter turn
    pose = run_wheels(odo, -straight(arc, 200), straight(arc, 200))
    assert pose[2] == pytest.approx(math.pi / 2, abs=2 * R * TICK / B)
    assert np.hypot(pose[0], pose[1]) < 1e-9


@pytest.mark.parametrize("integration, tol_m", [("arc", 1e-4), ("midpoint", 1e-4)])
def test_constant_curvature_follows_the_circle(integration, tol_m):
    # Wheels on radii 1 +- b/2 around a centre at (0, 1): a half circle ends at (0, 2, pi).
    odo = WheelOdometry(R, B, integration=integration)
    n = 2000
    left = straight(math.pi * (1 - B / 2), n)
    right = straight(math.pi * (1 + B / 2), n)
    pose = run_wheels(odo, left, right)
    assert pose[:2] == pytest.approx([0.0, 2.0], abs=tol_m)
    assert abs(abs(pose[2]) - math.pi) < 1e-3


def test_one_update_over_an_arc_is_exact_only_with_arc_integration():
    left, right = np.array([math.pi / 2 * (1 - B / 2)]), np.array([math.pi / 2 * (1 + B / 2)])
    arc = run_wheels(WheelOdometry(R, B, integration="arc"), left, right)
    mid = run_wheels(WheelOdometry(R, B, integration="midpoint"), left, right)
    assert arc[:2] == pytest.approx([1.0, 1.0], abs=1e-4)  # quarter circle of radius 1
    assert np.hypot(mid[0] - 1.0, mid[1] - 1.0) > 0.05  # the chord, not the arc


def test_encoder_quantises_to_ticks():
    odo = WheelOdometry(R, B)
    odo.reset((0, 0, 0), 0.0, 0.0)
    odo.update(0.4 * TICK, 0.4 * TICK)  # under half a tick: nothing moved
    assert np.all(odo.pose == 0.0)
    odo.update(10.6 * TICK, 10.6 * TICK)
    assert odo.ticks == (11, 11)
    assert odo.pose[0] == pytest.approx(11 * TICK * R, abs=1e-15)
    coarse = WheelOdometry(R, B, OdomNoise(ticks_per_rev=16))
    coarse.reset((0, 0, 0), 0.0, 0.0)
    coarse.update(0.3, 0.3)  # 0.3 rad is 0.76 of a 16-tick step
    assert coarse.pose[0] == pytest.approx(2 * math.pi / 16 * R)


def test_first_update_without_reference_only_takes_it():
    odo = WheelOdometry(R, B)
    odo.reset((1.0, 2.0, 0.5))
    odo.update(100.0, 100.0)
    assert odo.pose.tolist() == [1.0, 2.0, 0.5]


def test_no_drift_at_rest_even_with_noise():
    odo = WheelOdometry(R, B, OdomNoise(slip_std_per_m=0.05, radius_error_std=0.02), rng=1)
    odo.reset((0, 0, 0), 3.0, 3.0)
    for _ in range(500):
        odo.update(3.0, 3.0)
    assert np.all(odo.pose == 0.0)


def _final_poses(noise: OdomNoise, separation: float, n_updates: int, seeds: range) -> np.ndarray:
    profile = straight(2.0, n_updates)
    return np.array([run_wheels(WheelOdometry(R, separation, noise, rng=s), profile, profile) for s in seeds])


SEEDS = range(400)
D = 2.0


def test_radius_error_gives_the_analytic_drift():
    s = 0.005
    noise = OdomNoise(radius_error_std=s)
    heading = _final_poses(noise, B, 200, SEEDS)[:, 2]
    assert np.std(heading) == pytest.approx(D * s * math.sqrt(2) / B, rel=0.15)
    assert abs(np.mean(heading)) < 4 * D * s * math.sqrt(2) / B / math.sqrt(len(SEEDS))
    # A very wide axle keeps the heading straight, isolating the along-track error.
    along = _final_poses(noise, 100.0, 200, SEEDS)[:, 0] - D
    assert np.std(along) == pytest.approx(D * s / math.sqrt(2), rel=0.15)
    # Systematic: drawn once per robot, so it does not change on reset.
    odo = WheelOdometry(R, B, noise, rng=3)
    first = odo.radius_factors
    odo.reset()
    assert np.array_equal(first, odo.radius_factors) and not np.allclose(first, 1.0)


@pytest.mark.parametrize("n_updates", [50, 500])
def test_slip_gives_the_analytic_drift_whatever_the_update_rate(n_updates):
    k = 0.01
    noise = OdomNoise(slip_std_per_m=k)
    heading = _final_poses(noise, B, n_updates, SEEDS)[:, 2]
    assert np.std(heading) == pytest.approx(k * math.sqrt(2 * D) / B, rel=0.15)
    along = _final_poses(noise, 100.0, n_updates, SEEDS)[:, 0] - D
    assert np.std(along) == pytest.approx(k * math.sqrt(D / 2), rel=0.15)
    assert abs(np.mean(along)) < 4 * k * math.sqrt(D / 2) / math.sqrt(len(SEEDS))


def test_same_seed_same_drift_other_seed_other_drift():
    noise = OdomNoise(slip_std_per_m=0.01, radius_error_std=0.01)
    a, b, c = (_final_poses(noise, B, 100, range(s, s + 1))[0] for s in (7, 7, 8))
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)


@pytest.mark.parametrize("kwargs, pattern", [
    ({"slip_std_per_m": -0.1}, r"OdomNoise\.slip_std_per_m must be a finite number >= 0"),
    ({"radius_error_std": float("nan")}, r"OdomNoise\.radius_error_std must be a finite number >= 0"),
    ({"ticks_per_rev": 0}, r"OdomNoise\.ticks_per_rev must be a positive integer"),
    ({"ticks_per_rev": 40.5}, r"OdomNoise\.ticks_per_rev must be a positive integer"),
])
def test_bad_noise_parameters_are_refused(kwargs, pattern):
    with pytest.raises(SimInputError, match=pattern):
        OdomNoise(**kwargs)


def test_bad_geometry_and_angles_are_refused():
    with pytest.raises(SimInputError, match="wheel_radius_m must be a positive number"):
        WheelOdometry(0.0, B)
    with pytest.raises(SimInputError, match="wheel_separation_m must be a positive number"):
        WheelOdometry(R, float("inf"))
    with pytest.raises(SimInputError, match="noisy odometry needs a seeded rng"):
        WheelOdometry(R, B, OdomNoise(slip_std_per_m=0.01))
    with pytest.raises(SimInputError, match="integration must be"):
        WheelOdometry(R, B, integration="euler")
    odo = WheelOdometry(R, B)
    with pytest.raises(SimInputError, match="wheel angles must be finite"):
        odo.update(float("nan"), 0.0)
    with pytest.raises(SimInputError, match="pose must be 3 finite numbers"):
        odo.reset((0.0, 0.0))
