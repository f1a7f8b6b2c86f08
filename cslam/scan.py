"""The geometry of a laser scan, shared by every sensor the filter consumes.

A `ScanSpec` says where each beam points (in the laser frame), which readings
count as returns, and where the laser sits on the robot. The same RBPF serves a
360-beam LDS-01 and a 180-beam SICK from a CARMEN log because it only ever sees
a `ScanSpec` and an array of ranges.

No-return convention: a reading is a return only if it is finite, positive,
at least `min_range_m` and strictly below `max_range_m`. Everything else
(0.0 as the LDS-01 driver reports, NaN, inf, the SICK's 81.91 m max value)
is a no-return: it clears no cells and marks none.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class ScanSpec:
    """Beam geometry and range limits of one laser.

    Attributes:
        angles_rad: beam bearings in the laser frame, CCW from the laser's x axis.
        min_range_m: readings below this are no-returns.
        max_range_m: readings at or above this are no-returns.
        laser_offset: (x, y, yaw) of the laser in the robot base frame.
    """

    angles_rad: np.ndarray
    min_range_m: float
    max_range_m: float
    laser_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    _cos: np.ndarray = field(init=False, repr=False, compare=False)
    _sin: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        angles = np.ascontiguousarray(self.angles_rad, dtype=np.float64)
        if angles.ndim != 1 or angles.size == 0:
            raise ValueError("ScanSpec.angles_rad must be a non-empty 1-D array")
        if not (0.0 <= self.min_range_m < self.max_range_m):
            raise ValueError(
                f"ScanSpec: need 0 <= min_range_m < max_range_m, got {self.min_range_m}, {self.max_range_m}"
            )
        object.__setattr__(self, "angles_rad", angles)
        object.__setattr__(self, "laser_offset", tuple(float(v) for v in self.laser_offset))
        object.__setattr__(self, "_cos", np.cos(angles))
        object.__setattr__(self, "_sin", np.sin(angles))

    @classmethod
    def uniform(
        cls,
        n_beams: int,
        angle_min_rad: float,
        angle_increment_rad: float,
        min_range_m: float,
        max_range_m: float,
        laser_offset: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> "ScanSpec":
        """Evenly spaced beams, as ROS LaserScan and CARMEN describe them."""
        angles = angle_min_rad + angle_increment_rad * np.arange(n_beams)
        return cls(angles, min_range_m, max_range_m, laser_offset)

    @classmethod
    def lds01(cls, laser_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> "ScanSpec":
        """The ROBOTIS LDS-01: 360 beams at 1 degree from 0, 0.12-3.5 m."""
        return cls.uniform(360, 0.0, np.deg2rad(1.0), 0.12, 3.5, laser_offset)

    @property
    def n_beams(self) -> int:
        return int(self.angles_rad.size)

    @property
    def cos(self) -> np.ndarray:
        return self._cos

    @property
    def sin(self) -> np.ndarray:
        return self._sin

    def valid_mask(self, ranges_m: np.ndarray) -> np.ndarray:
        """True where a reading is a real return (see module docstring)."""
        r = np.asarray(ranges_m)
        with np.errstate(invalid="ignore"):
            return np.isfinite(r) & (r > 0.0) & (r >= self.min_range_m) & (r < self.max_range_m)

    def check(self, ranges_m: np.ndarray) -> np.ndarray:
        """Return `ranges_m` as float64 after checking its length; raises ValueError."""
        r = np.asarray(ranges_m, dtype=np.float64)
        if r.shape != (self.n_beams,):
            raise ValueError(f"scan has shape {r.shape}, spec expects ({self.n_beams},)")
        return r
