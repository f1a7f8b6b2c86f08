"""Wheel-encoder odometry as a TurtleBot3 computes it, with configurable errors.

The OpenCR firmware reads each wheel's encoder (4096 ticks per turn), turns the
tick differences since the last cycle into wheel travel, and integrates with
the midpoint rule:

    ds = (ds_r + ds_l) / 2,   dth = (ds_r - ds_l) / b
    x += ds cos(th + dth/2),  y += ds sin(th + dth/2),  th += dth

(`integration="arc"` integrates the exact circular arc instead.)

Errors, all drawn from the object's own generator:
- quantisation: absolute joint angles are rounded to whole ticks; differences
  of absolute counts never accumulate rounding;
- systematic radius error: each wheel's true radius differs from the nominal
  one by a relative error ~ N(0, radius_error_std), drawn once per wheel when
  the object is made (a property of this robot, kept across `reset`);
- slip: each wheel's travel increment gets a zero-mean error whose variance
  grows linearly with that wheel's travel: after a wheel has rolled d metres
  its accumulated slip has std `slip_std_per_m * sqrt(d / 1 m)`, whatever the
  update rate. No travel, no slip: a robot at rest does not drift.

For a straight run of length D these give, per robot (b = wheel separation,
s = radius_error_std, k = slip_std_per_m):
    along-track std  = sqrt(D^2 s^2 / 2 + k^2 D / 2)
    heading std      = sqrt(2 D^2 s^2 + 2 k^2 D) / b
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim.errors import SimInputError


@dataclass(frozen=True)
class OdomNoise:
    """Odometry error parameters.

    Attributes:
        slip_std_per_m: per-wheel slip std after 1 m of that wheel's travel (m);
            the variance grows linearly with travel.
        radius_error_std: std of the per-wheel systematic relative radius error.
        ticks_per_rev: encoder ticks per wheel turn.
    """

    slip_std_per_m: float = 0.0
    radius_error_std: float = 0.0
    ticks_per_rev: int = 4096

    def __post_init__(self) -> None:
        for name in ("slip_std_per_m", "radius_error_std"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                raise SimInputError(f"OdomNoise.{name} must be a finite number >= 0, got {value!r}")
        if isinstance(self.ticks_per_rev, bool) or not isinstance(self.ticks_per_rev, (int, np.integer)) or self.ticks_per_rev <= 0:
            raise SimInputError(f"OdomNoise.ticks_per_rev must be a positive integer, got {self.ticks_per_rev!r}")


def wrap_angle(a: float) -> float:
    """Wrap to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class WheelOdometry:
    """Dead reckoning from absolute wheel joint angles.

    Args:
        wheel_radius_m: nominal wheel radius (what the firmware assumes).
        wheel_separation_m: nominal wheel separation.
        noise: error parameters; None means exact wheels (ticks still quantise,
            at `OdomNoise().ticks_per_rev`).
        rng: the generator (or seed) for this robot's errors; may be None only
            when the noise is zero.
        integration: "midpoint" (TurtleBot3 firmware) or "arc" (exact arc).

    Raises:
        SimInputError: non-positive geometry, an unknown integration rule, or
            noise without an rng.
    """

    def __init__(
        self,
        wheel_radius_m: float,
        wheel_separation_m: float,
        noise: OdomNoise | None = None,
        rng: np.random.Generator | int | None = None,
        *,
        integration: str = "midpoint",
    ) -> None:
        for name, value in (("wheel_radius_m", wheel_radius_m), ("wheel_separation_m", wheel_separation_m)):
            if not (math.isfinite(value) and value > 0.0):
                raise SimInputError(f"WheelOdometry: {name} must be a positive number, got {value!r}")
        if integration not in ("midpoint", "arc"):
            raise SimInputError(f"WheelOdometry: integration must be 'midpoint' or 'arc', got {integration!r}")
        self.noise = noise if noise is not None else OdomNoise()
        self.wheel_radius_m = float(wheel_radius_m)
        self.wheel_separation_m = float(wheel_separation_m)
        self.integration = integration
        noisy = self.noise.slip_std_per_m > 0.0 or self.noise.radius_error_std > 0.0
        if rng is None and noisy:
            raise SimInputError("WheelOdometry: noisy odometry needs a seeded rng (a Generator or an int seed)")
        self._rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(0 if rng is None else rng)
        self._rad_per_tick = 2.0 * math.pi / self.noise.ticks_per_rev
        # The robot's own calibration error: drawn once, kept across resets.
        self._radius_factors = 1.0 + self.noise.radius_error_std * self._rng.standard_normal(2)
        self._radius_l, self._radius_r = (float(f) for f in self._radius_factors)
        self._x = self._y = self._th = 0.0
        self._ticks: tuple[int, int] | None = None
        self.reset()

    @property
    def radius_factors(self) -> np.ndarray:
        """(left, right) true radius / nominal radius of this robot's wheels."""
        return self._radius_factors.copy()

    @property
    def pose(self) -> np.ndarray:
        """Current odometry pose (x, y, yaw) in the odometry frame."""
        return np.array([self._x, self._y, self._th])

    @property
    def ticks(self) -> tuple[int, int] | None:
        """Last encoder counts (left, right), None before the first reading."""
        return self._ticks

    def reset(
        self,
        pose: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0),
        left_angle_rad: float | None = None,
        right_angle_rad: float | None = None,
    ) -> None:
        """Set the pose; with wheel angles given, they become the tick reference.

        Without angles, the next `update` only takes its reference (no motion).
        """
        p = np.asarray(pose, dtype=np.float64)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise SimInputError(f"WheelOdometry.reset: pose must be 3 finite numbers, got {pose!r}")
        self._x, self._y, self._th = float(p[0]), float(p[1]), wrap_angle(float(p[2]))
        self._ticks = None
        if left_angle_rad is not None and right_angle_rad is not None:
            self._ticks = self._to_ticks(left_angle_rad, right_angle_rad)

    def _to_ticks(self, left_angle_rad: float, right_angle_rad: float) -> tuple[int, int]:
        # Plain floats: this runs every physics step for every robot.
        l, r = float(left_angle_rad), float(right_angle_rad)
        if not (math.isfinite(l) and math.isfinite(r)):
            raise SimInputError(f"WheelOdometry: wheel angles must be finite, got {[l, r]}")
        return round(l / self._rad_per_tick), round(r / self._rad_per_tick)

    def update(self, left_angle_rad: float, right_angle_rad: float) -> np.ndarray:
        """Read the encoders (absolute joint angles, rad) and integrate.

        Returns:
            The new pose (3,), a copy.
        """
        ticks = self._to_ticks(left_angle_rad, right_angle_rad)
        if self._ticks is None:
            self._ticks = ticks
            return self.pose
        scale = self._rad_per_tick * self.wheel_radius_m
        ds_l = (ticks[0] - self._ticks[0]) * scale * self._radius_l
        ds_r = (ticks[1] - self._ticks[1]) * scale * self._radius_r
        self._ticks = ticks
        if self.noise.slip_std_per_m > 0.0:
            z_l, z_r = self._rng.standard_normal(2)
            ds_l += self.noise.slip_std_per_m * math.sqrt(abs(ds_l)) * float(z_l)
            ds_r += self.noise.slip_std_per_m * math.sqrt(abs(ds_r)) * float(z_r)
        ds = 0.5 * (ds_r + ds_l)
        dth = (ds_r - ds_l) / self.wheel_separation_m
        x, y, th = self._x, self._y, self._th
        if self.integration == "arc" and abs(dth) > 1e-9:
            radius = ds / dth
            x += radius * (math.sin(th + dth) - math.sin(th))
            y -= radius * (math.cos(th + dth) - math.cos(th))
        else:
            x += ds * math.cos(th + 0.5 * dth)
            y += ds * math.sin(th + 0.5 * dth)
        self._x, self._y, self._th = x, y, wrap_angle(th + dth)
        return self.pose
