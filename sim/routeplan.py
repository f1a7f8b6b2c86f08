"""Generated spawns and closed routes on a world's free space, seeded.

The free space is rasterised, its clearance taken from a distance transform;
spawns are drawn in the largest connected region with clearance, apart from each
other; each route visits a few far-apart goals of the free space (a short tour
through them), planned with A* (`sim.astar`) on the clearance-inflated grid (a cost
that prefers corridor centres), then simplified to line-of-sight waypoints.
Generated routes pass the same exact clearance check as hand-written ones.
Planning grids hold at most about `PLAN_CELLS` cells (bigger maps are planned on
coarser cells). Where a map is too tight for the clearance asked for, it steps
down (0.25, 0.2, 0.15 m) and the result says what the routes keep.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from scipy import ndimage

from sim.astar import astar_grid
from sim.raster import rasterize
from sim.routecheck import check_route_clearance, spawn_separation_m
from sim.worldspec import WorldSpec
from sim.yamlfields import Fields

PLAN_CELLS = 1_000_000  # planning grids are coarsened to at most about this many cells
_FALLBACK_CLEARANCES_M = (0.25, 0.2, 0.15)

FreeGrid = tuple[np.ndarray, float, tuple[float, float]]  # (free bool [ny, nx], cell size m, origin xy)


def free_grid_of(spec: WorldSpec) -> FreeGrid:
    """Free space of a primitive world (all obstacles, any height) on a planning grid."""
    w, h = spec.size_m
    res = max(0.05, math.sqrt(w * h / PLAN_CELLS))
    occ, origin = rasterize(spec, res, min_height_m=0.0)
    return ~occ, res, origin


def coarsen(free_grid: FreeGrid) -> FreeGrid:
    """The free grid on cells coarse enough for at most about `PLAN_CELLS` of them;
    a coarse cell is free only if all its cells are."""
    free, res, origin = free_grid
    factor = int(math.ceil(math.sqrt(free.size / PLAN_CELLS)))
    if factor <= 1:
        return free_grid
    ny, nx = free.shape
    f = np.pad(free, ((0, -ny % factor), (0, -nx % factor)), constant_values=False)
    coarse = f.reshape(f.shape[0] // factor, factor, f.shape[1] // factor, factor).all(axis=(1, 3))
    return coarse, res * factor, origin


def generate(
    fields: Fields,
    spec: WorldSpec,
    free_grid: FreeGrid,
    n: int,
    seed: int,
    *,
    clearance_m: float,
    robot_radius_m: float,
    fixed_spawns: list[np.ndarray] | None = None,
) -> tuple[list[np.ndarray], list[np.ndarray], float]:
    """Spawns (unless fixed) and closed routes on the free space, seeded.

    Args:
        fields: readers naming the file (for errors).
        spec: the world (for the exact clearance check of every route).
        free_grid: its free space on the planning grid (see `coarsen`).
        n: how many spawns to draw (ignored with `fixed_spawns`).
        seed: seeds the draw of spawns and goals.
        clearance_m: the clearance asked for; tried first, then the fallbacks below it.
        robot_radius_m: footprint radius (spawn separation).
        fixed_spawns: given spawn poses that get routes, instead of drawn ones.

    Returns:
        (spawn poses (3,), routes (K, 2) closed at their spawn, the clearance they keep).

    Raises:
        SimInputError: no clearance level gives spawns and routes.
    """
    free, res, origin = free_grid
    free = np.pad(free, 1, constant_values=False)  # the grid's edge counts as a wall
    origin = (origin[0] - res, origin[1] - res)
    clearance = ndimage.distance_transform_edt(free) * res
    levels = [c for c in (clearance_m,) + _FALLBACK_CLEARANCES_M if c <= clearance_m]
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
                spawn_xy = _draw_spawns(planner, clearance, c, n, rng, spawn_separation_m(robot_radius_m))
            routes = [planner.tour(xy, rng) for xy in spawn_xy]
        except _NoRoute as exc:
            last_err = str(exc)
            continue
        for i, r in enumerate(routes):
            check_route_clearance(spec, r, c, where=f"{fields.file}: generated routes[{i}]")
        if fixed_spawns is not None:
            spawns = [s.copy() for s in fixed_spawns]
        else:
            spawns = [np.array([r[0, 0], r[0, 1], math.atan2(r[1, 1] - r[0, 1], r[1, 0] - r[0, 0])]) for r in routes]
        return spawns, routes, c
    raise fields.fail("", f"cannot generate spawns and routes for {n} robots: {last_err}")


class _NoRoute(Exception):
    pass


def _draw_spawns(planner: _Planner, clearance: np.ndarray, c: float, n: int,
                 rng: np.random.Generator, min_sep: float) -> np.ndarray:
    """n spawn points in the planner's region with spare clearance, as far apart as the space allows."""
    region = planner.region
    roomy = region & (clearance >= max(c + 1.6 * planner.res, 0.45))
    cand = np.argwhere(roomy if roomy.any() else region)[:, ::-1]  # (ix, iy)
    xy_all = planner.centre_of(cand)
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
            cells = self.astar(self.cell_of(a), self.cell_of(b))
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

    def astar(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """(K, 2) cells (ix, iy) of the cheapest path from cell `start` to `goal` within the region.

        Raises:
            _NoRoute: the goal cannot be reached.
        """
        path = astar_grid(self.region, self.cost, start, goal)
        if len(path) == 0:
            raise _NoRoute(f"no path between {self.centre_of(start).round(2).tolist()} and "
                           f"{self.centre_of(goal).round(2).tolist()}")
        return path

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
