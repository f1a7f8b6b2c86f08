"""The map-merging benchmark: generated pairs of robot-like partial maps with a
known relative transform, and the runner that scores merge methods on them.

Floor plans are our own (rooms by recursive splitting, doors, a corridor,
clutter, now and then a slanted wall), drawn with cv2 in each robot's frame so
a rotated map is drawn, not resampled. Each map is built by casting rays from
viewpoints scattered over a disk of the plan, with range noise, dropped
returns, spurious hits and a slowly drifting pose (slight distortion); free
space is carved by the rays, so beyond the walls stays unknown, as in a robot's
map. Map B's frame is rotated by a heading drawn from [0, 360) degrees.
`plan_source="worlds"` uses `sim.worlds` ground-truth rasters instead (imported
lazily; the synthetic plans stay the default so `cslam` needs no `sim`); disk
and range shrink with a small world so its overlaps stay in 10-80 %.

`rbpf_pairs` takes maps the RBPF built in short simulated runs (`cslam.runner`,
imported lazily), with the true transform from the robots' start poses and one
map turned by a random heading; the maps are cached as map_server files.

Success: rotation error <= 1 deg and translation error <= 0.05 m, the
translation error taken at the centroid of B's known cells (the frame origin
can lie far from the data, where a tiny rotation error looks like a big shift).
False merge: accepted with error > 5 deg or > 0.25 m, or accepted on a pair
that does not overlap.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from typing import Callable, Iterable, Sequence

import cv2
import numba
import numpy as np

from cslam.errors import InputError
from cslam.maps import OccupancyMap
from cslam.merge import transform as tf
from cslam.merge.verify import Verifier
from cslam.metrics import FALSE_MERGE_ROT_DEG, FALSE_MERGE_TRANS_M, grid_lookup

SUCCESS_ROT_RAD = np.deg2rad(1.0)
SUCCESS_TRANS_M = 0.05
FALSE_ROT_RAD = np.deg2rad(FALSE_MERGE_ROT_DEG)  # `cslam run` counts false merges by the same rule
FALSE_TRANS_M = FALSE_MERGE_TRANS_M
OVERLAP_BINS = ((0.0, 0.0), (0.1, 0.3), (0.3, 0.5), (0.5, 0.8))
L_HIT, L_MISS, L_MAX = 0.9, -0.4, 6.0


@dataclass
class FloorPlan:
    """Walls as segments (x0, y0, x1, y1, thickness) and clutter as polygons, metres."""

    size_m: tuple[float, float]
    walls: list[tuple[float, float, float, float, float]] = field(default_factory=list)
    blocks: list[np.ndarray] = field(default_factory=list)


@dataclass
class MapPair:
    """Two partial maps and the true transform taking B's frame into A's."""

    pair_id: int
    map_a: OccupancyMap
    map_b: OccupancyMap
    true_b_to_a: np.ndarray
    overlap: float  # known cells in both / known cells of the smaller map
    kind: str  # "overlap", "disjoint" (same plan, apart) or "different" (two plans)
    source: str = "synthetic"  # where the maps came from: "synthetic", "world:<name>", "rbpf:<run>"
    # RBPF pairs: the alignment the two maps themselves support nearest the truth
    # (each SLAM map is a few cm off the world); None where the maps are exact
    map_b_to_a: np.ndarray | None = None
    # twin pairs: metres of obstacle surface (cells x resolution) in which the two
    # look-alike places differ, over the cells both maps know when B is laid on
    # A's place (`twin_difference_m`); None for other pairs
    twin_difference_m: float | None = None


def make_floor_plan(rng: np.random.Generator, size_m: tuple[float, float] = (24.0, 18.0)) -> FloorPlan:
    """Rooms by recursive splitting with doors, an optional slanted wall, clutter."""
    w, h = size_m
    plan = FloorPlan(size_m=size_m)
    t = 0.12
    for seg in ((0, 0, w, 0), (w, 0, w, h), (w, h, 0, h), (0, h, 0, 0)):
        plan.walls.append((*seg, t))
    rooms: list[tuple[float, float, float, float]] = []

    def split(x0: float, y0: float, x1: float, y1: float, depth: int) -> None:
        sx, sy = x1 - x0, y1 - y0
        if depth > 4 or max(sx, sy) < rng.uniform(4.0, 7.0):
            rooms.append((x0, y0, x1, y1))
            return
        vertical = sx > sy if abs(sx - sy) > 1.0 else bool(rng.random() < 0.5)
        lo, hi = (x0, x1) if vertical else (y0, y1)
        cut = rng.uniform(lo + 0.35 * (hi - lo), hi - 0.35 * (hi - lo))
        a, b = (y0, y1) if vertical else (x0, x1)
        # one or two doors, 0.9-1.4 m wide
        doors = sorted(rng.uniform(a + 0.5, max(a + 0.5, b - 1.9), size=int(rng.integers(1, 3))))
        pos = a
        for d in doors:
            dw = rng.uniform(0.9, 1.4)
            if d > pos + 0.2:
                plan.walls.append((cut, pos, cut, d, t) if vertical else (pos, cut, d, cut, t))
            pos = max(pos, d + dw)
        if pos < b - 0.1:
            plan.walls.append((cut, pos, cut, b, t) if vertical else (pos, cut, b, cut, t))
        if vertical:
            split(x0, y0, cut, y1, depth + 1)
            split(cut, y0, x1, y1, depth + 1)
        else:
            split(x0, y0, x1, cut, depth + 1)
            split(x0, cut, x1, y1, depth + 1)

    split(0.0, 0.0, w, h, 0)
    for x0, y0, x1, y1 in rooms:
        for _ in range(int(rng.integers(0, 4))):
            bw, bh = rng.uniform(0.3, 1.2, size=2)
            cx = rng.uniform(x0 + 0.3 + bw / 2, max(x0 + 0.31 + bw / 2, x1 - 0.3 - bw / 2))
            cy = rng.uniform(y0 + 0.3 + bh / 2, max(y0 + 0.31 + bh / 2, y1 - 0.3 - bh / 2))
            yaw = rng.uniform(0, np.pi) if rng.random() < 0.4 else 0.0
            corners = np.array([[-bw, -bh], [bw, -bh], [bw, bh], [-bw, bh]]) / 2
            plan.blocks.append(corners @ tf.rot(yaw).T + [cx, cy])
        if rng.random() < 0.25:  # a slanted partition breaks the 90-degree symmetry
            ax, ay = rng.uniform(x0 + 0.5, x1 - 0.5), rng.uniform(y0 + 0.5, y1 - 0.5)
            ang = rng.uniform(0, np.pi)
            ln = rng.uniform(1.0, 2.5)
            plan.walls.append((ax, ay, ax + ln * np.cos(ang), ay + ln * np.sin(ang), t))
    return plan


def draw_plan(plan: FloorPlan, world_to_frame: np.ndarray, origin_xy: np.ndarray, shape: tuple[int, int], res: float) -> np.ndarray:
    """Occupancy raster (bool [ny, nx]) of `plan` seen in a frame.

    Args:
        world_to_frame: transform (3,) taking plan coordinates into the frame.
        origin_xy: frame position of the raster's lower-left corner.
    """
    img = np.zeros(shape, np.uint8)
    shift = 4  # sub-pixel vertex precision for cv2.fillPoly

    def px(pts: np.ndarray) -> np.ndarray:
        # cv2 pixel centres are at integers: idx = (x - origin) / res - 0.5
        q = (tf.apply(world_to_frame, pts) - origin_xy) / res - 0.5
        return np.round(q * (1 << shift)).astype(np.int32)

    for x0, y0, x1, y1, th in plan.walls:
        d = np.array([x1 - x0, y1 - y0])
        n = np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-9) * th / 2
        e = d / max(np.linalg.norm(d), 1e-9) * th / 2
        quad = np.array([[x0, y0] - n - e, [x1, y1] - n + e, [x1, y1] + n + e, [x0, y0] + n - e])
        cv2.fillPoly(img, [px(quad)], 1, lineType=cv2.LINE_8, shift=shift)
    for poly in plan.blocks:
        cv2.fillPoly(img, [px(poly)], 1, lineType=cv2.LINE_8, shift=shift)
    return img.astype(bool)


@numba.njit(cache=True)
def _cast(occ, ox, oy, res, x, y, yaws, max_range, step):  # pragma: no cover - compiled
    """First-hit range per beam through the raster (max_range where nothing is hit)."""
    ny, nx = occ.shape
    out = np.full(yaws.size, max_range)
    hit = np.zeros(yaws.size, np.bool_)
    for b in range(yaws.size):
        c, s = np.cos(yaws[b]), np.sin(yaws[b])
        r = 0.0
        while r < max_range:
            ix = int(np.floor((x + r * c - ox) / res))
            iy = int(np.floor((y + r * s - oy) / res))
            if 0 <= ix < nx and 0 <= iy < ny and occ[iy, ix]:
                out[b] = r
                hit[b] = True
                break
            r += step
    return out, hit


@numba.njit(cache=True)
def _integrate(log_odds, stamp, tag, ox, oy, res, x, y, yaws, ranges, hits, used, l_miss, l_hit, l_max):  # pragma: no cover
    """Carve free cells along each used beam (once per cell per scan), mark its end cell."""
    ny, nx = log_odds.shape
    step = res * 0.5
    for b in range(yaws.size):
        if not used[b]:
            continue
        c, s = np.cos(yaws[b]), np.sin(yaws[b])
        r = 0.0
        while r < ranges[b] - res * 0.5:
            ix = int(np.floor((x + r * c - ox) / res))
            iy = int(np.floor((y + r * s - oy) / res))
            if 0 <= ix < nx and 0 <= iy < ny and stamp[iy, ix] != tag:
                stamp[iy, ix] = tag
                log_odds[iy, ix] = max(-l_max, log_odds[iy, ix] + l_miss)
            r += step
    for b in range(yaws.size):
        if used[b] and hits[b]:
            ix = int(np.floor((x + ranges[b] * np.cos(yaws[b]) - ox) / res))
            iy = int(np.floor((y + ranges[b] * np.sin(yaws[b]) - oy) / res))
            if 0 <= ix < nx and 0 <= iy < ny:
                log_odds[iy, ix] = min(l_max, log_odds[iy, ix] + l_hit - l_miss)


def simulate_map(
    occ: np.ndarray,
    origin_xy: np.ndarray,
    res: float,
    viewpoints: np.ndarray,
    rng: np.random.Generator,
    *,
    max_range_m: float = 4.0,
    n_beams: int = 360,
    damage: bool = True,
) -> OccupancyMap:
    """Log-odds map built by casting rays through `occ` from `viewpoints` [K, 2]
    (frame coordinates), then cropped to its known cells plus a margin."""
    ny, nx = occ.shape
    log_odds = np.zeros(occ.shape, np.float32)
    stamp = np.full(occ.shape, -1, np.int32)
    angles = np.linspace(0, 2 * np.pi, n_beams, endpoint=False)
    ox, oy = float(origin_xy[0]), float(origin_xy[1])
    drift = np.zeros(3)
    for k, vp in enumerate(viewpoints):
        if damage:  # a slowly drifting pose: the map bends slightly, as SLAM maps do
            drift += rng.normal(0, [0.0015, 0.0015, np.deg2rad(0.02)])
        true_pose = np.array([vp[0], vp[1], rng.uniform(0, 2 * np.pi)])
        pose = true_pose + drift  # what the robot believes: it integrates there
        r, has = _cast(occ, ox, oy, res, true_pose[0], true_pose[1], angles + true_pose[2], max_range_m, res * 0.5)
        used = np.ones(n_beams, bool)
        if damage:
            r = r + rng.normal(0, 0.01 + 0.01 * r)
            dropped = rng.random(n_beams) < 0.05
            if rng.random() < 0.3:  # a dark or glass stretch: a run of beams returns nothing
                a0 = int(rng.integers(n_beams))
                dropped[(a0 + np.arange(int(rng.integers(10, 40)))) % n_beams] = True
            used = ~dropped  # no return: nothing carved, nothing marked
        _integrate(log_odds, stamp, k, ox, oy, res, pose[0], pose[1], angles + pose[2], r, has, used, L_MISS, L_HIT, L_MAX)
    if damage:  # spurious returns: a few isolated occupied specks in free space
        free_cells = np.flatnonzero(log_odds < 0)
        if free_cells.size:
            log_odds.flat[rng.choice(free_cells, size=max(1, free_cells.size // 2000))] = 2.0
    iy, ix = np.nonzero(log_odds)
    if iy.size == 0:
        return OccupancyMap(np.zeros((1, 1), np.float32), res, tuple(origin_xy))
    m = 5
    y0, y1 = max(0, iy.min() - m), min(ny, iy.max() + m + 1)
    x0, x1 = max(0, ix.min() - m), min(nx, ix.max() + m + 1)
    return OccupancyMap(log_odds[y0:y1, x0:x1], res, (origin_xy[0] + x0 * res, origin_xy[1] + y0 * res))


def _viewpoints(occ: np.ndarray, origin_xy: np.ndarray, res: float, centre: np.ndarray, radius: float, count: int, rng: np.random.Generator, inside: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """Free positions (at least 0.25 m from walls, `inside` the building) within
    `radius` of `centre`, ordered around the centre like a tour, so pose drift
    accumulates smoothly along it."""
    clear = cv2.distanceTransform((~occ).astype(np.uint8), cv2.DIST_L2, 5) * res > 0.25
    iy, ix = np.nonzero(clear)
    pts = (np.stack([ix, iy], axis=1) + 0.5) * res + origin_xy
    pts = pts[(np.linalg.norm(pts - centre, axis=1) < radius)]
    pts = pts[inside(pts)]
    if len(pts) == 0:
        return np.zeros((0, 2))
    pts = pts[rng.choice(len(pts), size=min(count, len(pts)), replace=False)]
    return pts[np.argsort(np.arctan2(pts[:, 1] - centre[1], pts[:, 0] - centre[0]))]


@dataclass
class RasterPlan:
    """A ground-truth raster (e.g. from `sim.worlds.rasterize`) used as a plan;
    plan coordinates start at the raster's lower-left corner."""

    occ: np.ndarray
    res: float
    name: str = ""

    @property
    def size_m(self) -> tuple[float, float]:
        return (self.occ.shape[1] * self.res, self.occ.shape[0] * self.res)


def load_world_plan(name: str, res: float) -> RasterPlan:
    """A `sim.worlds` world as a plan (imported here only: cslam runs without sim).

    Raises:
        ValueError: sim.worlds is not available.
    """
    try:
        from sim import worlds  # noqa: PLC0415 - lazy by design
    except ImportError as exc:
        raise ValueError(f"plan_source='worlds' needs sim.worlds ({exc})") from None
    occ, _origin = worlds.rasterize(worlds.load_world(name), res)
    return RasterPlan(np.asarray(occ, bool), res, name)


def _frame_raster(plan: FloorPlan | RasterPlan, world_to_frame: np.ndarray, res: float) -> tuple[np.ndarray, np.ndarray]:
    w, h = plan.size_m
    if isinstance(plan, RasterPlan):
        # resampled (nearest): the raster's own aliasing is part of the damage here
        corners = tf.apply(world_to_frame, np.array([[0, 0], [w, 0], [w, h], [0, h]], float))
        lo = np.floor(corners.min(axis=0) / res) * res - 1.0
        hi = corners.max(axis=0) + 1.0
        shape = (int(np.ceil((hi[1] - lo[1]) / res)), int(np.ceil((hi[0] - lo[0]) / res)))
        # cv2 index coords: frame idx = (R (plan_res * (src + 0.5)) + t - lo) / res - 0.5
        r = tf.rot(world_to_frame[2])
        m = np.hstack([r * plan.res / res, ((r @ np.full(2, 0.5 * plan.res) + world_to_frame[:2] - lo) / res - 0.5)[:, None]])
        out = cv2.warpAffine(plan.occ.astype(np.uint8), m, (shape[1], shape[0]), flags=cv2.INTER_NEAREST, borderValue=0)
        return out.astype(bool), lo
    corners = tf.apply(world_to_frame, np.array([[0, 0], [w, 0], [w, h], [0, h]], float))
    lo = np.floor(corners.min(axis=0) / res) * res - 1.0
    hi = corners.max(axis=0) + 1.0
    shape = (int(np.ceil((hi[1] - lo[1]) / res)), int(np.ceil((hi[0] - lo[0]) / res)))
    return draw_plan(plan, world_to_frame, lo, shape, res), lo


def _robot_map(plan: FloorPlan | RasterPlan, world_to_frame: np.ndarray, centre_w: np.ndarray, radius: float, res: float, rng: np.random.Generator, damage: bool, max_range_m: float = 4.0,
               raster: tuple[np.ndarray, np.ndarray] | None = None) -> OccupancyMap:
    """`raster`: the plan's `_frame_raster` for `world_to_frame`, when the caller has it."""
    occ, lo = raster if raster is not None else _frame_raster(plan, world_to_frame, res)
    centre = tf.apply(world_to_frame, centre_w)
    w, h = plan.size_m
    frame_to_world = tf.invert(world_to_frame)

    def inside(pts: np.ndarray) -> np.ndarray:
        q = tf.apply(frame_to_world, pts)
        return (q[:, 0] > 0.2) & (q[:, 0] < w - 0.2) & (q[:, 1] > 0.2) & (q[:, 1] < h - 0.2)

    vps = _viewpoints(occ, lo, res, centre, radius, int(np.clip(radius * 8, 15, 120)), rng, inside)
    return simulate_map(occ, lo, res, vps, rng, damage=damage, max_range_m=max_range_m)


def generate_pairs(
    n_pairs: int = 300,
    seed: int = 0,
    *,
    res: float = 0.05,
    radius_m: float = 5.0,
    plan_size_m: tuple[float, float] = (24.0, 18.0),
    no_overlap_fraction: float = 0.15,
    damage: bool = True,
    plan_source: str = "synthetic",
    worlds: Sequence[str] = ("lab",),
) -> list[MapPair]:
    """Seeded benchmark pairs: about `no_overlap_fraction` of them do not overlap
    (half of those from two different plans); the others have 10-80 % overlap.

    Raises:
        ValueError: an unknown `plan_source`.
    """
    if plan_source not in ("synthetic", "worlds"):
        raise ValueError(f"plan_source must be 'synthetic' or 'worlds', got {plan_source!r}")
    rng = np.random.default_rng(seed)
    world_plans = [load_world_plan(name, res) for name in worlds] if plan_source == "worlds" else []

    def new_plan() -> FloorPlan | RasterPlan:
        if world_plans:
            return world_plans[int(rng.integers(len(world_plans)))]
        return make_floor_plan(rng, plan_size_m)

    pairs: list[MapPair] = []
    attempts = 0
    while len(pairs) < n_pairs and attempts < n_pairs * 20:
        attempts += 1
        plan = new_plan()
        w, h = plan.size_m
        # a shipped world can be far smaller than a synthetic plan (lab is 5 m x 5 m):
        # shrink the disk and the range so 10-80 % overlap stays reachable there
        radius = radius_m if not world_plans else min(radius_m, 0.25 * min(w, h))
        range_m = 4.0 if not world_plans else min(4.0, 0.35 * min(w, h))
        heading = rng.uniform(0, 2 * np.pi)
        frame_b = np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), heading])  # world -> B
        frame_a = np.zeros(3)
        true_b_to_a = tf.compose(frame_a, tf.invert(frame_b))
        want_none = rng.random() < no_overlap_fraction
        mx, my = min(radius * 0.6, w / 2), min(radius * 0.6, h / 2)
        ca = np.array([rng.uniform(mx, w - mx), rng.uniform(my, h - my)])
        kind = "overlap"
        if want_none and rng.random() < 0.5:
            kind = "different"
            plan_b = new_plan()
            if plan_b is plan:
                if len(world_plans) >= 2:  # another shipped world
                    others = [q for q in world_plans if q is not plan]
                    plan_b = others[int(rng.integers(len(others)))]
                elif world_plans:  # one world only: a synthetic plan is "different"
                    plan_b = make_floor_plan(rng, plan_size_m)
            wb, hb = plan_b.size_m
            cb = np.array([rng.uniform(0.3 * wb, 0.7 * wb), rng.uniform(0.3 * hb, 0.7 * hb)])
        else:
            plan_b = plan
            ang = rng.uniform(0, 2 * np.pi)
            if want_none:
                far = (2 * radius + 9.0, 2 * radius + 12.0) if not world_plans else (2 * radius + 1.0, max(2 * radius + 1.5, float(np.hypot(w, h))))
                dist = rng.uniform(*far)
            else:
                dist = rng.uniform(0.4, 2.0) * radius
            cb = np.clip(ca + dist * np.array([np.cos(ang), np.sin(ang)]), 1.0, [w - 1.0, h - 1.0])
            kind = "disjoint" if want_none else "overlap"
        map_a = _robot_map(plan, frame_a, ca, radius, res, rng, damage, range_m)
        if plan_b is plan:
            map_b = _robot_map(plan_b, frame_b, cb, radius, res, rng, damage, range_m)
        else:
            wb, hb = plan_b.size_m
            small = isinstance(plan_b, RasterPlan)
            map_b = _robot_map(plan_b, frame_b, cb, min(radius_m, 0.25 * min(wb, hb)) if small else radius_m, res, rng, damage, min(4.0, 0.35 * min(wb, hb)) if small else 4.0)
        if map_a.known().sum() < 500 or map_b.known().sum() < 500:
            continue
        if kind == "different":
            overlap = 0.0
        else:
            v = Verifier(map_a, map_b).check(true_b_to_a)
            overlap = v.overlap_fraction
        if kind == "disjoint" and v.overlap_cells > 0:
            continue
        if kind == "overlap" and not (0.1 <= overlap <= 0.8):
            continue
        source = "synthetic" if not isinstance(plan, RasterPlan) else f"world:{plan.name}"
        pairs.append(MapPair(len(pairs), map_a, map_b, true_b_to_a, float(overlap), kind, source))
    return pairs


def make_twin_plan(rng: np.random.Generator, half_m: tuple[float, float] = (12.0, 18.0)) -> FloorPlan:
    """Two copies of one floor plan side by side (x and x + half width), each
    with its own furniture: the left copy's blocks, moved by 0.5-1.5 m and
    turned, stand in the right one. Rooms built to one plan, as in `office`."""
    half = make_floor_plan(rng, half_m)
    w = half_m[0]
    plan = FloorPlan(size_m=(2 * w, half_m[1]))
    plan.walls = list(half.walls) + [(x0 + w, y0, x1 + w, y1, th) for x0, y0, x1, y1, th in half.walls]
    plan.blocks = list(half.blocks)
    for block in half.blocks:
        ang, dist, yaw = rng.uniform(0, 2 * np.pi), rng.uniform(0.5, 1.5), rng.uniform(0, np.pi)
        centre = block.mean(axis=0)
        moved = (block - centre) @ tf.rot(yaw).T + centre + dist * np.array([np.cos(ang), np.sin(ang)])
        plan.blocks.append(moved + [w, 0.0])
    return plan


def twin_pairs(
    n_pairs: int = 40,
    seed: int = 0,
    *,
    res: float = 0.05,
    radius_m: float = 3.0,
    office_fraction: float = 0.25,
    damage: bool = True,
) -> list[MapPair]:
    """Pairs of maps of two look-alike places that do not overlap: a false
    merge lays one onto the other. A share `office_fraction` comes from the
    `office` world's two south rooms (its raster, needs `sim`), the rest from
    `make_twin_plan`; map A is centred in one copy, map B near the same spot of
    the other copy (within 0.5 m) and turned by a random heading.

    Returns:
        Pairs of kind "disjoint" (no common known cell at the truth), source
        "twin:synthetic" or "twin:office".
    """
    rng = np.random.default_rng([seed, 7])
    office = None
    pairs: list[MapPair] = []
    attempts = 0
    while len(pairs) < n_pairs and attempts < n_pairs * 20:
        attempts += 1
        if rng.random() < office_fraction:
            office = office if office is not None else load_world_plan("office", res)
            plan: FloorPlan | RasterPlan = office
            # its south rooms span x 0-10 and 10-20 m, y 0-6.5 m, one plan 10 m apart
            shift_x, ca = 10.0, np.array([rng.uniform(2.0, 8.0), rng.uniform(1.5, 5.0)])
            radius, range_m = min(radius_m, 2.5), 3.5
            source = "twin:office"
        else:
            plan = make_twin_plan(rng)
            shift_x = plan.size_m[0] / 2
            ca = np.array([rng.uniform(radius_m, shift_x - radius_m), rng.uniform(radius_m, plan.size_m[1] - radius_m)])
            radius, range_m = radius_m, 4.0
            source = "twin:synthetic"
        cb = ca + [shift_x, 0.0] + rng.uniform(-0.5, 0.5, size=2)
        frame_b = np.array([rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(0, 2 * np.pi)])  # world -> B
        true_b_to_a = tf.invert(frame_b)
        plan_raster = _frame_raster(plan, np.zeros(3), res)  # A's frame is the plan's
        map_a = _robot_map(plan, np.zeros(3), ca, radius, res, rng, damage, range_m, raster=plan_raster)
        map_b = _robot_map(plan, frame_b, cb, radius, res, rng, damage, range_m)
        if map_a.known().sum() < 500 or map_b.known().sum() < 500:
            continue
        if Verifier(map_a, map_b).check(true_b_to_a).overlap_cells > 0:
            continue
        difference = twin_difference_m(plan, map_a, map_b, frame_b, np.array([shift_x, 0.0]), res, raster=plan_raster)
        pairs.append(MapPair(len(pairs), map_a, map_b, true_b_to_a, 0.0, "disjoint", source,
                             twin_difference_m=difference))
    return pairs


def twin_difference_m(plan: FloorPlan | RasterPlan, map_a: OccupancyMap, map_b: OccupancyMap,
                      frame_b: np.ndarray, shift_m: np.ndarray, res: float,
                      raster: tuple[np.ndarray, np.ndarray] | None = None) -> float:
    """How much the two maps of a twin pair could tell the places apart: the cells
    both maps know when B is laid on A's place (each cell p of A's frame, the world's,
    against p + `shift_m` of B's), counted where the plan holds an obstacle in
    one place and not in the other, in metres of surface (cells x `res`).

    A false merge of a pair with no difference is one no check on the two maps
    can refuse: the same walls, seen from the same side, and no furniture in
    view that moved. Measured on the plan, not the maps: sensor damage is not a
    difference between the places.

    Args:
        plan: the pair's plan (both places, `shift_m` apart).
        map_a: A's map, in the plan's frame.
        map_b, frame_b: B's map and its frame (world -> B).
        shift_m: where B's place lies from A's in the plan.
        raster: the plan's `_frame_raster` in its own frame, when the caller has it.
    """
    occ, lo = raster if raster is not None else _frame_raster(plan, np.zeros(3), res)
    p = map_a.mask_centres(map_a.known())
    q = p + shift_m
    seen_b = grid_lookup(map_b.known(), map_b.origin_xy, map_b.resolution_m, tf.apply(frame_b, q), 0.0) > 0.5
    p, q = p[seen_b], q[seen_b]

    def occupied(pts: np.ndarray) -> np.ndarray:
        return grid_lookup(occ, lo, res, pts, 0.0) > 0.5

    return float(np.count_nonzero(occupied(p) != occupied(q)) * res)


def rotate_map(grid: OccupancyMap, yaw: float, about_xy: np.ndarray | None = None) -> tuple[OccupancyMap, np.ndarray]:
    """`grid` turned by `yaw` about a point (default the centroid of its known
    cells), resampled nearest so cell values stay the map's own.

    Returns:
        (the turned map, the exact transform old frame -> new frame); a point p of
        the old frame sits at apply(T, p) in the new one.
    """
    if about_xy is None:
        about_xy = grid.known_centroid() if grid.known().any() else np.zeros(2)
    r = tf.rot(yaw)
    c = np.asarray(about_xy, float)
    old_to_new = np.array([*(c - r @ c), float(tf.wrap_angle(yaw))])
    res = grid.resolution_m
    ny, nx = grid.shape
    o = np.asarray(grid.origin_xy, float)
    corners = tf.apply(old_to_new, o + np.array([[0, 0], [nx, 0], [nx, ny], [0, ny]], float) * res)
    lo = np.floor(corners.min(axis=0) / res) * res - res
    hi = corners.max(axis=0) + res
    shape = (int(np.ceil((hi[1] - lo[1]) / res)), int(np.ceil((hi[0] - lo[0]) / res)))
    # cv2 index coords: new idx = (R (o + res (src + 0.5)) + t - lo) / res - 0.5
    m = np.hstack([r, ((r @ (o + 0.5 * res) + old_to_new[:2] - lo) / res - 0.5)[:, None]])
    out = cv2.warpAffine(grid.log_odds.astype(np.float32), m, (shape[1], shape[0]), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
    return OccupancyMap(out, res, (float(lo[0]), float(lo[1]))), old_to_new


def map_consistent_transform(map_a: OccupancyMap, map_b: OccupancyMap, true_b_to_a: np.ndarray) -> np.ndarray:
    """The truth refined locally on the maps (point-to-plane ICP, wide gate): the
    best B -> A the maps allow near the true one; the truth where it scores no
    better (a SLAM map's own error is not the merger's)."""
    from cslam.merge import render
    from cslam.merge.refine import IcpRefiner, surface_normals

    (occ_a, free_a), (occ_b, free_b) = render.masks(map_a), render.masks(map_b)
    pts_b = render.points_of(occ_b, map_b)
    if len(pts_b) == 0 or not occ_a.any():
        return np.asarray(true_b_to_a, float)
    refiner = IcpRefiner(occ_a, map_a.origin_xy, pts_b, map_a.resolution_m, surface_normals(occ_a, free_a), surface_normals(occ_b, free_b), max_points=4000)
    t, _ = refiner.refine(np.asarray(true_b_to_a, float), iters=20, gate_cells=(6.0, 1.0), passes=2)
    v = Verifier(map_a, map_b)
    rot_d, trans_d = tf.error(t, true_b_to_a, map_b.known_centroid())
    # a SLAM map is centimetres off, not metres: a refinement that wanders off is a
    # slide along a featureless overlap, and the truth stays the reference
    near = rot_d <= FALSE_ROT_RAD and trans_d <= FALSE_TRANS_M
    return t if near and v.check(t).rank > v.check(true_b_to_a).rank else np.asarray(true_b_to_a, float)


def _simulate_snapshots(world: str, seed: int, robots: int, steps: int, every_s: float, particles: int) -> tuple[dict[float, dict[str, OccupancyMap]], dict[str, np.ndarray]]:
    """Run the simulator and the RBPF (kinematic, no ANN, local workers) and keep
    every robot's map at each exchange and at the end, with the true start poses."""
    from cslam.runner import RunConfig, simulate  # noqa: PLC0415 - pulls in sim and pybullet

    snaps: dict[float, dict[str, OccupancyMap]] = {}

    def keep(rec, pipeline) -> None:
        snaps[round(float(rec.t), 3)] = pipeline.latest_maps()

    cfg = RunConfig(world=world, robots=robots, particles=particles, ann="none", kinematic=True, steps=steps,
                    workers="local", seed=seed, merge_every_s=every_s)
    data = simulate(cfg, progress=False, on_merge=keep)
    snaps[round(float(data.sim_time_s), 3)] = {a: data.result.robots[a].map for a in data.agents}
    return snaps, {a: np.asarray(p, float) for a, p in data.start_pose_world.items()}


def _cached_run(cache_dir, world: str, seed: int, robots: int, steps: int, every_s: float, particles: int, times_s: Sequence[float]) -> tuple[dict[float, dict[str, OccupancyMap]], dict[str, np.ndarray]]:
    """Maps of one RBPF run at `times_s` (and the end), from map_server files under
    `cache_dir` when an earlier call wrote them, else simulated and written there.
    Always read back from the files, so a fresh and a cached run score the same."""
    from pathlib import Path

    from cslam.io.atomic import atomic_write
    from cslam.io.mapserver import load_map, save_map

    # the key names every setting that changes the maps; after a change to the
    # simulator or the RBPF themselves, delete the folder to regenerate
    times = "-".join(f"{t:g}" for t in sorted(times_s))
    run_dir = Path(cache_dir) / f"{world}_r{robots}_s{seed}_n{steps}_p{particles}_t{times}"
    index = run_dir / "index.json"
    if not index.is_file():
        snaps, starts = _simulate_snapshots(world, seed, robots, steps, every_s, particles)
        end = max(snaps)
        wanted = sorted({min(snaps, key=lambda t: abs(t - want)) for want in times_s} | {end})
        run_dir.mkdir(parents=True, exist_ok=True)
        entries = []
        for t in wanted:
            for agent, grid in snaps[t].items():
                stem = f"{agent}_t{t:07.2f}"
                save_map(run_dir / stem, grid, mode="scale")
                entries.append({"t_s": t, "agent": agent, "map": f"{stem}.yaml"})
        meta = {"world": world, "seed": seed, "robots": robots, "steps": steps, "particles": particles,
                "start_pose_world": {a: [float(v) for v in p] for a, p in starts.items()}, "maps": entries}
        atomic_write(index, json.dumps(meta, indent=1).encode("utf-8"))  # written last: a run cut short is simulated again
    meta = json.loads(index.read_text())
    out: dict[float, dict[str, OccupancyMap]] = {}
    for e in meta["maps"]:
        out.setdefault(float(e["t_s"]), {})[e["agent"]] = load_map(run_dir / e["map"])
    return out, {a: np.asarray(p, float) for a, p in meta["start_pose_world"].items()}


def rbpf_pairs(
    worlds: Sequence[str] = ("lab", "loop", "maze", "office"),
    seeds: Sequence[int] = (0,),
    *,
    cache_dir="out/merge_bench/rbpf_maps",
    robots: Sequence[int] = (2, 3, 4),
    steps: int = 300,
    times_s: Sequence[float] = (30.0,),
    particles: int = 8,
    different_pairs: int = 1,
    min_known_cells: int = 500,
    seed: int = 0,
) -> list[MapPair]:
    """Pairs of maps the RBPF built in simulation, with the true relative transform.

    One short run per (world, seed), robot count cycling through `robots`; at each
    of `times_s` (nearest exchange) and at the end, every pair of robots gives a
    pair. Each robot's map frame is its odometry frame, whose world pose is its true
    start pose, so B -> A is compose(inverse(start_a), start_b). Map B is then
    turned by a random heading in [0, 360) about its centroid (bookkept exactly),
    and the overlap is measured with that true transform. Per run,
    `different_pairs` pairs match its end map against another world's.

    Args:
        cache_dir: map_server files of each run are kept here; a rerun reads them.
        seed: draws the extra headings and the cross-world partners.

    Returns:
        Pairs with kind "overlap" (any overlap on the truth), "disjoint" (same world,
        no common cell) or "different" (two worlds), source "rbpf:<run>".

    Raises:
        ValueError: no worlds or seeds, or a robot count outside 2..4.
    """
    if not worlds or not seeds:
        raise ValueError("rbpf_pairs: give at least one world and one seed")
    if any(not 2 <= int(n) <= 4 for n in robots):
        raise ValueError(f"rbpf_pairs: robots must be in 2..4, got {list(robots)}")
    rng = np.random.default_rng(seed)
    every_s = float(min(times_s)) if times_s else 10.0
    pairs: list[MapPair] = []
    ends: list[tuple[str, OccupancyMap]] = []

    def add(map_a: OccupancyMap, map_b: OccupancyMap, b_to_a: np.ndarray, kind: str, source: str) -> None:
        if map_a.known().sum() < min_known_cells or map_b.known().sum() < min_known_cells:
            return
        turned, old_to_new = rotate_map(map_b, rng.uniform(0, 2 * np.pi))
        true_b_to_a = tf.compose(b_to_a, tf.invert(old_to_new))
        overlap, kind_now, consistent = 0.0, kind, None
        if kind != "different":
            v = Verifier(map_a, turned).check(true_b_to_a)
            overlap = v.overlap_fraction
            kind_now = "overlap" if v.overlap_cells > 0 else "disjoint"
            if kind_now == "overlap":
                consistent = map_consistent_transform(map_a, turned, true_b_to_a)
        pairs.append(MapPair(len(pairs), map_a, turned, true_b_to_a, float(overlap), kind_now, source, consistent))

    k = 0
    for world in worlds:
        for s in seeds:
            n = int(robots[k % len(robots)])
            k += 1
            snaps, starts = _cached_run(cache_dir, world, int(s), n, steps, every_s, particles, times_s)
            name = f"{world}_r{n}_s{s}"
            for t in sorted(snaps):
                agents = sorted(snaps[t])
                for i, a in enumerate(agents):
                    for b in agents[i + 1:]:
                        b_to_a = tf.compose(tf.invert(starts[a]), starts[b])
                        add(snaps[t][a], snaps[t][b], b_to_a, "overlap", f"rbpf:{name}@{t:.0f}s")
            end = max(snaps)
            ends.extend((world, snaps[end][a]) for a in sorted(snaps[end]))
    for world in worlds:
        mine = [g for w, g in ends if w == world]
        others = [g for w, g in ends if w != world]
        if not others:
            continue
        for _ in range(different_pairs):
            a = mine[int(rng.integers(len(mine)))]
            b = others[int(rng.integers(len(others)))]
            add(a, b, np.zeros(3), "different", f"rbpf:{world}-vs-other")
    return pairs


def _bin_name(lo: float, hi: float) -> str:
    return "none" if hi == 0 else f"{int(lo * 100)}-{int(hi * 100)}%"


ORACLE = "oracle"  # pseudo-method of run_benchmark: ours with the truth injected


def check_methods(methods: Iterable[str]) -> None:
    """Raises InputError for a name that is not a merge method or ORACLE."""
    from cslam.merge.api import METHODS

    for method in methods:
        if method != ORACLE and method not in METHODS:
            raise InputError(f"merge benchmark: unknown method {method!r} (known: {', '.join(METHODS + (ORACLE,))})")


def run_benchmark(pairs: Sequence[MapPair], methods: Iterable[str] = ("ours", "mexplore"), seed: int = 0, progress: Callable | None = None, bins: Sequence[tuple[float, float]] = OVERLAP_BINS) -> dict:
    """Score merge methods on `pairs`, all in this run.

    Args:
        methods: "ours", "mexplore", and "oracle" (ours with the true transform
            among its hypotheses, judged like the rest: the verification's ceiling).

    Returns:
        {"rows": [per pair and method], "summary": {method: figures}}.
    """
    from cslam.merge.api import merge_pair

    methods = list(methods)
    check_methods(methods)
    rows = []
    it = progress(pairs) if progress else pairs
    for pair in it:
        centroid = pair.map_b.known_centroid()
        for method in methods:
            rng = np.random.default_rng([seed, pair.pair_id])
            t0, c0 = time.perf_counter(), time.process_time()
            if method == ORACLE:
                # The truth (the alignment the maps support, where known) joins the search's
                # hypotheses and is judged like them: what the verification accepts when the
                # search misses nothing. Pairs ours fails and this passes are search misses.
                truth = pair.map_b_to_a if pair.map_b_to_a is not None else pair.true_b_to_a
                res = merge_pair(pair.map_a, pair.map_b, method="ours", rng=rng, prior_hypotheses=[truth])
            else:
                res = merge_pair(pair.map_a, pair.map_b, method=method, rng=rng)
            ms = (time.perf_counter() - t0) * 1000.0
            cpu_ms = (time.process_time() - c0) * 1000.0
            rot_err, trans_err = tf.error(res.transform, pair.true_b_to_a, centroid)
            overlaps = pair.kind == "overlap"
            success = bool(overlaps and res.accepted and rot_err <= SUCCESS_ROT_RAD and trans_err <= SUCCESS_TRANS_M)
            false_merge = bool(res.accepted and (not overlaps or rot_err > FALSE_ROT_RAD or trans_err > FALSE_TRANS_M))
            extra = {} if pair.twin_difference_m is None else {"twin_difference_m": pair.twin_difference_m}
            if pair.map_b_to_a is not None:
                m_rot, m_trans = tf.error(res.transform, pair.map_b_to_a, centroid)
                s_rot, s_trans = tf.error(pair.map_b_to_a, pair.true_b_to_a, centroid)
                extra |= {
                    "map_rot_err_deg": float(np.rad2deg(m_rot)), "map_trans_err_m": m_trans,
                    "map_success": bool(overlaps and res.accepted and m_rot <= SUCCESS_ROT_RAD and m_trans <= SUCCESS_TRANS_M),
                    "slam_rot_err_deg": float(np.rad2deg(s_rot)), "slam_trans_err_m": s_trans,
                }
            rows.append(
                {
                    "pair": pair.pair_id,
                    "method": method,
                    "kind": pair.kind,
                    "source": pair.source,
                    "overlap": pair.overlap,
                    "cells": int(pair.map_a.log_odds.size + pair.map_b.log_odds.size) // 2,
                    "accepted": bool(res.accepted),
                    "rot_err_deg": float(np.rad2deg(rot_err)),
                    "trans_err_m": trans_err,
                    "success": success,
                    "false_merge": false_merge,
                    "confidence": res.confidence,
                    "acceptance_index": res.acceptance_index,
                    "overlap_cells": res.overlap_cells,
                    "wall_agree_cells": res.wall_agree_cells,
                    "wall_information_m": res.wall_information_m,
                    "reason": res.reason,
                    "ms": ms,
                    "cpu_ms": cpu_ms,
                    **extra,
                }
            )
    return {"rows": rows, "summary": summarize(rows, methods, bins)}


def summarize(rows: list[dict], methods: Sequence[str], bins: Sequence[tuple[float, float]] = OVERLAP_BINS) -> dict:
    """Per method: success and false merges per overlap bin, times.

    Args:
        bins: (lo, hi) overlap fractions; (0, 0) is the no-overlap set, the last
            bin includes its upper end.
    """
    out: dict = {}
    last_hi = max(hi for _lo, hi in bins)
    for method in methods:
        mine = [r for r in rows if r["method"] == method]
        s: dict = {"pairs": len(mine), "accepted": int(sum(r["accepted"] for r in mine))}
        for lo, hi in bins:
            if hi == 0:
                sel = [r for r in mine if r["kind"] != "overlap"]
                s["none_pairs"] = len(sel)
                s["none_accepted_pct"] = 100.0 * np.mean([r["accepted"] for r in sel]) if sel else None
                continue
            sel = [r for r in mine if r["kind"] == "overlap" and lo <= r["overlap"] < hi + (1e-9 if hi == last_hi else 0)]
            name = _bin_name(lo, hi)
            s[f"success_pct_{name}"] = 100.0 * np.mean([r["success"] for r in sel]) if sel else None
            s[f"pairs_{name}"] = len(sel)
            s[f"false_merges_{name}"] = int(sum(r["false_merge"] for r in sel))
            if sel and "map_success" in sel[0]:  # against the maps' own best alignment
                s[f"map_success_pct_{name}"] = 100.0 * np.mean([r["map_success"] for r in sel])
                s[f"slam_trans_err_m_median_{name}"] = float(np.median([r["slam_trans_err_m"] for r in sel]))
        ge30 = [r for r in mine if r["kind"] == "overlap" and r["overlap"] >= 0.3]
        s["success_pct_ge30"] = 100.0 * np.mean([r["success"] for r in ge30]) if ge30 else None
        s["false_merge_pct"] = 100.0 * np.mean([r["false_merge"] for r in mine]) if mine else None
        s["false_merges"] = int(sum(r["false_merge"] for r in mine))
        twins = [r for r in mine if "twin_difference_m" in r]
        if twins:
            # how much the look-alike places differ within what both maps saw: a
            # false merge of twins that hardly differ is one the maps cannot refuse
            s["twin_difference_m_median"] = float(np.median([r["twin_difference_m"] for r in twins]))
            s["false_merge_twin_difference_m"] = sorted(r["twin_difference_m"] for r in twins if r["false_merge"])
        ms = np.array([r["ms"] for r in mine]) if mine else np.zeros(1)
        cpu = np.array([r["cpu_ms"] for r in mine]) if mine else np.zeros(1)
        s["ms_per_pair_median"] = float(np.median(ms))
        s["ms_per_pair_p95"] = float(np.percentile(ms, 95))
        # CPU time of this process: what one core spends, less sensitive to a busy machine
        s["cpu_ms_per_pair_median"] = float(np.median(cpu))
        s["cpu_ms_per_pair_p95"] = float(np.percentile(cpu, 95))
        s["cells_per_map_median"] = float(np.median([r["cells"] for r in mine])) if mine else 0.0
        out[method] = s
    return out


def _disk_pairs(n_pairs: int, seed: int, radius_m: float, no_overlap_fraction: float = 0.15) -> list[MapPair]:
    """Synthetic pairs of views within a `radius_m` disk of a plan (2 radius + 16) x (2 radius + 12) m."""
    size = 2 * radius_m + 10.0
    return generate_pairs(n_pairs, seed, radius_m=radius_m, plan_size_m=(size + 6, size + 2),
                          no_overlap_fraction=no_overlap_fraction)


def large_pairs(n_pairs: int = 40, seed: int = 0, radius_m: float = 12.0) -> list[MapPair]:
    """Synthetic pairs of large maps (`_disk_pairs`), about 550 cells a side at 12 m,
    where the search's large-map mode (`search.SearchConfig.large_factor`) takes over."""
    return _disk_pairs(n_pairs, seed, radius_m)


def time_growth(methods: Iterable[str] = ("ours", "mexplore"), radii_m: Sequence[float] = (3.0, 5.0, 7.5, 8.0, 12.0), pairs_per_size: int = 5, seed: int = 0) -> list[dict]:
    """Median time per pair against map size (cells per map side), per method.

    The methods take turns on each pair (not one method over every pair, then the
    next), so a machine whose speed drifts during the run slows them alike. With
    m-explore among the methods, each row also has `cpu_vs_mexplore`: the median
    over the pairs of the method's CPU time on a pair over m-explore's on the same
    pair, a figure that does not depend on the machine's speed as the times do.
    Radius 7.5 m gives maps of about 389 cells a side, under the search's
    large-map mode (`search.SearchConfig.large_factor`); 8 m (426 cells) is in it.
    """
    from cslam.merge.api import merge_pair

    methods = list(methods)
    out = []
    for radius in radii_m:
        pairs = _disk_pairs(pairs_per_size, seed, radius, no_overlap_fraction=0.0)
        side = float(np.mean([np.sqrt(p.map_a.log_odds.size) for p in pairs]))
        ms: dict[str, list[float]] = {m: [] for m in methods}
        cpu: dict[str, list[float]] = {m: [] for m in methods}
        for p in pairs:
            for method in methods:
                t0, c0 = time.perf_counter(), time.process_time()
                merge_pair(p.map_a, p.map_b, method=method, rng=np.random.default_rng(seed))
                ms[method].append((time.perf_counter() - t0) * 1000.0)
                cpu[method].append((time.process_time() - c0) * 1000.0)
        for method in methods:
            row = {"method": method, "radius_m": radius, "cells_per_side": side, "ms_per_pair_median": float(np.median(ms[method])), "cpu_ms_per_pair_median": float(np.median(cpu[method]))}
            if "mexplore" in cpu:
                row["cpu_vs_mexplore"] = float(np.median(np.asarray(cpu[method]) / np.maximum(cpu["mexplore"], 1e-9)))
            out.append(row)
    return out


SETS = ("worlds", "rbpf", "twins", "large")  # the optional sets of `run_suite`, by result key
RBPF_BINS = ((0.0, 0.0), (0.0, 0.1), (0.1, 0.3), (0.3, 0.5), (0.5, 0.8), (0.8, 1.0))


def run_suite(
    n_pairs: int = 300,
    seed: int = 0,
    methods: Sequence[str] = ("ours", "mexplore"),
    *,
    growth: bool = True,
    show_progress: bool = True,
    world_pairs: int = 0,
    rbpf: bool = False,
    rbpf_worlds: Sequence[str] = ("lab", "loop", "maze", "office"),
    rbpf_seeds: Sequence[int] = (0, 1),
    rbpf_cache_dir="out/merge_bench/rbpf_maps",
    twins: int = 0,
    large: int = 0,
) -> dict:
    """Generate the pair sets, score every method on each in this run, and
    (optionally) time growth with map size. What `cslam bench` can call.

    Args:
        world_pairs: also this many pairs from the shipped worlds' rasters
            (result["worlds"]); 0 skips them.
        rbpf: also the pairs of RBPF maps from simulation (result["rbpf"]), their
            maps cached as map_server files under `rbpf_cache_dir`.
        twins: also this many pairs of look-alike places (`twin_pairs`,
            result["twins"]); 0 skips them.
        large: also this many synthetic pairs of large maps (`large_pairs`,
            result["large"]); 0 skips them.
    """
    progress = None
    if show_progress:
        from cslam.progress import progress_bar

        progress = lambda it, desc="merge pairs": progress_bar(it, desc=desc)  # noqa: E731
    t0 = time.perf_counter()
    pairs = generate_pairs(n_pairs, seed)
    gen_s = time.perf_counter() - t0
    result = run_benchmark(pairs, methods, seed, progress)
    result["generation_s"] = gen_s
    result["pairs_by_kind"] = {k: sum(p.kind == k for p in pairs) for k in ("overlap", "disjoint", "different")}
    extra: list[tuple[str, Callable[[], list[MapPair]], Sequence[tuple[float, float]]]] = []
    if world_pairs > 0:
        extra.append(("worlds", lambda: generate_pairs(world_pairs, seed, plan_source="worlds", worlds=("lab", "loop", "maze", "office")), OVERLAP_BINS))
    if rbpf:
        extra.append(("rbpf", lambda: rbpf_pairs(rbpf_worlds, rbpf_seeds, cache_dir=rbpf_cache_dir, seed=seed), RBPF_BINS))
    if twins > 0:
        extra.append(("twins", lambda: twin_pairs(twins, seed), OVERLAP_BINS))
    if large > 0:
        extra.append(("large", lambda: large_pairs(large, seed), OVERLAP_BINS))
    for name, make, bins in extra:
        t0 = time.perf_counter()
        set_pairs = make()
        sub = run_benchmark(set_pairs, methods, seed, (lambda it, n=name: progress(it, f"{n} pairs")) if progress else None, bins)
        sub["generation_s"] = time.perf_counter() - t0
        sub["pairs_by_kind"] = {k: sum(p.kind == k for p in set_pairs) for k in ("overlap", "disjoint", "different")}
        for r in sub["rows"]:
            r["set"] = name
        result[name] = sub
    if growth:
        result["time_growth"] = time_growth([m for m in methods if m != ORACLE], seed=seed)
    return result


def main(argv: Sequence[str] | None = None) -> int:
    """`python -m cslam.merge.benchmark --pairs 300 --seed 0 --out out/merge_bench [--world-pairs 100] [--rbpf] [--twin-pairs 40]`."""
    import argparse
    from pathlib import Path

    from cslam.commands.common import prepare_out, write_json

    ap = argparse.ArgumentParser(description="map-merging benchmark: ours vs the m-explore baseline")
    ap.add_argument("--pairs", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--methods", default="ours,mexplore",
                    help="comma-separated: ours, mexplore, oracle (ours with the truth injected)")
    ap.add_argument("--no-growth", action="store_true", help="skip the time-vs-map-size sweep")
    ap.add_argument("--world-pairs", type=int, default=0, help="also this many pairs from the shipped worlds' rasters")
    ap.add_argument("--rbpf", action="store_true", help="also pairs of RBPF maps from short simulated runs (cached)")
    ap.add_argument("--twin-pairs", type=int, default=0, help="also this many pairs of look-alike places that do not overlap")
    ap.add_argument("--large-pairs", type=int, default=0, help="also this many synthetic pairs of large maps (~550 cells a side)")
    ap.add_argument("--rbpf-seeds", default="0,1", help="simulation seeds, one run per world and seed")
    ap.add_argument("--rbpf-cache", type=Path, default=None, help="map cache folder (default OUT/rbpf_maps)")
    ap.add_argument("--out", type=Path, default=Path("out/merge_bench"))
    args = ap.parse_args(argv)
    try:
        seeds = [int(v) for v in args.rbpf_seeds.split(",") if v.strip()]
    except ValueError:
        ap.error(f"--rbpf-seeds: integers separated by commas, got {args.rbpf_seeds!r}")
    methods = [m.strip() for m in args.methods.split(",") if m.strip()]
    if not methods:
        ap.error(f"--methods: name at least one, got {args.methods!r}")
    try:  # before the pairs are made: the RBPF maps take minutes
        check_methods(methods)
    except InputError as exc:
        ap.error(f"--methods: {exc}")
    out = prepare_out(args.out)
    cache = args.rbpf_cache or out / "rbpf_maps"
    result = run_suite(args.pairs, args.seed, methods, growth=not args.no_growth,
                       world_pairs=args.world_pairs, rbpf=args.rbpf, rbpf_seeds=seeds, rbpf_cache_dir=cache,
                       twins=args.twin_pairs, large=args.large_pairs)
    rows = result.pop("rows")
    for name in SETS:
        if name in result:
            rows += result[name].pop("rows")
    write_json(out / "rows.json", rows)
    write_json(out / "metrics.json", result)
    print(json.dumps({k: v["summary"] if k in SETS else v for k, v in result.items() if k in ("summary", *SETS)}, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
