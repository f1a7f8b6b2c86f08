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
from itertools import chain
from typing import Callable, Sequence

import numba
import numpy as np
import pybullet as pb

from sim.errors import SimInputError
from sim.noise import NoiseProfile, SensorUnit, measure_many, noise_free_measure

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
    return _cast_rays_unchecked(client_id, starts, ends, num_threads)


#: Below this many rays PyBullet reads Python lists faster than numpy arrays.
_LIST_BELOW = 64


def _cast_rays_unchecked(client_id: int, starts: np.ndarray, ends: np.ndarray, num_threads: int) -> RayHits:
    """`cast_rays` for (M, 3) float64 arrays already checked: no per-ray Python work."""
    m = starts.shape[0]
    # pybullet 3.2.x answers a batch of exactly MAX_RAY_INTERSECTION_BATCH_SIZE
    # rays with one result fewer (the last ray is lost), so stay one below it.
    chunk = max(1, int(pb.MAX_RAY_INTERSECTION_BATCH_SIZE) - 1)
    results: list = []
    for lo in range(0, m, chunk):
        hi = min(m, lo + chunk)
        s, e = starts[lo:hi], ends[lo:hi]
        if hi - lo < _LIST_BELOW:
            s, e = s.tolist(), e.tolist()
        part = pb.rayTestBatch(s, e, numThreads=num_threads, physicsClientId=client_id)
        if len(part) != hi - lo:
            raise RuntimeError(f"rayTestBatch returned {len(part)} results for {hi - lo} rays")
        results.extend(part)
    if m == 0:
        return RayHits(np.ones(0), np.full(0, -1, np.int64), np.full(0, -1, np.int64), ends.copy(), np.zeros((0, 3)))
    # Columns by zip and fromiter run in C; no Python loop over rays.
    obj, lnk, frac, pos, nrm = zip(*results)
    body = np.fromiter(obj, np.int64, m)
    link = np.fromiter(lnk, np.int64, m)
    fraction = np.fromiter(frac, np.float64, m)
    if m < _LIST_BELOW:
        position, normal = np.array(pos, dtype=np.float64), np.array(nrm, dtype=np.float64)
    else:
        position = np.fromiter(chain.from_iterable(pos), np.float64, 3 * m).reshape(m, 3)
        normal = np.fromiter(chain.from_iterable(nrm), np.float64, 3 * m).reshape(m, 3)
    miss = body < 0
    if miss.any():
        body[miss], link[miss], fraction[miss] = -1, -1, 1.0
        position[miss] = ends[miss]
        normal[miss] = 0.0
    return RayHits(fraction, body, link, position, normal)


@numba.njit(cache=True)
def _ray_endpoints(poses, cos_b, sin_b, h, reach):  # pragma: no cover - compiled
    """World directions, starts (h from each laser centre) and ends (reach from it) of R x k beams."""
    r_count, k = poses.shape[0], cos_b.shape[0]
    m = r_count * k
    starts = np.empty((m, 3))
    ends = np.empty((m, 3))
    dx = np.empty(m)
    dy = np.empty(m)
    for r in range(r_count):
        ox, oy, oz = poses[r, 0], poses[r, 1], poses[r, 2]
        cy, sy = np.cos(poses[r, 3]), np.sin(poses[r, 3])
        for j in range(k):
            i = r * k + j
            ux = cy * cos_b[j] - sy * sin_b[j]
            uy = sy * cos_b[j] + cy * sin_b[j]
            dx[i], dy[i] = ux, uy
            starts[i, 0], starts[i, 1], starts[i, 2] = ox + h * ux, oy + h * uy, oz
            ends[i, 0], ends[i, 1], ends[i, 2] = ox + reach * ux, oy + reach * uy, oz
    return starts, ends, dx, dy


@numba.njit(cache=True)
def _scatter_hits(body, frac, nrm, dx, dy, h, reach, rows, cols,
                  range_out, cos_out, body_out, cast_out):  # pragma: no cover - compiled
    """Range from the laser centre (inf = none), |cos incidence| (1 = none) and body (-1 = none)
    of each ray, written straight into the turn's (R, n) arrays at (rows, cols)."""
    for i in range(body.shape[0]):
        r, c = rows[i], cols[i]
        cast_out[r, c] = True
        if body[i] < 0:
            range_out[r, c], cos_out[r, c], body_out[r, c] = np.inf, 1.0, -1
        else:
            range_out[r, c] = h + frac[i] * (reach - h)
            cos_out[r, c] = min(abs(nrm[i, 0] * dx[i] + nrm[i, 1] * dy[i]), 1.0)
            body_out[r, c] = body[i]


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
        caster=None,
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
            caster: a `sim.raycast2d.RayCaster2D` (robot r's circle = robot r)
                to cast with instead of PyBullet (the kinematic fast mode);
                None = rayTestBatch.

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
        self.caster = caster
        self._idx_cache: dict = {}
        self._own_rep: dict[int, np.ndarray] = {}  # own body id per ray, per beams-per-robot count
        self.angles_rad = profile.angles_rad
        self._cos, self._sin = np.cos(self.angles_rad), np.sin(self.angles_rad)
        self.num_robots: int | None = next(iter(counts.values()), None)
        if caster is not None and self.num_robots not in (None, caster.num_robots):
            raise SimInputError(f"LdsRig: the caster has {caster.num_robots} robots, the rig {self.num_robots}")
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
        idx, rows, cols, own = self._beam_index(beam_idx)
        if idx.size == 0:
            return
        k = idx.size
        h = self.housing_radius_m
        # The beam bearings rotated by each laser's yaw, and the rays' endpoints.
        starts, ends, dx, dy = _ray_endpoints(poses, self._cos[idx], self._sin[idx], h, self.cast_range_m)
        if self.caster is not None:
            # 2-D fast path: ranges straight from the caster, no 3-D hit points.
            self.caster.set_robot_positions(poses[:, :2])
            t_m, body, cos_inc = self.caster.beam_hits(np.ascontiguousarray(starts[:, 0]),
                                                       np.ascontiguousarray(starts[:, 1]),
                                                       dx, dy, self.cast_range_m - h, own)
            self._range[rows, cols] = t_m + h
            self._cos_inc[rows, cols] = cos_inc
            self._body[rows, cols] = body
            self._cast[rows, cols] = True
        else:
            body, frac, nrm = self._cast_bullet(starts, ends, k, dx, dy)
            _scatter_hits(body, frac, nrm, dx, dy, h, self.cast_range_m, rows, cols,
                          self._range, self._cos_inc, self._body, self._cast)

    def _cast_bullet(self, starts: np.ndarray, ends: np.ndarray, k: int, dx: np.ndarray, dy: np.ndarray):
        """rayTestBatch for the (R, k) beams; (body, -1 = none; fraction; normal (M, 3)).

        Lean on purpose (it runs every physics substep on a few rays): endpoints
        and results go through two compiled kernels, the rays are straight and
        horizontal so the range is read from the hit fraction.
        """
        h, reach = self.housing_radius_m, self.cast_range_m
        m = dx.size
        if m < _LIST_BELOW and m <= int(pb.MAX_RAY_INTERSECTION_BATCH_SIZE) - 1:
            results = pb.rayTestBatch(starts.tolist(), ends.tolist(), numThreads=self.num_threads,
                                      physicsClientId=self.client_id)
            if len(results) != m:
                raise RuntimeError(f"rayTestBatch returned {len(results)} results for {m} rays")
            obj, _, frac, _, nrm = zip(*results)
            body = np.array(obj, dtype=np.int64)
            frac = np.array(frac, dtype=np.float64)
            nrm = np.array(nrm, dtype=np.float64)
            pos = None
        else:
            hits = _cast_rays_unchecked(self.client_id, starts, ends, self.num_threads)
            body, frac, nrm, pos = hits.body_id, hits.fraction, hits.normal, hits.position
        if self.own_body_ids is not None:
            own = self._own_rep.get(k)
            if own is None:
                own = self._own_rep[k] = np.repeat(self.own_body_ids, k)
            if (body == own).any():
                if pos is None:
                    pos = starts + frac[:, None] * (ends - starts)
                dirs = np.stack([dx, dy, np.zeros(m)], axis=1)
                for _ in range(_MAX_RECASTS):
                    again = np.flatnonzero((body >= 0) & (body == own))
                    if again.size == 0:
                        break
                    more = cast_rays(self.client_id, pos[again] + _RECAST_STEP_M * dirs[again], ends[again],
                                     num_threads=self.num_threads)
                    body[again], pos[again], nrm[again] = more.body_id, more.position, more.normal
                    # Back to a fraction of the original ray.
                    frac[again] = np.hypot(more.position[:, 0] - starts[again, 0],
                                           more.position[:, 1] - starts[again, 1]) / (reach - h)
                body[(body >= 0) & (body == own)] = -1  # still inside itself: treat as no hit
        return body, frac, nrm

    def _beam_index(self, beam_idx) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Checked beam indices and their (row, col, robot) scatter arrays, cached per slice."""
        key = (beam_idx.start, beam_idx.stop, beam_idx.step) if isinstance(beam_idx, slice) else (
            beam_idx.ctypes.data, beam_idx.size, beam_idx.dtype.str) if isinstance(beam_idx, np.ndarray) else None
        hit = self._idx_cache.get(key) if key is not None else None
        if hit is not None and (not isinstance(beam_idx, np.ndarray) or np.array_equal(hit[0], beam_idx)):
            return hit
        idx = np.arange(self.profile.n_beams)[beam_idx] if isinstance(beam_idx, slice) else np.asarray(beam_idx)
        if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer) or (
                idx.size and (idx.min() < 0 or idx.max() >= self.profile.n_beams)):
            raise SimInputError(f"LdsRig.cast_beams: beam_idx must be integers in [0, {self.profile.n_beams})")
        r, k = self.num_robots, idx.size
        out = (idx.copy(), np.repeat(np.arange(r), k), np.tile(idx, r), np.repeat(np.arange(r, dtype=np.int64), k))
        if key is not None:
            if len(self._idx_cache) > 64:  # callers building fresh index arrays each call
                self._idx_cache.clear()
            self._idx_cache[key] = out
        return out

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
            # All robots in one batched pass; each unit still draws from its own generator.
            m = measure_many(self.units, self._range, refl, inc, hit, self.rngs)
            ranges, inten, debiased, mixed = m.ranges_m, m.intensity, m.debiased_m, m.mixed
        return TurnResult(ranges, inten, self._range.copy(), debiased, inc, refl, self._body.copy(), mixed)

    def scan(self, laser_poses_world: np.ndarray) -> TurnResult:
        """One whole turn at fixed poses (no motion distortion)."""
        self.begin_turn()
        self.cast_beams(slice(None), laser_poses_world)
        return self.end_turn()


__all__ = ["RayHits", "cast_rays", "TurnResult", "LdsRig"]
