"""A `WorldSpec` built in PyBullet: the floor and every box and cylinder as a static body.

The laser needs each hit's surface reflectivity; PyBullet knows only body ids, so
`World` keeps a table body id -> reflectivity (robots join it via `register_body`).
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as p

from sim.errors import SimInputError
from sim.worldspec import WorldSpec

FLOOR_REFLECTIVITY = 0.3


class World:
    """The static bodies of a world in one PyBullet client.

    Args:
        client_id: the PyBullet physics client.
        spec: the world to build.
        floor: add a floor plane at z = 0 (robots need one to drive on).

    Attributes:
        spec: the `WorldSpec` built.
        floor_id: body id of the floor (-1 when `floor=False`).
        obstacle_ids: int64 array of the body ids of `spec.boxes` then `spec.cylinders`, in order.
    """

    def __init__(self, client_id: int, spec: WorldSpec, *, floor: bool = True):
        self.client_id = int(client_id)
        self.spec = spec
        self._reflectivity: dict[int, float] = {}
        self._table = np.zeros(0)
        cid = self.client_id
        self.floor_id = -1
        if floor:
            shape = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=cid)
            self.floor_id = p.createMultiBody(0, shape, -1, [0, 0, 0], physicsClientId=cid)
            self._reflectivity[self.floor_id] = FLOOR_REFLECTIVITY
        ids = []
        for b in spec.boxes:
            half = [b.sx / 2, b.sy / 2, b.height / 2]
            col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=cid)
            vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=_grey(b.reflectivity), physicsClientId=cid)
            orn = p.getQuaternionFromEuler([0.0, 0.0, b.yaw], physicsClientId=cid)
            body = p.createMultiBody(0, col, vis, [b.x, b.y, b.height / 2], orn, physicsClientId=cid)
            self._reflectivity[body] = b.reflectivity
            ids.append(body)
        for c in spec.cylinders:
            col = p.createCollisionShape(p.GEOM_CYLINDER, radius=c.radius, height=c.height, physicsClientId=cid)
            vis = p.createVisualShape(p.GEOM_CYLINDER, radius=c.radius, length=c.height,
                                      rgbaColor=_grey(c.reflectivity), physicsClientId=cid)
            body = p.createMultiBody(0, col, vis, [c.x, c.y, c.height / 2], physicsClientId=cid)
            self._reflectivity[body] = c.reflectivity
            ids.append(body)
        self.obstacle_ids = np.array(ids, dtype=np.int64)
        self._rebuild()

    def register_body(self, body_id: int, reflectivity: float) -> None:
        """Give a body (a robot) a reflectivity the laser will see.

        Raises:
            SimInputError: reflectivity outside [0, 1] or not finite.
        """
        r = float(reflectivity)
        if not (math.isfinite(r) and 0.0 <= r <= 1.0):
            raise SimInputError(f"register_body: reflectivity of body {body_id} must be in [0, 1], got {reflectivity!r}")
        self._reflectivity[int(body_id)] = r
        self._rebuild()

    def reflectivity_of(self, body_ids: np.ndarray) -> np.ndarray:
        """Reflectivity per body id (0.0 for -1, no hit, or unknown bodies).

        Args:
            body_ids: integer array of any shape (e.g. `RayHits.body_id`).

        Returns:
            float64 array of the same shape.
        """
        ids = np.asarray(body_ids, dtype=np.int64)
        known = (ids >= 0) & (ids < self._table.size)
        out = np.zeros(ids.shape, dtype=np.float64)
        out[known] = self._table[ids[known]]
        return out

    def _rebuild(self) -> None:
        size = max(self._reflectivity, default=-1) + 1
        table = np.zeros(size, dtype=np.float64)
        for body, r in self._reflectivity.items():
            table[body] = r
        self._table = table


def _grey(reflectivity: float) -> list[float]:
    g = 0.15 + 0.8 * float(reflectivity)
    return [g, g, g, 1.0]
