"""Casting the LDS-01's beams in PyBullet and turning them into scans.

`cast_rays` is a thin, chunked wrapper over ``rayTestBatch`` returning numpy
arrays. `LdsRig` casts the beams of R robots' lasers in one batch per call:
``begin_turn()``, then ``cast_beams(beam_idx, laser_poses_world)`` as many
times as the turn is spread over physics substeps (each call sees the current
physics state and the poses it is given, which is the rotating sensor's motion
distortion), then ``end_turn()`` applies the noise model (`sim.noise`).

Geometry: beam k points at ``angle_min + k * increment`` CCW from the laser's
x axis (the LDS-01 driver's LaserScan: angle_min 0, increment 1 degree). Rays
are horizontal at the laser height and start ``housing_radius_m`` from the
laser centre, just outside the robot's own LDS housing, so the robot never
sees itself while other robots' housings are seen. True ranges are measured
from the laser centre. The incidence angle comes from the hit normal and the
reflectivity from the caller's ``reflectivity_of(body_ids)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np
import pybullet as pb

from sim.errors import SimInputError
from sim.noise import NoiseProfile, SensorUnit, noise_free_measure

_RECAST_STEP_M = 1e-4  # how far past an own-body hit a re-cast starts
_MAX_RECASTS = 3


@dataclass(frozen=True)
class RayHits:
    """First hit of each ray (M rays).

    Attributes:
        fraction: (M,) hit fraction along the ray, 1.0 where nothing was hit.
        body_id: (M,) int, -1 where nothing was hit.
        link_index: (M,) int, -1 for the base or no hit.
        position: (M, 3) world hit point (the ray end where nothing was hit).
        normal: (M, 3) world surface normal at the hit (zeros where nothing was hit).
    """

    fraction: np.ndarray
    body_id: np.ndarray
    link_index: np.ndarray
    position: np.ndarray
    normal: np.ndarray


def _as_points(name: str, arr: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(arr, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise SimInputError(f"cast_rays: {name} must have shape (M, 3), got {a.shape}")
    if not np.isfinite(a).all():
        raise SimInputError(f"cast_rays: {name} holds NaN or inf (row {int(np.argwhere(~np.isfinite(a))[0, 0])})")
    return a


def cast_rays(client_id: int, starts: np.ndarray, ends: np.ndarray, *, num_threads: int = 1) -> RayHits:
    """Cast rays with ``rayTestBatch``, in chunks below ``MAX_RAY_INTERSECTION_BATCH_SIZE``.

    Args:
        client_id: PyBullet physics client.
        starts, ends: (M, 3) world ray endpoints.
        num_threads: Bullet's worker threads (1 = this thread; 0 = Bullet decides).

    Returns:
        The `RayHits` of the M rays, in order.

    Raises:
        SimInputError: shapes differ or hold NaN / inf.
    """
    starts, ends = _as_points("starts", starts), _as_points("ends", ends)
    if starts.shape != ends.shape:
        raise SimInputError(f"cast_rays: starts {starts.shape} and ends {ends.shape} differ")
    m = starts.shape[0]
    fraction = np.ones(m)
    body = np.full(m, -1, dtype=np.int64)
    link = np.full(m, -1, dtype=np.int64)
    position = ends.copy()
    normal = np.zeros((m, 3))
    # pybullet 3.2.x answers a batch of exactly MAX_RAY_INTERSECTION_BATCH_SIZE
    # rays with one result fewer (the last ray is lost), so stay one below it.
    chunk = max(1, int(pb.MAX_RAY_INTERSECTION_BATCH_SIZE) - 1)
    for lo in range(0, m, chunk):
        hi = min(m, lo + chunk)
        results = pb.rayTestBatch(starts[lo:hi].tolist(), ends[lo:hi].tolist(),
                                  numThreads=num_threads, physicsClientId=client_id)
        if len(results) != hi - lo:
            raise RuntimeError(f"rayTestBatch returned {len(results)} results for {hi - lo} rays")
        for i, (obj, lnk, frac, pos, nrm) in enumerate(results, start=lo):
            if obj < 0:
                continue
            body[i], link[i], fraction[i] = obj, lnk, frac
            position[i] = pos
            normal[i] = nrm
    return RayHits(fraction, body, link, position, normal)


@dataclass(frozen=True)
class TurnResult:
    """One turn of R robots' lasers, (R, n_beams) arrays.

    Attributes:
        ranges_m: float32 reported ranges, 0.0 = no return.
        intensity: float32 intensities, 0.0 = no return.
        true_ranges_m: float64 geometric range from the laser centre to the first
            surface, inf where nothing lies within max_range_m + cast_margin_m.
        debiased_m: float32 true range + random part only (== ranges_m when noise-free).
        incidence_rad: float64 incidence angle at the hit (0 where no hit).
        reflectivity: float64 from reflectivity_of (as returned; meaningless where no hit).
        body_id: int64 body hit, -1 = none.
        mixed: bool, the beam returned a mixed-pixel value.
    """

    ranges_m: np.ndarray
    intensity: np.ndarray
    true_ranges_m: np.ndarray
    debiased_m: np.ndarray
    incidence_rad: np.ndarray
    reflectivity: np.ndarray
    body_id: np.ndarray
    mixed: np.ndarray


class LdsRig:
    """The lasers of R robots, cast together in one ray batch per call."""

    def __init__(
        self,
        client_id: int,
        profile: NoiseProfile,
        units: Sequence[SensorUnit] | None,
        reflectivity_of: Callable[[np.ndarray], np.ndarray],
        rngs: Sequence[np.random.Generator] | None = None,
        *,
        housing_radius_m: float = 0.04,
        own_body_ids: Sequence[int] | None = None,
        num_robots: int | None = None,
        cast_margin_m: float = 0.5,
        num_threads: int = 1,
    ) -> None:
        """Set up the rig.

        Args:
            client_id: PyBullet physics client.
            profile: sensor profile (beam geometry, range limits, noise).
            units: one `SensorUnit` per robot, or None for the noise-free mode.
            reflectivity_of: maps an int array of body ids (-1 = no hit) to
                reflectivities in [0, 1] (any value for -1).
            rngs: one Generator per robot (required with units).
            housing_radius_m: rays start this far from the laser centre.
            own_body_ids: each robot's body id; hits on a robot's own body are
                skipped (re-cast past them), for bodies wider than the housing.
            num_robots: R for the noise-free mode when own_body_ids is not given
                (else taken from the first cast).
            cast_margin_m: rays reach this far beyond max_range_m, so true ranges
                just past the limit are known (mixed pixels, ground truth).
            num_threads: Bullet's ray threads.

        Raises:
            SimInputError: inconsistent robot counts or bad radii.
        """
        if not (0.0 <= housing_radius_m < profile.min_range_m):
            raise SimInputError(
                f"LdsRig: housing_radius_m must be in [0, min_range_m={profile.min_range_m}), got {housing_radius_m}")
        if not cast_margin_m >= 0.0:
            raise SimInputError(f"LdsRig: cast_margin_m must be >= 0, got {cast_margin_m}")
        counts = {name: len(v) for name, v in
                  (("units", units), ("rngs", rngs), ("own_body_ids", own_body_ids)) if v is not None}
        if num_robots is not None:
            counts["num_robots"] = int(num_robots)
        if len(set(counts.values())) > 1:
            raise SimInputError(f"LdsRig: robot counts disagree: {counts}")
        if units is not None and rngs is None:
            raise SimInputError("LdsRig: rngs (one Generator per robot) are required with units")
        self.client_id = client_id
        self.profile = profile
        self.units = None if units is None else list(units)
        self.rngs = None if rngs is None else list(rngs)
        self.reflectivity_of = reflectivity_of
        self.housing_radius_m = float(housing_radius_m)
        self.own_body_ids = None if own_body_ids is None else np.asarray(own_body_ids, dtype=np.int64)
        self.cast_range_m = profile.max_range_m + float(cast_margin_m)
        self.num_threads = num_threads
        self.angles_rad = profile.angles_rad
        self._cos, self._sin = np.cos(self.angles_rad), np.sin(self.angles_rad)
        self.num_robots: int | None = next(iter(counts.values()), None)
        self._in_turn = False

    def begin_turn(self) -> None:
        """Start a turn: forget the beams of the previous one."""
        self._in_turn = True
        if self.num_robots is not None:
            self._alloc()

    def _alloc(self) -> None:
        shape = (self.num_robots, self.profile.n_beams)
        self._range = np.full(shape, np.inf)
        self._cos_inc = np.ones(shape)
        self._body = np.full(shape, -1, dtype=np.int64)
        self._cast = np.zeros(shape, bool)

    def cast_beams(self, beam_idx: np.ndarray | slice | Sequence[int], laser_poses_world: np.ndarray) -> None:
        """Cast beams ``beam_idx`` of every robot from its current laser pose.

        Args:
            beam_idx: beam indices (the same for every robot), or a slice.
            laser_poses_world: (R, 4) x, y, z, yaw of each laser in the world.

        Raises:
            SimInputError: poses of the wrong shape or not finite, bad indices.
            RuntimeError: called outside begin_turn / end_turn.
        """
        if not self._in_turn:
            raise RuntimeError("LdsRig.cast_beams: call begin_turn() first")
        poses = np.asarray(laser_poses_world, dtype=np.float64)
        if poses.ndim != 2 or poses.shape[1] != 4:
            raise SimInputError(f"LdsRig.cast_beams: laser_poses_world must be (R, 4), got {poses.shape}")
        if not np.isfinite(poses).all():
            raise SimInputError("LdsRig.cast_beams: laser_poses_world holds NaN or inf")
        if self.num_robots is None:
            self.num_robots = poses.shape[0]
            self._alloc()
        if poses.shape[0] != self.num_robots:
            raise SimInputError(f"LdsRig.cast_beams: {poses.shape[0]} poses for {self.num_robots} robots")
        idx = np.arange(self.profile.n_beams)[beam_idx] if isinstance(beam_idx, slice) else np.asarray(beam_idx)
        if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer) or (
                idx.size and (idx.min() < 0 or idx.max() >= self.profile.n_beams)):
            raise SimInputError(f"LdsRig.cast_beams: beam_idx must be integers in [0, {self.profile.n_beams})")
        if idx.size == 0:
            return
        r, k = self.num_robots, idx.size
        cy, sy = np.cos(poses[:, 3:4]), np.sin(poses[:, 3:4])
        # Rotate the beam bearings by each laser's yaw: (R, k) direction cosines.
        dx = cy * self._cos[idx] - sy * self._sin[idx]
        dy = sy * self._cos[idx] + cy * self._sin[idx]
        dirs = np.stack([dx, dy, np.zeros_like(dx)], axis=-1).reshape(-1, 3)
        origins = np.repeat(poses[:, :3], k, axis=0)
        starts = origins + self.housing_radius_m * dirs
        ends = origins + self.cast_range_m * dirs
        hits = cast_rays(self.client_id, starts, ends, num_threads=self.num_threads)
        body, pos, nrm = hits.body_id.copy(), hits.position.copy(), hits.normal.copy()
        if self.own_body_ids is not None:
            own = np.repeat(self.own_body_ids, k)
            for _ in range(_MAX_RECASTS):
                again = np.flatnonzero((body >= 0) & (body == own))
                if again.size == 0:
                    break
                more = cast_rays(self.client_id, pos[again] + _RECAST_STEP_M * dirs[again], ends[again],
                                 num_threads=self.num_threads)
                body[again], pos[again], nrm[again] = more.body_id, more.position, more.normal
            body[(body >= 0) & (body == own)] = -1  # still inside itself: treat as no hit
        hit = body >= 0
        rng_m = np.where(hit, np.einsum("ij,ij->i", pos - origins, dirs), np.inf)
        cos_inc = np.where(hit, np.clip(np.abs(np.einsum("ij,ij->i", nrm, dirs)), 0.0, 1.0), 1.0)
        rows = np.repeat(np.arange(r), k)
        cols = np.tile(idx, r)
        self._range[rows, cols] = rng_m
        self._cos_inc[rows, cols] = cos_inc
        self._body[rows, cols] = body
        self._cast[rows, cols] = True

    def end_turn(self) -> TurnResult:
        """Finish the turn and apply the sensor model.

        Returns:
            The `TurnResult` of every robot.

        Raises:
            RuntimeError: no turn in progress, or some beams were not cast.
            SimInputError: reflectivity_of gave a bad value for a body that was hit.
        """
        if not self._in_turn or self.num_robots is None:
            raise RuntimeError("LdsRig.end_turn: no beams were cast this turn (call begin_turn, cast_beams)")
        if not self._cast.all():
            r, b = np.argwhere(~self._cast)[0]
            raise RuntimeError(f"LdsRig.end_turn: beam {b} of robot {r} was not cast this turn")
        self._in_turn = False
        hit = self._body >= 0
        refl = np.asarray(self.reflectivity_of(self._body.reshape(-1)), dtype=np.float64).reshape(self._body.shape)
        inc = np.where(hit, np.arccos(self._cos_inc), 0.0)
        if self.units is None:
            m = noise_free_measure(self.profile, self._range, np.where(hit, refl, 0.0), inc, hit)
            ranges, inten, debiased, mixed = m.ranges_m, m.intensity, m.debiased_m, m.mixed
        else:
            parts = [u.measure(self._range[i], refl[i], inc[i], hit[i], g)
                     for i, (u, g) in enumerate(zip(self.units, self.rngs))]
            ranges = np.stack([p.ranges_m for p in parts])
            inten = np.stack([p.intensity for p in parts])
            debiased = np.stack([p.debiased_m for p in parts])
            mixed = np.stack([p.mixed for p in parts])
        return TurnResult(ranges, inten, self._range.copy(), debiased, inc, refl, self._body.copy(), mixed)

    def scan(self, laser_poses_world: np.ndarray) -> TurnResult:
        """One whole turn at fixed poses (no motion distortion)."""
        self.begin_turn()
        self.cast_beams(slice(None), laser_poses_world)
        return self.end_turn()


__all__ = ["RayHits", "cast_rays", "TurnResult", "LdsRig"]
