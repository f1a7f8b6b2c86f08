"""Checks of spawns and routes against a world's exact geometry: a spawn inside or
too near an obstacle, spawns that overlap, a route that passes within the route
clearance of an obstacle all raise `SimInputError` naming the file and field."""

from __future__ import annotations

import itertools
import math

import numpy as np

from sim.errors import SimInputError
from sim.raster import distance_to_obstacles
from sim.worldspec import WorldSpec
from sim.yamlfields import Fields

_ROUTE_SAMPLE_M = 0.02  # spacing of the points at which a route's clearance is checked


def spawn_separation_m(robot_radius_m: float) -> float:
    """The least distance between two spawns: two footprints and a 5 cm gap."""
    return 2 * robot_radius_m + 0.05


def check_spawns(fields: Fields, spec: WorldSpec, raw: list, *, robot_radius_m: float,
                 clearance_m: float) -> list[np.ndarray]:
    """Given spawns as poses, checked against the world and each other.

    Args:
        fields: readers naming the file.
        spec: the world (its obstacles and bounds).
        raw: the YAML `spawns` list.
        robot_radius_m: footprint radius.
        clearance_m: the least distance from a spawn to any obstacle.

    Returns:
        float64 (3,) x, y, yaw (wrapped to [-pi, pi)) per spawn.

    Raises:
        SimInputError: a bad entry, a spawn outside the bounds, in or near an
            obstacle, or overlapping another.
    """
    if not raw:
        raise fields.fail("spawns", "empty list (omit the key to have spawns generated)")
    spawns = []
    for i, s in enumerate(raw):
        where = f"spawns[{i}]"
        fields.mapping(s, where, ("xy",), ("yaw_deg",))
        xy = fields.vector(s["xy"], f"{where}.xy", 2)
        yaw = math.radians(fields.number(s["yaw_deg"], f"{where}.yaw_deg")) if "yaw_deg" in s else 0.0
        spawns.append(np.array([xy[0], xy[1], _wrap(yaw)]))
    xy = np.array([s[:2] for s in spawns])
    dist = distance_to_obstacles(spec, xy)
    xmin, ymin, xmax, ymax = spec.bounds
    for i, d in enumerate(dist):
        where = f"spawns[{i}].xy"
        if not (xmin <= xy[i, 0] <= xmax and ymin <= xy[i, 1] <= ymax):
            raise fields.fail(where, f"{xy[i].tolist()} lies outside the world bounds {list(spec.bounds)}")
        if d < robot_radius_m:
            raise fields.fail(where, f"{xy[i].tolist()} is inside an obstacle (robot footprint {robot_radius_m} m, "
                                     f"nearest obstacle {d:.3f} m)")
        if d < clearance_m:
            raise fields.fail(where, f"{xy[i].tolist()} is {d:.3f} m from an obstacle, need >= {clearance_m} m")
    min_sep = spawn_separation_m(robot_radius_m)
    for i, j in itertools.combinations(range(len(spawns)), 2):
        sep = float(np.linalg.norm(xy[i] - xy[j]))
        if sep < min_sep:
            raise fields.fail(f"spawns[{j}].xy", f"overlaps spawns[{i}] ({sep:.3f} m apart, need >= {min_sep:.3f} m)")
    return spawns


def check_routes(fields: Fields, spec: WorldSpec, raw: list, *, clearance_m: float) -> list[np.ndarray]:
    """Given routes, one per spawn of `spec`, closed at their spawn and checked.

    Args:
        fields: readers naming the file.
        spec: the world with its spawns set.
        raw: the YAML `routes` list.
        clearance_m: what every route keeps from every obstacle.

    Returns:
        (K, 2) waypoints per route, first and last = the spawn's xy.

    Raises:
        SimInputError: a count that is not one per spawn, a bad waypoint, a route
            that never leaves its spawn, or one that comes too near an obstacle.
    """
    if len(raw) != len(spec.spawns):
        raise fields.fail("routes", f"{len(raw)} routes for {len(spec.spawns)} spawns; give one route per spawn")
    routes = []
    for i, r in enumerate(raw):
        where = f"routes[{i}]"
        pts = [fields.vector(p, f"{where}[{k}]", 2) for k, p in enumerate(fields.items(r, where))]
        start = spec.spawns[i][:2]
        if not pts or np.linalg.norm(pts[0] - start) > 1e-6:
            pts.insert(0, start.copy())
        if np.linalg.norm(pts[-1] - start) > 1e-6:
            pts.append(start.copy())
        route = np.array(pts)
        if len(route) < 3 or np.linalg.norm(np.diff(route, axis=0), axis=1).sum() < 0.1:
            raise fields.fail(where, "the route never leaves its spawn; give at least one waypoint away from it")
        routes.append(route)
        check_route_clearance(spec, route, clearance_m, where=f"{fields.file}: {where}")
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
