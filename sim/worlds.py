"""World descriptions: loading, validation, ground-truth rasters, generated routes.

No pybullet here (see `sim.world` for building a world in PyBullet). A world is a
`WorldSpec`: static boxes and cylinders, up to N robot spawn poses and, per spawn,
a closed route of waypoints (it leaves the spawn and comes back, so loops can close).

Two kinds of world file load through `load_world`:

1. Primitive worlds, ``worlds/<name>.yaml`` (all lengths in metres, angles in degrees,
   reflectivity in 0..1 = the fraction of laser light a surface returns)::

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

   Validation is strict: unknown keys, missing fields, wrong types, non-positive
   sizes, reflectivity outside 0..1, a spawn inside or too near an obstacle, spawns
   that overlap, a route that passes within `route_clearance_m` (default 0.3 m) of an
   obstacle all raise `SimInputError` naming the file and the field path, e.g.
   ``worlds/x.yaml: walls[3].thickness: must be > 0``.

2. ROS map_server maps (a YAML with an ``image:`` key, as map_server writes it)::

       image: room.pgm        # PGM (P5 or P2, read here) or anything cv2 reads (PNG)
       resolution: 0.05
       origin: [x, y, yaw]    # yaw must be 0
       negate: 0
       occupied_thresh: 0.65
       free_thresh: 0.196
       mode: trinary          # optional
       # our optional extras: name, wall_height, reflectivity

   A pixel's occupancy is p = (255 - v) / 255 (v / 255 when negated); p >
   occupied_thresh is occupied, p < free_thresh free, else unknown. Occupied cells
   become boxes, merged greedily into maximal rectangles (`cells_to_rects`); unknown
   cells are no bodies but are never driven through. Spawns and routes are generated.

Generated spawns and routes (map_server maps, or a YAML without them), seeded by
`seed`: the free space is rasterised, its clearance taken from a distance
transform; spawns are drawn in the largest connected region with clearance, apart
from each other; each route visits a few far-apart goals of the free space (a short
tour through them), planned with A* on the clearance-inflated grid (a cost that
prefers corridor centres), then simplified to line-of-sight waypoints. Generated
routes pass the same exact clearance check as hand-written ones. Planning grids hold
at most about 1e6 cells (bigger maps are planned on coarser cells); A* runs in numba
(compiled on first use, cached). Where a map is too
tight for 0.3 m, the clearance steps down (0.25, 0.2, 0.15 m) and
`WorldSpec.route_clearance_m` says what the routes keep.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numba
import numpy as np
import yaml
from scipy import ndimage

from sim.errors import SimInputError
from sim.paths import WORLDS_DIR

ROBOT_RADIUS_M = 0.105  # TurtleBot3 Burger footprint radius
ROUTE_CLEARANCE_M = 0.3  # routes keep at least this much from every obstacle
MIN_HEIGHT_M = 0.2  # obstacles at least this tall block the laser (LDS-01 at ~0.18 m)
DEFAULT_NUM_SPAWNS = 4
MAP_WALL_HEIGHT_M = 0.5
MAP_REFLECTIVITY = 0.7
_ROUTE_SAMPLE_M = 0.02  # spacing of the points at which a route's clearance is checked
_EPS = 1e-7
_PLAN_CELLS = 1_000_000  # planning grids are coarsened to at most about this many cells

_DEFAULTS = {
    "wall": {"thickness": 0.1, "height": 0.5, "reflectivity": 0.85},
    "box": {"height": 0.5, "reflectivity": 0.5},
    "cylinder": {"height": 0.5, "reflectivity": 0.5},
}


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


# --------------------------------------------------------------------------- loading


def world_names() -> list[str]:
    """Names of the worlds shipped in `worlds/`."""
    return sorted(p.stem for p in WORLDS_DIR.glob("*.yaml"))


def resolve_world_path(name_or_path: str | Path) -> Path:
    """`worlds/<name>.yaml` for a bare name, else the path itself.

    Raises:
        SimInputError: no such world or file.
    """
    text = str(name_or_path)
    path = Path(text)
    if path.suffix in (".yaml", ".yml") or path.parent != Path(".") or path.exists():
        if not path.is_file() and path.parent == Path(".") and (WORLDS_DIR / path.name).is_file():
            return WORLDS_DIR / path.name
        if not path.is_file():
            raise SimInputError(f"{path}: world file not found")
        return path
    candidate = WORLDS_DIR / f"{text}.yaml"
    if not candidate.is_file():
        raise SimInputError(f"world {text!r} not found; known worlds: {', '.join(world_names())}")
    return candidate


def load_world(
    name_or_path: str | Path,
    *,
    num_robots: int | None = None,
    seed: int | None = 0,
    route_clearance_m: float = ROUTE_CLEARANCE_M,
    robot_radius_m: float = ROBOT_RADIUS_M,
) -> WorldSpec:
    """Load and validate a world (primitive YAML or map_server map).

    Args:
        name_or_path: a name in `worlds/` (`lab`, `loop`, `office`, `maze`) or a path.
        num_robots: keep the first `num_robots` spawns and routes (generate that many
            where they are generated); None keeps all (4 when generated).
        seed: seeds the generated spawns and routes (unused where the file gives them);
            None means 0, so a world never depends on entropy.
        route_clearance_m: clearance every route must keep from every obstacle.
        robot_radius_m: footprint radius, for spawn overlap and spawn-in-wall checks.

    Returns:
        The validated `WorldSpec`.

    Raises:
        SimInputError: naming the file and field for any bad content, or when
            `num_robots` exceeds the spawns available.
    """
    path = resolve_world_path(name_or_path)
    seed = 0 if seed is None else int(seed)
    if num_robots is not None and (isinstance(num_robots, bool) or not isinstance(num_robots, (int, np.integer)) or num_robots < 1):
        raise SimInputError(f"{path}: num_robots must be an integer >= 1, got {num_robots!r}")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise SimInputError(f"{path}: not valid YAML: {exc}".replace("\n", " ")) from None
    except UnicodeDecodeError:
        raise SimInputError(f"{path}: not a text YAML file") from None
    if not isinstance(data, dict):
        raise SimInputError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    ctx = _Ctx(str(path), robot_radius_m, route_clearance_m)
    if "image" in data:
        spec, free = _load_mapserver(ctx, path, data)
        spec.spawns, spec.routes, spec.route_clearance_m = _generate(
            ctx, spec, free, num_robots or DEFAULT_NUM_SPAWNS, seed
        )
        spec.generated = True
        return spec
    spec, raw_spawns, raw_routes = _parse_primitive(ctx, path, data)
    if raw_spawns is None:
        if raw_routes is not None:
            raise SimInputError(f"{path}: routes: given without spawns")
        free, res, origin = _free_grid_of(spec)
        spec.spawns, spec.routes, spec.route_clearance_m = _generate(
            ctx, spec, (free, res, origin), num_robots or DEFAULT_NUM_SPAWNS, seed
        )
        spec.generated = True
        return spec
    spec.spawns = _check_spawns(ctx, spec, raw_spawns)
    if num_robots is not None and num_robots > len(spec.spawns):
        raise SimInputError(
            f"{path}: spawns: the world has {len(spec.spawns)} spawns, num_robots={num_robots} asks for more"
        )
    if raw_routes is None:
        free, res, origin = _free_grid_of(spec)
        keep = spec.spawns[: num_robots or len(spec.spawns)]
        spec.spawns, spec.routes, spec.route_clearance_m = _generate(
            ctx, spec, (free, res, origin), len(keep), seed, fixed_spawns=keep
        )
        spec.generated = True
    else:
        spec.routes = _check_routes(ctx, spec, raw_routes)
    if num_robots is not None:
        spec.spawns, spec.routes = spec.spawns[:num_robots], spec.routes[:num_robots]
    return spec


@dataclass
class _Ctx:
    file: str
    robot_radius_m: float
    route_clearance_m: float

    def fail(self, where: str, msg: str) -> SimInputError:
        return SimInputError(f"{self.file}: {where}: {msg}" if where else f"{self.file}: {msg}")


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _mapping(ctx: _Ctx, obj: Any, where: str, required: tuple[str, ...], optional: tuple[str, ...]) -> dict:
    if not isinstance(obj, dict):
        raise ctx.fail(where, f"expected a mapping, got {type(obj).__name__}")
    for key in obj:
        if key not in required and key not in optional:
            allowed = ", ".join(required + optional)
            raise ctx.fail(f"{where}.{key}" if where else str(key), f"unknown key (allowed: {allowed})")
    for key in required:
        if key not in obj:
            raise ctx.fail(f"{where}.{key}" if where else key, "missing required field")
    return obj


def _number(ctx: _Ctx, v: Any, where: str, *, positive: bool = False, unit: bool = False) -> float:
    if not _is_num(v):
        raise ctx.fail(where, f"expected a number, got {type(v).__name__} {v!r}")
    x = float(v)
    if not math.isfinite(x):
        raise ctx.fail(where, f"must be finite, got {v!r}")
    if positive and not x > 0:
        raise ctx.fail(where, f"must be > 0, got {v!r}")
    if unit and not 0.0 <= x <= 1.0:
        raise ctx.fail(where, f"must be in [0, 1], got {v!r}")
    return x


def _vector(ctx: _Ctx, v: Any, where: str, n: int) -> np.ndarray:
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise ctx.fail(where, f"expected a list of {n} numbers, got {v!r}")
    return np.array([_number(ctx, x, f"{where}[{i}]") for i, x in enumerate(v)], dtype=np.float64)


def _list(ctx: _Ctx, v: Any, where: str) -> list:
    if not isinstance(v, list):
        raise ctx.fail(where, f"expected a list, got {type(v).__name__}")
    return v


def _parse_primitive(ctx: _Ctx, path: Path, data: dict) -> tuple[WorldSpec, list | None, list | None]:
    keys = ("name", "description", "bounds", "defaults", "walls", "boxes", "cylinders", "spawns", "routes")
    _mapping(ctx, data, "", (), keys)
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not name:
        raise ctx.fail("name", f"expected a non-empty string, got {name!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ctx.fail("description", f"expected a string, got {type(description).__name__}")
    defaults = {k: dict(v) for k, v in _DEFAULTS.items()}
    if "defaults" in data:
        d = _mapping(ctx, data["defaults"], "defaults", (), tuple(_DEFAULTS))
        for kind, given in d.items():
            given = _mapping(ctx, given, f"defaults.{kind}", (), tuple(_DEFAULTS[kind]))
            for key, v in given.items():
                defaults[kind][key] = _number(ctx, v, f"defaults.{kind}.{key}", positive=key != "reflectivity", unit=key == "reflectivity")

    def common(entry: dict, where: str, kind: str) -> dict:
        out = {}
        for key, dflt in defaults[kind].items():
            out[key] = _number(ctx, entry[key], f"{where}.{key}", positive=key != "reflectivity", unit=key == "reflectivity") if key in entry else dflt
        return out

    boxes: list[Box] = []
    for i, w in enumerate(_list(ctx, data.get("walls", []), "walls")):
        where = f"walls[{i}]"
        opt = ("thickness", "height", "reflectivity")
        if isinstance(w, dict) and "points" in w:
            _mapping(ctx, w, where, ("points",), ("closed",) + opt)
            pts_raw = _list(ctx, w["points"], f"{where}.points")
            if len(pts_raw) < 2:
                raise ctx.fail(f"{where}.points", "needs at least 2 points")
            pts = [_vector(ctx, p, f"{where}.points[{k}]", 2) for k, p in enumerate(pts_raw)]
            closed = w.get("closed", False)
            if not isinstance(closed, bool):
                raise ctx.fail(f"{where}.closed", f"expected true or false, got {closed!r}")
            if closed:
                pts.append(pts[0])
            segs = list(zip(pts[:-1], pts[1:]))
        else:
            _mapping(ctx, w, where, ("start", "end"), opt)
            segs = [(_vector(ctx, w["start"], f"{where}.start", 2), _vector(ctx, w["end"], f"{where}.end", 2))]
        props = common(w, where, "wall")
        for a, b in segs:
            length = float(np.linalg.norm(b - a))
            if length < 1e-9:
                raise ctx.fail(where, f"a segment has zero length at {a.tolist()}")
            mid = (a + b) / 2
            boxes.append(Box(float(mid[0]), float(mid[1]), length + props["thickness"], props["thickness"],
                             math.atan2(b[1] - a[1], b[0] - a[0]), props["height"], props["reflectivity"]))
    for i, b in enumerate(_list(ctx, data.get("boxes", []), "boxes")):
        where = f"boxes[{i}]"
        _mapping(ctx, b, where, ("center", "size"), ("yaw_deg", "height", "reflectivity"))
        c = _vector(ctx, b["center"], f"{where}.center", 2)
        size = _vector(ctx, b["size"], f"{where}.size", 2)
        for k in range(2):
            if not size[k] > 0:
                raise ctx.fail(f"{where}.size[{k}]", f"must be > 0, got {size[k]:g}")
        yaw = math.radians(_number(ctx, b["yaw_deg"], f"{where}.yaw_deg")) if "yaw_deg" in b else 0.0
        props = common(b, where, "box")
        boxes.append(Box(float(c[0]), float(c[1]), float(size[0]), float(size[1]), yaw, props["height"], props["reflectivity"]))
    cylinders: list[Cylinder] = []
    for i, cy in enumerate(_list(ctx, data.get("cylinders", []), "cylinders")):
        where = f"cylinders[{i}]"
        _mapping(ctx, cy, where, ("center", "radius"), ("height", "reflectivity"))
        c = _vector(ctx, cy["center"], f"{where}.center", 2)
        r = _number(ctx, cy["radius"], f"{where}.radius", positive=True)
        props = common(cy, where, "cylinder")
        cylinders.append(Cylinder(float(c[0]), float(c[1]), r, props["height"], props["reflectivity"]))

    if "bounds" in data:
        bv = _vector(ctx, data["bounds"], "bounds", 4)
        if not (bv[0] < bv[2] and bv[1] < bv[3]):
            raise ctx.fail("bounds", f"need xmin < xmax and ymin < ymax, got {bv.tolist()}")
        bounds = tuple(float(v) for v in bv)
    elif boxes or cylinders:
        bounds = _extent(boxes, cylinders)
    else:
        raise ctx.fail("", "a world needs obstacles or explicit bounds")
    spec = WorldSpec(name=name, source=path, bounds=bounds, boxes=boxes, cylinders=cylinders,
                     description=description, route_clearance_m=ctx.route_clearance_m)
    spawns = _list(ctx, data["spawns"], "spawns") if "spawns" in data else None
    routes = _list(ctx, data["routes"], "routes") if "routes" in data else None
    return spec, spawns, routes


def _extent(boxes: list[Box], cylinders: list[Cylinder]) -> tuple[float, float, float, float]:
    pts = [b.corners() for b in boxes]
    pts += [np.array([[c.x - c.radius, c.y - c.radius], [c.x + c.radius, c.y + c.radius]]) for c in cylinders]
    allp = np.concatenate(pts)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


def _check_spawns(ctx: _Ctx, spec: WorldSpec, raw: list) -> list[np.ndarray]:
    if not raw:
        raise ctx.fail("spawns", "empty list (omit the key to have spawns generated)")
    spawns = []
    for i, s in enumerate(raw):
        where = f"spawns[{i}]"
        _mapping(ctx, s, where, ("xy",), ("yaw_deg",))
        xy = _vector(ctx, s["xy"], f"{where}.xy", 2)
        yaw = math.radians(_number(ctx, s["yaw_deg"], f"{where}.yaw_deg")) if "yaw_deg" in s else 0.0
        spawns.append(np.array([xy[0], xy[1], _wrap(yaw)]))
    xy = np.array([s[:2] for s in spawns])
    dist = distance_to_obstacles(spec, xy)
    xmin, ymin, xmax, ymax = spec.bounds
    for i, d in enumerate(dist):
        where = f"spawns[{i}].xy"
        if not (xmin <= xy[i, 0] <= xmax and ymin <= xy[i, 1] <= ymax):
            raise ctx.fail(where, f"{xy[i].tolist()} lies outside the world bounds {list(spec.bounds)}")
        if d < ctx.robot_radius_m:
            raise ctx.fail(where, f"{xy[i].tolist()} is inside an obstacle (robot footprint {ctx.robot_radius_m} m, "
                                  f"nearest obstacle {d:.3f} m)")
        if d < ctx.route_clearance_m:
            raise ctx.fail(where, f"{xy[i].tolist()} is {d:.3f} m from an obstacle, need >= {ctx.route_clearance_m} m")
    min_sep = 2 * ctx.robot_radius_m + 0.05
    for i, j in itertools.combinations(range(len(spawns)), 2):
        sep = float(np.linalg.norm(xy[i] - xy[j]))
        if sep < min_sep:
            raise ctx.fail(f"spawns[{j}].xy", f"overlaps spawns[{i}] ({sep:.3f} m apart, need >= {min_sep:.3f} m)")
    return spawns


def _check_routes(ctx: _Ctx, spec: WorldSpec, raw: list) -> list[np.ndarray]:
    if len(raw) != len(spec.spawns):
        raise ctx.fail("routes", f"{len(raw)} routes for {len(spec.spawns)} spawns; give one route per spawn")
    routes = []
    for i, r in enumerate(raw):
        where = f"routes[{i}]"
        pts = [_vector(ctx, p, f"{where}[{k}]", 2) for k, p in enumerate(_list(ctx, r, where))]
        start = spec.spawns[i][:2]
        if not pts or np.linalg.norm(pts[0] - start) > 1e-6:
            pts.insert(0, start.copy())
        if np.linalg.norm(pts[-1] - start) > 1e-6:
            pts.append(start.copy())
        route = np.array(pts)
        if len(route) < 3 or np.linalg.norm(np.diff(route, axis=0), axis=1).sum() < 0.1:
            raise ctx.fail(where, "the route never leaves its spawn; give at least one waypoint away from it")
        routes.append(route)
        check_route_clearance(spec, route, ctx.route_clearance_m, where=f"{ctx.file}: {where}")
    return routes


def check_route_clearance(spec: WorldSpec, route: np.ndarray, clearance_m: float, *, where: str = "route") -> float:
    """Check that every point of a route keeps `clearance_m` from every obstacle.

    Args:
        spec: the world.
        route: (K, 2) waypoints.
        clearance_m: required clearance (m).
        where: prefix of the error message (file and field).

    Returns:
        The route's smallest clearance (m), sampled every 2 cm.

    Raises:
        SimInputError: naming the segment, the point and its clearance.
    """
    pts, seg = _sample_route(route)
    dist = distance_to_obstacles(spec, pts)
    k = int(np.argmin(dist))
    if dist[k] < clearance_m:
        # report the first segment that fails, at its worst point
        first = seg[int(np.flatnonzero(dist < clearance_m)[0])]
        k = int(np.flatnonzero(seg == first)[np.argmin(dist[seg == first])])
        what = "passes through an obstacle" if dist[k] < 0 else f"comes {dist[k]:.3f} m from an obstacle, need >= {clearance_m} m"
        p = np.round(pts[k], 3).tolist()
        s = int(seg[k])
        raise SimInputError(f"{where}: segment {s} ({np.round(route[s], 3).tolist()} -> "
                            f"{np.round(route[s + 1], 3).tolist()}) {what} at {p}")
    return float(dist[k])


def _sample_route(route: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points every ~2 cm along a polyline and the segment index of each."""
    pts, seg = [], []
    for s in range(len(route) - 1):
        a, b = route[s], route[s + 1]
        n = max(2, int(math.ceil(np.linalg.norm(b - a) / _ROUTE_SAMPLE_M)) + 1)
        t = np.linspace(0.0, 1.0, n)[:, None]
        pts.append(a + t * (b - a))
        seg.append(np.full(n, s))
    return np.concatenate(pts), np.concatenate(seg)


def _wrap(a: float) -> float:
    return float((a + math.pi) % (2 * math.pi) - math.pi)


# --------------------------------------------------------------------------- geometry


def distance_to_obstacles(spec: WorldSpec, xy: np.ndarray, *, min_height_m: float = 0.0) -> np.ndarray:
    """Exact distance from each point to the nearest obstacle (negative inside one).

    Args:
        spec: the world.
        xy: (N, 2) world points.
        min_height_m: ignore obstacles lower than this.

    Returns:
        float64 (N,); +inf where the world has no obstacles.
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    best = np.full(len(xy), np.inf)
    boxes = [b for b in spec.boxes if b.height >= min_height_m]
    if boxes:
        prm = np.array([[b.x, b.y, b.sx / 2, b.sy / 2, math.cos(b.yaw), math.sin(b.yaw)] for b in boxes])
        chunk = max(1, 2_000_000 // len(boxes))
        for i in range(0, len(xy), chunk):
            p = xy[i:i + chunk]
            dx = p[:, 0:1] - prm[:, 0]
            dy = p[:, 1:2] - prm[:, 1]
            # point in each box's frame, folded into the first quadrant
            u = np.abs(dx * prm[:, 4] + dy * prm[:, 5]) - prm[:, 2]
            v = np.abs(-dx * prm[:, 5] + dy * prm[:, 4]) - prm[:, 3]
            outside = np.hypot(np.maximum(u, 0), np.maximum(v, 0))
            inside = np.minimum(np.maximum(u, v), 0)
            best[i:i + chunk] = np.minimum(best[i:i + chunk], (outside + inside).min(axis=1))
    cyl = [c for c in spec.cylinders if c.height >= min_height_m]
    if cyl:
        prm = np.array([[c.x, c.y, c.radius] for c in cyl])
        d = np.hypot(xy[:, 0:1] - prm[:, 0], xy[:, 1:2] - prm[:, 1]) - prm[:, 2]
        best = np.minimum(best, d.min(axis=1))
    return best


def rasterize(
    spec: WorldSpec,
    resolution_m: float,
    origin_xy: tuple[float, float] | None = None,
    shape: tuple[int, int] | None = None,
    *,
    min_height_m: float = MIN_HEIGHT_M,
) -> tuple[np.ndarray, tuple[float, float]]:
    """Ground-truth occupancy raster: every cell that any obstacle covers (area > 0).

    Args:
        spec: the world.
        resolution_m: cell size (m).
        origin_xy: world (x, y) of the lower-left corner of cell [0, 0]; default the
            lower-left corner of `spec.bounds`.
        shape: (ny, nx); default: enough cells to reach the upper-right of the bounds.
        min_height_m: obstacles lower than this are left out (default 0.2 m: what the
            laser, about 0.18 m above the floor, sees).

    Returns:
        (occ bool [ny, nx] with row = y from the lower-left, origin_xy).

    Raises:
        SimInputError: resolution not > 0 or a bad shape.
    """
    if not (_is_num(resolution_m) and math.isfinite(resolution_m) and resolution_m > 0):
        raise SimInputError(f"rasterize: resolution_m must be > 0, got {resolution_m!r}")
    res = float(resolution_m)
    xmin, ymin, xmax, ymax = spec.bounds
    ox, oy = (xmin, ymin) if origin_xy is None else (float(origin_xy[0]), float(origin_xy[1]))
    if shape is None:
        shape = (max(1, int(math.ceil((ymax - oy) / res - 1e-9))), max(1, int(math.ceil((xmax - ox) / res - 1e-9))))
    ny, nx = int(shape[0]), int(shape[1])
    if ny < 1 or nx < 1:
        raise SimInputError(f"rasterize: shape must be positive, got {shape!r}")
    occ = np.zeros((ny, nx), dtype=bool)
    for b in spec.boxes:
        if b.height >= min_height_m:
            _raster_box(occ, b, res, ox, oy)
    for c in spec.cylinders:
        if c.height >= min_height_m:
            _raster_cylinder(occ, c, res, ox, oy)
    return occ, (ox, oy)


def _index_range(lo: float, hi: float, o: float, res: float, n: int) -> tuple[int, int]:
    """Cells [i0, i1) whose interval overlaps (lo, hi) with positive length."""
    i0 = max(0, int(math.floor((lo - o) / res + 1e-9)))
    i1 = min(n, int(math.ceil((hi - o) / res - 1e-9)))
    return i0, i1


def _raster_box(occ: np.ndarray, b: Box, res: float, ox: float, oy: float) -> None:
    ny, nx = occ.shape
    c, s = math.cos(b.yaw), math.sin(b.yaw)
    hx, hy = b.sx / 2, b.sy / 2
    ex = hx * abs(c) + hy * abs(s)  # half extent of the box along world x
    ey = hx * abs(s) + hy * abs(c)
    ix0, ix1 = _index_range(b.x - ex, b.x + ex, ox, res, nx)
    iy0, iy1 = _index_range(b.y - ey, b.y + ey, oy, res, ny)
    if ix0 >= ix1 or iy0 >= iy1:
        return
    if min(abs(c), abs(s)) < 1e-12:  # axis-aligned: the bounding range is exact
        occ[iy0:iy1, ix0:ix1] = True
        return
    # separating axis test of each cell square against the rotated rectangle
    cx = ox + (np.arange(ix0, ix1) + 0.5) * res
    cy = oy + (np.arange(iy0, iy1) + 0.5) * res
    dx = cx[None, :] - b.x
    dy = cy[:, None] - b.y
    half_cell = res / 2 * (abs(c) + abs(s))
    gap_u = np.abs(dx * c + dy * s) - (hx + half_cell)
    gap_v = np.abs(-dx * s + dy * c) - (hy + half_cell)
    occ[iy0:iy1, ix0:ix1] |= (gap_u < -_EPS) & (gap_v < -_EPS)


def _raster_cylinder(occ: np.ndarray, cyl: Cylinder, res: float, ox: float, oy: float) -> None:
    ny, nx = occ.shape
    ix0, ix1 = _index_range(cyl.x - cyl.radius, cyl.x + cyl.radius, ox, res, nx)
    iy0, iy1 = _index_range(cyl.y - cyl.radius, cyl.y + cyl.radius, oy, res, ny)
    if ix0 >= ix1 or iy0 >= iy1:
        return
    x0 = ox + np.arange(ix0, ix1) * res
    y0 = oy + np.arange(iy0, iy1) * res
    # nearest point of each cell square to the centre
    qx = np.clip(cyl.x, x0, x0 + res)
    qy = np.clip(cyl.y, y0, y0 + res)
    d2 = (qx[None, :] - cyl.x) ** 2 + (qy[:, None] - cyl.y) ** 2
    occ[iy0:iy1, ix0:ix1] |= d2 < (cyl.radius - _EPS) ** 2


# --------------------------------------------------------------------------- map_server maps


def cells_to_rects(occ: np.ndarray) -> np.ndarray:
    """Cover the True cells of a grid exactly with few axis-aligned rectangles.

    Greedy maximal rectangles: take the first uncovered cell in row-major order,
    cover the largest rectangle of uncovered cells that has it as its lower-left
    corner, repeat.

    Args:
        occ: bool [ny, nx].

    Returns:
        int64 (R, 4): ix, iy, width, height in cells; disjoint, union = occ.
    """
    occ = np.asarray(occ, dtype=bool)
    todo = occ.copy()
    ny, nx = todo.shape
    rects = []
    iys, ixs = np.nonzero(todo)
    for iy, ix in zip(iys.tolist(), ixs.tolist()):
        if not todo[iy, ix]:
            continue
        # the largest rectangle with this cell as its lower-left corner: for each
        # height, the width is the shortest run of the rows so far
        width = _run_length(todo[iy, ix:])
        best_area, best = 0, (ix, iy, 1, 1)
        h = 0
        while iy + h < ny and todo[iy + h, ix]:
            width = min(width, _run_length(todo[iy + h, ix:ix + width]))
            h += 1
            if width * h > best_area:
                best_area, best = width * h, (ix, iy, width, h)
        bx, by, bw, bh = best
        todo[by:by + bh, bx:bx + bw] = False
        rects.append(best)
    return np.array(rects, dtype=np.int64).reshape(-1, 4)


def _run_length(row: np.ndarray) -> int:
    stop = np.flatnonzero(~row)
    return int(stop[0]) if stop.size else int(row.size)


def read_pgm(path: Path) -> np.ndarray:
    """Read a binary (P5) or ASCII (P2) PGM as uint8, top row first.

    Raises:
        SimInputError: not a PGM, a bad header, or truncated pixel data.
    """
    data = Path(path).read_bytes()
    magic = data[:2]
    if magic not in (b"P5", b"P2"):
        raise SimInputError(f"{path}: not a PGM file (magic {magic!r}, expected b'P5' or b'P2')")
    fields: list[int] = []
    pos = 2
    while len(fields) < 3:
        while pos < len(data) and data[pos:pos + 1].isspace():
            pos += 1
        if pos < len(data) and data[pos:pos + 1] == b"#":
            while pos < len(data) and data[pos:pos + 1] not in (b"\n", b"\r"):
                pos += 1
            continue
        start = pos
        while pos < len(data) and data[pos:pos + 1].isdigit():
            pos += 1
        if start == pos:
            raise SimInputError(f"{path}: PGM header: expected width, height and maxval, the file ends or has "
                                f"{data[pos:pos + 10]!r} at byte {pos}")
        fields.append(int(data[start:pos]))
    width, height, maxval = fields
    if width < 1 or height < 1 or not 0 < maxval < 65536:
        raise SimInputError(f"{path}: PGM header: bad width/height/maxval {width} {height} {maxval}")
    n = width * height
    if magic == b"P5":
        pos += 1  # exactly one whitespace byte ends the header
        bpp = 1 if maxval < 256 else 2
        raw = data[pos:pos + n * bpp]
        if len(raw) < n * bpp:
            raise SimInputError(f"{path}: truncated PGM: {width}x{height} needs {n * bpp} bytes of pixels, "
                                f"the file has {len(raw)}")
        px = np.frombuffer(raw, dtype=np.uint8 if bpp == 1 else ">u2").astype(np.int64)
    else:
        tokens = data[pos:].split()
        if len(tokens) < n:
            raise SimInputError(f"{path}: truncated PGM: {width}x{height} needs {n} values, the file has {len(tokens)}")
        try:
            px = np.array([int(t) for t in tokens[:n]], dtype=np.int64)
        except ValueError:
            raise SimInputError(f"{path}: P2 PGM has a non-integer pixel value") from None
    if px.max(initial=0) > maxval:
        raise SimInputError(f"{path}: PGM pixel value {int(px.max())} exceeds maxval {maxval}")
    return np.round(px.reshape(height, width) * (255.0 / maxval)).astype(np.uint8)


def _read_image(ctx: _Ctx, path: Path) -> np.ndarray:
    if not path.is_file():
        raise ctx.fail("image", f"image file {path} not found")
    with open(path, "rb") as f:
        head = f.read(2)
    if path.suffix.lower() == ".pgm" or head in (b"P5", b"P2"):
        return read_pgm(path)
    import cv2  # heavy import, only for non-PGM images

    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise ctx.fail("image", f"{path} is not an image OpenCV can read")
    return img


def _load_mapserver(ctx: _Ctx, path: Path, data: dict) -> tuple[WorldSpec, tuple[np.ndarray, float, tuple[float, float]]]:
    req = ("image", "resolution", "origin")
    opt = ("negate", "occupied_thresh", "free_thresh", "mode", "name", "wall_height", "reflectivity")
    _mapping(ctx, data, "", req, opt)
    if not isinstance(data["image"], str) or not data["image"]:
        raise ctx.fail("image", f"expected a file name, got {data['image']!r}")
    res = _number(ctx, data["resolution"], "resolution", positive=True)
    origin = _vector(ctx, data["origin"], "origin", 3)
    if abs(origin[2]) > 1e-9:
        raise ctx.fail("origin[2]", f"a rotated map origin (yaw {origin[2]}) is not supported; rotate the image")
    negate = data.get("negate", 0)
    if isinstance(negate, bool):
        negate = int(negate)
    if negate not in (0, 1):
        raise ctx.fail("negate", f"must be 0 or 1, got {negate!r}")
    occ_t = _number(ctx, data.get("occupied_thresh", 0.65), "occupied_thresh", unit=True)
    free_t = _number(ctx, data.get("free_thresh", 0.196), "free_thresh", unit=True)
    if not free_t < occ_t:
        raise ctx.fail("free_thresh", f"must be below occupied_thresh ({free_t} >= {occ_t})")
    if "mode" in data and data["mode"] not in ("trinary", "scale", "raw"):
        raise ctx.fail("mode", f"must be trinary, scale or raw, got {data['mode']!r}")
    height = _number(ctx, data.get("wall_height", MAP_WALL_HEIGHT_M), "wall_height", positive=True)
    refl = _number(ctx, data.get("reflectivity", MAP_REFLECTIVITY), "reflectivity", unit=True)
    name = data.get("name", path.stem)
    if not isinstance(name, str):
        raise ctx.fail("name", f"expected a string, got {name!r}")
    img_path = Path(data["image"])
    if not img_path.is_absolute():
        img_path = path.parent / img_path
    img = _read_image(ctx, img_path)
    v = img.astype(np.float64)[::-1]  # top row first on disk; row = y from the lower-left here
    p = v / 255.0 if negate else (255.0 - v) / 255.0
    occupied = p > occ_t
    free = p < free_t
    ox, oy = float(origin[0]), float(origin[1])
    boxes = [Box(ox + (ix + w / 2) * res, oy + (iy + h / 2) * res, w * res, h * res, 0.0, height, refl)
             for ix, iy, w, h in cells_to_rects(occupied).tolist()]
    ny, nx = occupied.shape
    factor = int(math.ceil(math.sqrt(free.size / _PLAN_CELLS)))
    if factor > 1:  # plan on a coarser grid: a coarse cell is free only if all its cells are
        py, px = -ny % factor, -nx % factor
        f = np.pad(free, ((0, py), (0, px)), constant_values=False)
        free = f.reshape(f.shape[0] // factor, factor, f.shape[1] // factor, factor).all(axis=(1, 3))
    spec = WorldSpec(name=name, source=path, bounds=(ox, oy, ox + nx * res, oy + ny * res), boxes=boxes,
                     route_clearance_m=ctx.route_clearance_m)
    return spec, (free, res * factor, (ox, oy))


# --------------------------------------------------------------------------- generated spawns and routes


def _free_grid_of(spec: WorldSpec) -> tuple[np.ndarray, float, tuple[float, float]]:
    """Free space of a primitive world (all obstacles, any height) on a planning grid."""
    w, h = spec.size_m
    res = max(0.05, math.sqrt(w * h / _PLAN_CELLS))
    occ, origin = rasterize(spec, res, min_height_m=0.0)
    return ~occ, res, origin


def _generate(
    ctx: _Ctx,
    spec: WorldSpec,
    free_grid: tuple[np.ndarray, float, tuple[float, float]],
    n: int,
    seed: int,
    fixed_spawns: list[np.ndarray] | None = None,
) -> tuple[list[np.ndarray], list[np.ndarray], float]:
    """Spawns (unless fixed) and closed routes on the free space, seeded.

    Tries route clearances 0.3, 0.25, 0.2, 0.15 m (never above the one asked for)
    and returns the first that works.
    """
    free, res, origin = free_grid
    free = np.pad(free, 1, constant_values=False)  # the grid's edge counts as a wall
    origin = (origin[0] - res, origin[1] - res)
    clearance = ndimage.distance_transform_edt(free) * res
    levels = [c for c in (ctx.route_clearance_m, 0.25, 0.2, 0.15) if c <= ctx.route_clearance_m]
    last_err = "no free space"
    for c in levels:
        rng = np.random.default_rng(seed)
        # a point within a cell whose centre has clearance d keeps at least d - res*sqrt(2),
        # and the line-of-sight samples lie res/3 apart
        drivable = clearance >= c + 1.6 * res
        labels, count = ndimage.label(drivable, structure=np.ones((3, 3)))
        if count == 0:
            last_err = f"no free space with {c} m clearance"
            continue
        sizes = np.bincount(labels.ravel())[1:]
        region = labels == (1 + int(np.argmax(sizes)))
        planner = _Planner(region, clearance, res, origin)
        try:
            if fixed_spawns is not None:
                spawn_xy = np.array([s[:2] for s in fixed_spawns])
                cells = planner.cell_of(spawn_xy)
                outside = [i for i, cell in enumerate(cells) if not (planner.inside(cell) and region[cell[1], cell[0]])]
                if outside:
                    last_err = (f"spawns[{outside[0]}] is not in the largest free region with {c} m clearance "
                                f"(give routes, or move the spawn)")
                    continue
            else:
                spawn_xy = _draw_spawns(planner, region, clearance, c, n, rng, ctx)
            routes = [planner.tour(xy, rng) for xy in spawn_xy]
        except _NoRoute as exc:
            last_err = str(exc)
            continue
        for i, r in enumerate(routes):
            check_route_clearance(spec, r, c, where=f"{ctx.file}: generated routes[{i}]")
        if fixed_spawns is not None:
            spawns = [s.copy() for s in fixed_spawns]
        else:
            spawns = [np.array([r[0, 0], r[0, 1], math.atan2(r[1, 1] - r[0, 1], r[1, 0] - r[0, 0])]) for r in routes]
        return spawns, routes, c
    raise ctx.fail("", f"cannot generate spawns and routes for {n} robots: {last_err}")


class _NoRoute(Exception):
    pass


def _draw_spawns(planner: "_Planner", region: np.ndarray, clearance: np.ndarray, c: float, n: int,
                 rng: np.random.Generator, ctx: _Ctx) -> np.ndarray:
    """n spawn points in `region` with spare clearance, as far apart as the space allows."""
    roomy = region & (clearance >= max(c + 1.6 * planner.res, 0.45))
    cand = np.argwhere(roomy if roomy.any() else region)[:, ::-1]  # (ix, iy)
    xy_all = planner.centre_of(cand)
    min_sep = 2 * ctx.robot_radius_m + 0.05
    for sep in (2.0, 1.5, 1.0, 0.7, 0.5, min_sep):
        chosen: list[np.ndarray] = []
        pool = xy_all[rng.permutation(len(xy_all))[:5000]]
        for p in pool:
            if all(np.linalg.norm(p - q) >= sep for q in chosen):
                chosen.append(p)
                if len(chosen) == n:
                    return np.array(chosen)
    raise _NoRoute(f"the free space holds fewer than {n} spawns {min_sep:.2f} m apart")


class _Planner:
    """A* and line-of-sight on the clearance-inflated planning grid."""

    def __init__(self, region: np.ndarray, clearance: np.ndarray, res: float, origin: tuple[float, float]):
        self.region = region
        self.res = res
        self.origin = np.asarray(origin, dtype=np.float64)
        # prefer corridor centres: steps near walls cost up to 3x
        pref = 0.8
        self.cost = 1.0 + 2.0 * np.clip((pref - clearance) / pref, 0.0, 1.0)
        self.cells = np.argwhere(region)[:, ::-1]

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        return np.floor((np.asarray(xy) - self.origin) / self.res).astype(np.int64)

    def centre_of(self, ixy: np.ndarray) -> np.ndarray:
        return (np.asarray(ixy, dtype=np.float64) + 0.5) * self.res + self.origin

    def inside(self, cell: np.ndarray) -> bool:
        return 0 <= cell[0] < self.region.shape[1] and 0 <= cell[1] < self.region.shape[0]

    def tour(self, start_xy: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A closed route from `start_xy` through a few far-apart goals and back."""
        area = len(self.cells) * self.res ** 2
        k = int(np.clip(round(area / 12.0), 3, 6))
        sample = self.cells[rng.choice(len(self.cells), size=min(len(self.cells), 3000), replace=False)]
        pts = self.centre_of(sample)
        goals: list[np.ndarray] = []
        near = np.linalg.norm(pts - start_xy, axis=1)
        for _ in range(k):
            # farthest-point sampling, randomised among the top 10 % for variety between seeds
            top = np.argsort(near)[-max(1, len(near) // 10):]
            g = pts[rng.choice(top)]
            goals.append(g)
            near = np.minimum(near, np.linalg.norm(pts - g, axis=1))
        best_len, best = np.inf, None
        for perm in itertools.permutations(range(k)):
            seq = [start_xy] + [goals[i] for i in perm] + [start_xy]
            length = sum(float(np.linalg.norm(b - a)) for a, b in zip(seq[:-1], seq[1:]))
            if length < best_len:
                best_len, best = length, seq
        # simplify leg by leg, so that a goal at the end of a dead end stays on the route
        route = [np.asarray(start_xy, dtype=np.float64)]
        for a, b in zip(best[:-1], best[1:]):
            cells = np.array(self.astar(self.cell_of(a), self.cell_of(b)))
            pts = self.centre_of(cells)
            pts[0], pts[-1] = a, b
            route.extend(self.simplify(pts)[1:])
        route = np.array(route)
        keep = np.ones(len(route), dtype=bool)  # no zero-length segments (a goal in the start's cell)
        keep[1:] = np.linalg.norm(np.diff(route, axis=0), axis=1) > 1e-9
        route = route[keep]
        route[-1] = start_xy
        if len(route) < 3:
            raise _NoRoute(f"the free space around {np.round(start_xy, 2).tolist()} is too small for a route")
        return route

    def astar(self, start: np.ndarray, goal: np.ndarray) -> list[np.ndarray]:
        """8-connected A* from cell `start` to `goal` (both (ix, iy)) within the region.

        Raises:
            _NoRoute: the goal cannot be reached.
        """
        path = _astar_grid(self.region, self.cost, int(start[0]), int(start[1]), int(goal[0]), int(goal[1]))
        if len(path) == 0:
            raise _NoRoute(f"no path between {self.centre_of(start).round(2).tolist()} and "
                           f"{self.centre_of(goal).round(2).tolist()}")
        return list(path)

    def visible(self, a: np.ndarray, b: np.ndarray) -> bool:
        """True where the straight segment between two points stays inside the region."""
        n = max(2, int(math.ceil(np.linalg.norm(b - a) / (self.res / 3))) + 1)
        t = np.linspace(0.0, 1.0, n)[:, None]
        c = self.cell_of(a + t * (b - a))
        ok = (c[:, 0] >= 0) & (c[:, 1] >= 0) & (c[:, 0] < self.region.shape[1]) & (c[:, 1] < self.region.shape[0])
        return bool(ok.all() and self.region[c[:, 1], c[:, 0]].all())

    def simplify(self, pts: np.ndarray) -> np.ndarray:
        """Keep the points of a path where line of sight ends (greedy forward)."""
        out = [pts[0]]
        i = 0
        while i < len(pts) - 1:
            j = i + 1
            while j + 1 < len(pts) and self.visible(pts[i], pts[j + 1]):
                j += 1
            out.append(pts[j])
            i = j
        return np.array(out)


# A* in numba: a Python heap managed only ~100k cells per second, too slow for a
# 50 x 50 m floor plan at 0.05 m.
_DX = np.array([1, -1, 0, 0, 1, 1, -1, -1], dtype=np.int64)
_DY = np.array([0, 0, 1, -1, 1, -1, 1, -1], dtype=np.int64)


@numba.njit(cache=True)
def _heap_push(hf, hi, size, f, i):
    if size == hf.size:  # grow by doubling
        nf = np.empty(2 * size, dtype=hf.dtype)
        ni = np.empty(2 * size, dtype=hi.dtype)
        nf[:size] = hf
        ni[:size] = hi
        hf, hi = nf, ni
    k = size
    hf[k] = f
    hi[k] = i
    while k > 0:
        parent = (k - 1) // 2
        if hf[parent] <= hf[k]:
            break
        hf[parent], hf[k] = hf[k], hf[parent]
        hi[parent], hi[k] = hi[k], hi[parent]
        k = parent
    return hf, hi, size + 1


@numba.njit(cache=True)
def _heap_pop(hf, hi, size):
    top = hi[0]
    size -= 1
    hf[0] = hf[size]
    hi[0] = hi[size]
    k = 0
    while True:
        left = 2 * k + 1
        if left >= size:
            break
        child = left
        if left + 1 < size and hf[left + 1] < hf[left]:
            child = left + 1
        if hf[k] <= hf[child]:
            break
        hf[child], hf[k] = hf[k], hf[child]
        hi[child], hi[k] = hi[k], hi[child]
        k = child
    return top, size


@numba.njit(cache=True)
def _astar_grid(region, cost, sx, sy, gx, gy):
    """Cells (ix, iy) of the cheapest 8-connected path; empty (0, 2) when there is none.

    Step cost: step length times the mean of the two cells' `cost` (>= 1), so the
    octile distance is an admissible heuristic.
    """
    ny, nx = region.shape
    n = ny * nx
    g = np.full(n, np.inf)
    came = np.full(n, -1, dtype=np.int64)
    closed = np.zeros(n, dtype=np.bool_)
    start = sy * nx + sx
    goal = gy * nx + gx
    sqrt2 = np.sqrt(2.0)
    hf = np.empty(1024, dtype=np.float64)
    hi = np.empty(1024, dtype=np.int64)
    g[start] = 0.0
    came[start] = start
    hf, hi, size = _heap_push(hf, hi, 0, 0.0, start)
    while size > 0:
        cur, size = _heap_pop(hf, hi, size)
        if closed[cur]:
            continue
        if cur == goal:
            break
        closed[cur] = True
        cy = cur // nx
        cx = cur - cy * nx
        for k in range(8):
            x = cx + _DX[k]
            y = cy + _DY[k]
            if x < 0 or y < 0 or x >= nx or y >= ny or not region[y, x]:
                continue
            nxt = y * nx + x
            if closed[nxt]:
                continue
            step = sqrt2 if k >= 4 else 1.0
            ng = g[cur] + step * 0.5 * (cost[cy, cx] + cost[y, x])
            if ng < g[nxt]:
                g[nxt] = ng
                came[nxt] = cur
                ddx = abs(x - gx)
                ddy = abs(y - gy)
                h = max(ddx, ddy) + (sqrt2 - 1.0) * min(ddx, ddy)
                hf, hi, size = _heap_push(hf, hi, size, ng + h, nxt)
    if came[goal] < 0:
        return np.empty((0, 2), dtype=np.int64)
    count = 1
    c = goal
    while c != start:
        c = came[c]
        count += 1
    out = np.empty((count, 2), dtype=np.int64)
    c = goal
    for k in range(count - 1, -1, -1):
        out[k, 0] = c % nx
        out[k, 1] = c // nx
        c = came[c]
    return out
