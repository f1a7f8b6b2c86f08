"""A world as plain data (`WorldSpec`, `Box`, `Cylinder`) and the primitive world
YAML that describes one.

``worlds/<name>.yaml`` (all lengths in metres, angles in degrees, reflectivity in
0..1 = the fraction of laser light a surface returns)::

    name: lab                      # optional, default: the file's stem
    description: "free text"       # optional
    bounds: [xmin, ymin, xmax, ymax]   # optional, default: the geometry's extent
    defaults:                      # optional; every key optional
      wall:     {thickness: 0.1, height: 0.5, reflectivity: 0.85}
      box:      {height: 0.5, reflectivity: 0.5}
      cylinder: {height: 0.5, reflectivity: 0.5}
    walls:                         # optional; each entry is ONE of:
      - {start: [x, y], end: [x, y]}             # a straight segment
      - {points: [[x, y], ...], closed: true}    # a polyline (closed: optional, false)
      # plus, on either form, optional thickness / height / reflectivity.
      # Walls lie centred on their segment; each end extends by thickness/2 so
      # that corners close. Walls become `Box`es.
    boxes:                         # optional
      - {center: [x, y], size: [sx, sy], yaw_deg: 0, height: 0.7, reflectivity: 0.2}
    cylinders:                     # optional
      - {center: [x, y], radius: 0.2, height: 0.5, reflectivity: 0.5}
    spawns:                        # optional: generated (seeded) when absent
      - {xy: [x, y], yaw_deg: 0}
    routes:                        # optional: generated when absent; else one per spawn
      - [[x, y], [x, y], ...]      # waypoints; the spawn's xy is prepended and
                                   # appended when not already first / last

Unknown keys, missing fields, wrong types, non-positive sizes and reflectivity
outside 0..1 raise `SimInputError` naming the file and the field path. Spawns and
routes are checked against the geometry in `sim.routecheck`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sim.yamlfields import Fields

ROBOT_RADIUS_M = 0.105  # TurtleBot3 Burger footprint radius
ROUTE_CLEARANCE_M = 0.3  # routes keep at least this much from every obstacle
MIN_HEIGHT_M = 0.2  # obstacles at least this tall block the laser (LDS-01 at ~0.18 m)
DEFAULT_NUM_SPAWNS = 4

_DEFAULTS = {
    "wall": {"thickness": 0.1, "height": 0.5, "reflectivity": 0.85},
    "box": {"height": 0.5, "reflectivity": 0.5},
    "cylinder": {"height": 0.5, "reflectivity": 0.5},
}
_TOP_KEYS = ("name", "description", "bounds", "defaults", "walls", "boxes", "cylinders", "spawns", "routes")


@dataclass(frozen=True)
class Box:
    """A static box. `sx`, `sy` are full side lengths (m) along the box's own axes,
    `yaw` (rad) turns it about its centre (x, y); it stands on the floor."""

    x: float
    y: float
    sx: float
    sy: float
    yaw: float
    height: float
    reflectivity: float

    def corners(self) -> np.ndarray:
        """(4, 2) world corners, counter-clockwise."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=np.float64) * (self.sx / 2, self.sy / 2)
        return local @ np.array([[c, s], [-s, c]]) + (self.x, self.y)


@dataclass(frozen=True)
class Cylinder:
    """A static upright cylinder centred at (x, y)."""

    x: float
    y: float
    radius: float
    height: float
    reflectivity: float


@dataclass
class WorldSpec:
    """Everything static about a world, as plain data.

    Attributes:
        name: world name.
        source: the file it came from.
        bounds: (xmin, ymin, xmax, ymax) of the world (m).
        boxes, cylinders: the obstacles (walls are boxes).
        spawns: robot start poses, each float64 (3,) x, y, yaw.
        routes: per spawn a (K, 2) waypoint array, first and last row = the spawn's xy.
        route_clearance_m: the clearance every route keeps from every obstacle.
        description: free text.
        generated: True where spawns and routes were generated rather than given.
    """

    name: str
    source: Path | str
    bounds: tuple[float, float, float, float]
    boxes: list[Box] = field(default_factory=list)
    cylinders: list[Cylinder] = field(default_factory=list)
    spawns: list[np.ndarray] = field(default_factory=list)
    routes: list[np.ndarray] = field(default_factory=list)
    route_clearance_m: float = ROUTE_CLEARANCE_M
    description: str = ""
    generated: bool = False

    @property
    def size_m(self) -> tuple[float, float]:
        return (self.bounds[2] - self.bounds[0], self.bounds[3] - self.bounds[1])

    def route_lengths_m(self) -> np.ndarray:
        """Length of each route (m)."""
        return np.array([float(np.linalg.norm(np.diff(r, axis=0), axis=1).sum()) for r in self.routes])


def parse_primitive(
    fields: Fields, path: Path, data: dict, route_clearance_m: float = ROUTE_CLEARANCE_M
) -> tuple[WorldSpec, list | None, list | None]:
    """The geometry of a primitive world YAML, validated; spawns and routes raw.

    Args:
        fields: readers naming `path` in their errors.
        path: the file (its stem is the default name).
        data: the file's top-level mapping.
        route_clearance_m: stored in the spec (what given routes must keep).

    Returns:
        (spec without spawns and routes, the raw `spawns` list or None, the raw
        `routes` list or None).

    Raises:
        SimInputError: naming the file and field of any bad content.
    """
    fields.mapping(data, "", (), _TOP_KEYS)
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise fields.fail("name", f"expected a non-empty string, got {name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise fields.fail("description", f"expected a string, got {type(description).__name__}")
    defaults = _read_defaults(fields, data)
    boxes = _read_walls(fields, data, defaults) + _read_boxes(fields, data, defaults)
    cylinders = _read_cylinders(fields, data, defaults)
    if "bounds" in data:
        bv = fields.vector(data["bounds"], "bounds", 4)
        if not (bv[0] < bv[2] and bv[1] < bv[3]):
            raise fields.fail("bounds", f"need xmin < xmax and ymin < ymax, got {bv.tolist()}")
        bounds = tuple(float(v) for v in bv)
    elif boxes or cylinders:
        bounds = _extent(boxes, cylinders)
    else:
        raise fields.fail("", "a world needs obstacles or explicit bounds")
    spec = WorldSpec(name=name, source=path, bounds=bounds, boxes=boxes, cylinders=cylinders,
                     description=description, route_clearance_m=route_clearance_m)
    spawns = fields.items(data["spawns"], "spawns") if "spawns" in data else None
    routes = fields.items(data["routes"], "routes") if "routes" in data else None
    return spec, spawns, routes


def _surface_number(fields: Fields, v: object, where: str, key: str) -> float:
    # every surface property is a length (> 0) except reflectivity (0..1)
    return fields.number(v, where, positive=key != "reflectivity", unit=key == "reflectivity")


def _read_defaults(fields: Fields, data: dict) -> dict[str, dict[str, float]]:
    defaults = {k: dict(v) for k, v in _DEFAULTS.items()}
    if "defaults" in data:
        given_all = fields.mapping(data["defaults"], "defaults", (), tuple(_DEFAULTS))
        for kind, given in given_all.items():
            given = fields.mapping(given, f"defaults.{kind}", (), tuple(_DEFAULTS[kind]))
            for key, v in given.items():
                defaults[kind][key] = _surface_number(fields, v, f"defaults.{kind}.{key}", key)
    return defaults


def _surface(fields: Fields, entry: dict, where: str, defaults: dict[str, float]) -> dict[str, float]:
    """An entry's surface properties, each from the entry or else the default."""
    return {key: _surface_number(fields, entry[key], f"{where}.{key}", key) if key in entry else dflt
            for key, dflt in defaults.items()}


def _read_walls(fields: Fields, data: dict, defaults: dict) -> list[Box]:
    boxes: list[Box] = []
    for i, w in enumerate(fields.items(data.get("walls", []), "walls")):
        where = f"walls[{i}]"
        opt = ("thickness", "height", "reflectivity")
        if isinstance(w, dict) and "points" in w:
            fields.mapping(w, where, ("points",), ("closed",) + opt)
            pts_raw = fields.items(w["points"], f"{where}.points")
            if len(pts_raw) < 2:
                raise fields.fail(f"{where}.points", "needs at least 2 points")
            pts = [fields.vector(p, f"{where}.points[{k}]", 2) for k, p in enumerate(pts_raw)]
            closed = w.get("closed", False)
            if not isinstance(closed, bool):
                raise fields.fail(f"{where}.closed", f"expected true or false, got {closed!r}")
            if closed:
                pts.append(pts[0])
            segs = list(zip(pts[:-1], pts[1:]))
        else:
            fields.mapping(w, where, ("start", "end"), opt)
            segs = [(fields.vector(w["start"], f"{where}.start", 2), fields.vector(w["end"], f"{where}.end", 2))]
        props = _surface(fields, w, where, defaults["wall"])
        for a, b in segs:
            length = float(np.linalg.norm(b - a))
            if length < 1e-9:
                raise fields.fail(where, f"a segment has zero length at {a.tolist()}")
            mid = (a + b) / 2
            boxes.append(Box(float(mid[0]), float(mid[1]), length + props["thickness"], props["thickness"],
                             math.atan2(b[1] - a[1], b[0] - a[0]), props["height"], props["reflectivity"]))
    return boxes


def _read_boxes(fields: Fields, data: dict, defaults: dict) -> list[Box]:
    boxes: list[Box] = []
    for i, b in enumerate(fields.items(data.get("boxes", []), "boxes")):
        where = f"boxes[{i}]"
        fields.mapping(b, where, ("center", "size"), ("yaw_deg", "height", "reflectivity"))
        c = fields.vector(b["center"], f"{where}.center", 2)
        size = fields.vector(b["size"], f"{where}.size", 2)
        for k in range(2):
            if not size[k] > 0:
                raise fields.fail(f"{where}.size[{k}]", f"must be > 0, got {size[k]:g}")
        yaw = math.radians(fields.number(b["yaw_deg"], f"{where}.yaw_deg")) if "yaw_deg" in b else 0.0
        props = _surface(fields, b, where, defaults["box"])
        boxes.append(Box(float(c[0]), float(c[1]), float(size[0]), float(size[1]), yaw,
                         props["height"], props["reflectivity"]))
    return boxes


def _read_cylinders(fields: Fields, data: dict, defaults: dict) -> list[Cylinder]:
    cylinders: list[Cylinder] = []
    for i, cy in enumerate(fields.items(data.get("cylinders", []), "cylinders")):
        where = f"cylinders[{i}]"
        fields.mapping(cy, where, ("center", "radius"), ("height", "reflectivity"))
        c = fields.vector(cy["center"], f"{where}.center", 2)
        r = fields.number(cy["radius"], f"{where}.radius", positive=True)
        props = _surface(fields, cy, where, defaults["cylinder"])
        cylinders.append(Cylinder(float(c[0]), float(c[1]), r, props["height"], props["reflectivity"]))
    return cylinders


def _extent(boxes: list[Box], cylinders: list[Cylinder]) -> tuple[float, float, float, float]:
    pts = [b.corners() for b in boxes]
    pts += [np.array([[c.x - c.radius, c.y - c.radius], [c.x + c.radius, c.y + c.radius]]) for c in cylinders]
    allp = np.concatenate(pts)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))
