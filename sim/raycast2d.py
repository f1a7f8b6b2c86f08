"""A 2-D ray caster for horizontal laser beams against a `WorldSpec` and robots.

The kinematic fast mode's replacement for ``rayTestBatch``: every beam of the
LDS-01 is horizontal, and every obstacle of a `WorldSpec` is a vertical prism
standing on the floor (boxes are rotated rectangles, cylinders are circles),
so at the scan height z the world is a set of 2-D shapes: the primitives taller
than z. Other robots are seen as their laser-housing circles (the only part of
a TurtleBot3 at the scan plane). Hits give the same range, body id and outward
surface normal as PyBullet's rays (tests compare them on all worlds).

Gives up, compared with PyBullet: rays from inside a shape see nothing of that
shape (Bullet's convex ray test does the same); robot bodies other than the
housing are ignored, as are tilted lasers (the env's lasers are level).
The kernel is numba-compiled (cached on disk), brute force over rays x shapes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from sim.errors import SimInputError
from sim.worldspec import WorldSpec


@numba.njit(cache=True, fastmath=False)
def _cast_kernel(ox, oy, dx, dy, length, own,
                 bx, by, bc, bs, bhx, bhy,
                 cx, cy, cr, circle_owner,
                 t_out, prim_out, nx_out, ny_out):  # pragma: no cover - compiled
    n_box = bx.shape[0]
    n_circ = cx.shape[0]
    for i in range(ox.shape[0]):
        best = length[i]
        prim = -1
        bnx = 0.0
        bny = 0.0
        x0, y0, ux, uy = ox[i], oy[i], dx[i], dy[i]
        for j in range(n_box):
            # The ray in the box frame.
            rx, ry = x0 - bx[j], y0 - by[j]
            lx = bc[j] * rx + bs[j] * ry
            ly = -bs[j] * rx + bc[j] * ry
            lux = bc[j] * ux + bs[j] * uy
            luy = -bs[j] * ux + bc[j] * uy
            t_in, t_out_ = -1e300, 1e300
            axis, sign = 0, 0.0
            hit = True
            for a in range(2):
                p = lx if a == 0 else ly
                u = lux if a == 0 else luy
                h = bhx[j] if a == 0 else bhy[j]
                if abs(u) < 1e-15:
                    if p < -h or p > h:
                        hit = False
                        break
                    continue
                t1 = (-h - p) / u
                t2 = (h - p) / u
                s = -1.0  # entering through the -h face
                if t1 > t2:
                    t1, t2 = t2, t1
                    s = 1.0
                if t1 > t_in:
                    t_in, axis, sign = t1, a, s
                if t2 < t_out_:
                    t_out_ = t2
            if not hit or t_in > t_out_ or t_in < 0.0 or t_in >= best:
                continue
            best = t_in
            prim = j
            # Outward normal of the entered face, back in the world frame.
            if axis == 0:
                bnx, bny = sign * bc[j], sign * bs[j]
            else:
                bnx, bny = -sign * bs[j], sign * bc[j]
        for j in range(n_circ):
            if circle_owner[j] == own[i]:
                continue
            rx, ry = x0 - cx[j], y0 - cy[j]
            b = rx * ux + ry * uy
            c = rx * rx + ry * ry - cr[j] * cr[j]
            if c <= 0.0:  # starts inside: Bullet sees nothing either
                continue
            disc = b * b - c
            if disc < 0.0:
                continue
            t = -b - math.sqrt(disc)
            if t < 0.0 or t >= best:
                continue
            best = t
            prim = n_box + j
            hx, hy = rx + t * ux, ry + t * uy
            inv = 1.0 / cr[j]
            bnx, bny = hx * inv, hy * inv
        t_out[i] = best
        prim_out[i] = prim
        nx_out[i] = bnx
        ny_out[i] = bny


@dataclass
class Hits2D:
    """First hits of M horizontal rays.

    Attributes:
        fraction: (M,) along start -> end, 1.0 = no hit.
        body_id: (M,) int64 PyBullet body id of the shape hit, -1 = none.
        position: (M, 3) hit point (the ray end where nothing was hit).
        normal: (M, 3) outward surface normal (zeros where nothing was hit).
    """

    fraction: np.ndarray
    body_id: np.ndarray
    position: np.ndarray
    normal: np.ndarray


class RayCaster2D:
    """The world's obstacles at one scan height, plus movable robot circles.

    Args:
        spec: the world.
        scan_height_m: height of the beams above the floor; primitives not
            taller than it are invisible.
        obstacle_body_ids: PyBullet body ids of `spec.boxes` then `spec.cylinders`
            (`sim.world.World.obstacle_ids`), reported as hit body ids.
        robot_body_ids: body id of each robot.
        housing_radius_m: radius of each robot's laser-housing circle.

    Raises:
        SimInputError: id counts that do not match the world, a bad radius or height.
    """

    def __init__(self, spec: WorldSpec, scan_height_m: float, obstacle_body_ids, robot_body_ids,
                 housing_radius_m: float) -> None:
        ids = np.asarray(obstacle_body_ids, dtype=np.int64).ravel()
        if ids.size != len(spec.boxes) + len(spec.cylinders):
            raise SimInputError(f"RayCaster2D: {ids.size} obstacle ids for {len(spec.boxes)} boxes "
                                f"+ {len(spec.cylinders)} cylinders of world {spec.name!r}")
        if not (math.isfinite(scan_height_m) and scan_height_m > 0.0):
            raise SimInputError(f"RayCaster2D: scan_height_m must be > 0, got {scan_height_m}")
        if not (math.isfinite(housing_radius_m) and housing_radius_m > 0.0):
            raise SimInputError(f"RayCaster2D: housing_radius_m must be > 0, got {housing_radius_m}")
        nb = len(spec.boxes)
        tall_box = [k for k, b in enumerate(spec.boxes) if b.height > scan_height_m]
        tall_cyl = [k for k, c in enumerate(spec.cylinders) if c.height > scan_height_m]
        boxes = [spec.boxes[k] for k in tall_box]
        self._bx = np.array([b.x for b in boxes], dtype=np.float64)
        self._by = np.array([b.y for b in boxes], dtype=np.float64)
        self._bc = np.cos(np.array([b.yaw for b in boxes], dtype=np.float64))
        self._bs = np.sin(np.array([b.yaw for b in boxes], dtype=np.float64))
        self._bhx = np.array([0.5 * b.sx for b in boxes], dtype=np.float64)
        self._bhy = np.array([0.5 * b.sy for b in boxes], dtype=np.float64)
        cyls = [spec.cylinders[k] for k in tall_cyl]
        self._robot_ids = np.asarray(robot_body_ids, dtype=np.int64).ravel()
        nr = self._robot_ids.size
        self._cx = np.concatenate([[c.x for c in cyls], np.zeros(nr)]).astype(np.float64)
        self._cy = np.concatenate([[c.y for c in cyls], np.zeros(nr)]).astype(np.float64)
        self._cr = np.concatenate([[c.radius for c in cyls], np.full(nr, float(housing_radius_m))]).astype(np.float64)
        self._owner = np.concatenate([np.full(len(cyls), -2), np.arange(nr)]).astype(np.int64)
        self._n_static_circles = len(cyls)
        # Static circles belong to no robot (-2 never equals an own index, -1 included).
        # Primitive index (boxes, then circles) -> body id.
        self._prim_body = np.concatenate([ids[tall_box], ids[nb + np.asarray(tall_cyl, dtype=np.int64)],
                                          self._robot_ids]).astype(np.int64)
        self.scan_height_m = float(scan_height_m)

    @property
    def num_robots(self) -> int:
        return int(self._robot_ids.size)

    def set_robot_positions(self, xy: np.ndarray) -> None:
        """Move the robot circles to the (R, 2) laser positions."""
        xy = np.asarray(xy, dtype=np.float64)
        if xy.shape != (self.num_robots, 2) or not np.isfinite(xy).all():
            raise SimInputError(f"RayCaster2D.set_robot_positions: need ({self.num_robots}, 2) finite, got {xy.shape}")
        k = self._n_static_circles
        self._cx[k:] = xy[:, 0]
        self._cy[k:] = xy[:, 1]

    def cast(self, starts: np.ndarray, ends: np.ndarray, own_robot: np.ndarray | None = None) -> Hits2D:
        """Cast horizontal rays (z of `starts` is kept for the hit points).

        Args:
            starts, ends: (M, 3) world endpoints (only x, y are used for the geometry).
            own_robot: (M,) robot index whose circle each ray ignores (-1 = none).

        Returns:
            The `Hits2D` of the M rays.

        Raises:
            SimInputError: shapes that differ or values that are not finite.
        """
        starts = np.ascontiguousarray(starts, dtype=np.float64)
        ends = np.ascontiguousarray(ends, dtype=np.float64)
        if starts.ndim != 2 or starts.shape[1] != 3 or starts.shape != ends.shape:
            raise SimInputError(f"RayCaster2D.cast: starts {starts.shape} and ends {ends.shape} must be (M, 3)")
        if not (np.isfinite(starts).all() and np.isfinite(ends).all()):
            raise SimInputError("RayCaster2D.cast: starts / ends hold NaN or inf")
        m = starts.shape[0]
        own = np.full(m, -1, np.int64) if own_robot is None else np.ascontiguousarray(own_robot, dtype=np.int64)
        if own.shape != (m,):
            raise SimInputError(f"RayCaster2D.cast: own_robot must be ({m},), got {own.shape}")
        return self._cast_unchecked(starts, ends, own)

    def beam_hits(self, ox: np.ndarray, oy: np.ndarray, dx: np.ndarray, dy: np.ndarray, length_m: float,
                  own: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The laser rig's fast path: unit directions in, what the sensor model needs out.

        Args:
            ox, oy: (M,) contiguous float64 ray starts; dx, dy: (M,) unit directions.
            length_m: ray length from the start.
            own: (M,) int64 robot index whose circle each ray ignores.

        Returns:
            (t_m (M,) distance from the start to the hit, inf = none; body_id (M,)
            int64, -1 = none; cos_incidence (M,) |normal . direction|, 1 = none).
        """
        m = ox.shape[0]
        t = np.empty(m)
        prim = np.empty(m, np.int64)
        nx = np.empty(m)
        ny = np.empty(m)
        _cast_kernel(ox, oy, dx, dy, np.full(m, float(length_m)), own,
                     self._bx, self._by, self._bc, self._bs, self._bhx, self._bhy,
                     self._cx, self._cy, self._cr, self._owner, t, prim, nx, ny)
        hit = prim >= 0
        body = self._bodies_of(prim, hit)
        cos_inc = np.where(hit, np.minimum(np.abs(nx * dx + ny * dy), 1.0), 1.0)
        return np.where(hit, t, np.inf), body, cos_inc

    def _bodies_of(self, prim: np.ndarray, hit: np.ndarray) -> np.ndarray:
        if self._prim_body.size == 0:  # nothing to hit at this height
            return np.full(prim.shape, -1, np.int64)
        return np.where(hit, self._prim_body[np.maximum(prim, 0)], -1)

    def _cast_unchecked(self, starts: np.ndarray, ends: np.ndarray, own: np.ndarray) -> Hits2D:
        m = starts.shape[0]
        delta = ends[:, :2] - starts[:, :2]
        length = np.hypot(delta[:, 0], delta[:, 1])
        safe = np.where(length > 0.0, length, 1.0)
        dx, dy = delta[:, 0] / safe, delta[:, 1] / safe
        t = np.empty(m)
        prim = np.empty(m, np.int64)
        nx = np.empty(m)
        ny = np.empty(m)
        _cast_kernel(np.ascontiguousarray(starts[:, 0]), np.ascontiguousarray(starts[:, 1]), dx, dy, length, own,
                     self._bx, self._by, self._bc, self._bs, self._bhx, self._bhy,
                     self._cx, self._cy, self._cr, self._owner, t, prim, nx, ny)
        hit = prim >= 0
        body = self._bodies_of(prim, hit)
        fraction = np.where(hit, t / safe, 1.0)
        position = ends.copy()
        position[hit, 0] = starts[hit, 0] + t[hit] * dx[hit]
        position[hit, 1] = starts[hit, 1] + t[hit] * dy[hit]
        position[hit, 2] = starts[hit, 2] + fraction[hit] * (ends[hit, 2] - starts[hit, 2])
        normal = np.zeros((m, 3))
        normal[hit, 0] = nx[hit]
        normal[hit, 1] = ny[hit]
        return Hits2D(fraction, body.astype(np.int64), position, normal)


__all__ = ["Hits2D", "RayCaster2D"]
