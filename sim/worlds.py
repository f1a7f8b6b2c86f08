"""World descriptions: the front door (`load_world`) and the public names of the
world modules. No pybullet here (see `sim.world` for building a world in PyBullet).

A world is a `WorldSpec`: static boxes and cylinders, up to N robot spawn poses and,
per spawn, a closed route of waypoints (it leaves the spawn and comes back, so loops
can close). Two kinds of world file load through `load_world`:

1. primitive worlds, ``worlds/<name>.yaml`` (schema: `sim.worldspec`), whose spawns
   and routes are checked against the exact geometry (`sim.routecheck`);
2. ROS map_server maps, a YAML with an ``image:`` key (`sim.mapworld`).

Spawns and routes a file does not give are generated, seeded (`sim.routeplan`, A*
in `sim.astar`). Ground-truth rasters and distances: `sim.raster`.

Module layout: `yamlfields` (strict field readers) <- `worldspec` (dataclasses,
primitive YAML) <- `raster` <- `routecheck` <- `routeplan` (+ `astar`);
`mapworld` (map_server); this module ties them together.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from sim.errors import SimInputError
from sim.mapworld import MAP_REFLECTIVITY, MAP_WALL_HEIGHT_M, cells_to_rects, load_mapserver, read_pgm
from sim.paths import WORLDS_DIR
from sim.raster import distance_to_obstacles, rasterize
from sim.routecheck import check_route_clearance, check_routes, check_spawns
from sim.routeplan import coarsen, free_grid_of, generate
from sim.worldspec import (
    DEFAULT_NUM_SPAWNS,
    MIN_HEIGHT_M,
    ROBOT_RADIUS_M,
    ROUTE_CLEARANCE_M,
    Box,
    Cylinder,
    WorldSpec,
    parse_primitive,
)
from sim.yamlfields import Fields

__all__ = [
    "DEFAULT_NUM_SPAWNS",
    "MAP_REFLECTIVITY",
    "MAP_WALL_HEIGHT_M",
    "MIN_HEIGHT_M",
    "ROBOT_RADIUS_M",
    "ROUTE_CLEARANCE_M",
    "Box",
    "Cylinder",
    "WorldSpec",
    "cells_to_rects",
    "check_route_clearance",
    "distance_to_obstacles",
    "load_world",
    "rasterize",
    "read_pgm",
    "resolve_world_path",
    "world_names",
]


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
    fields = Fields(str(path))
    data = _read_yaml(path)
    plan = {"clearance_m": route_clearance_m, "robot_radius_m": robot_radius_m}
    if "image" in data:
        spec, free = load_mapserver(fields, path, data)
        spec.spawns, spec.routes, spec.route_clearance_m = generate(
            fields, spec, coarsen(free), num_robots or DEFAULT_NUM_SPAWNS, seed, **plan
        )
        spec.generated = True
        return spec
    spec, raw_spawns, raw_routes = parse_primitive(fields, path, data, route_clearance_m)
    if raw_spawns is None:
        if raw_routes is not None:
            raise fields.fail("routes", "given without spawns")
        spec.spawns, spec.routes, spec.route_clearance_m = generate(
            fields, spec, free_grid_of(spec), num_robots or DEFAULT_NUM_SPAWNS, seed, **plan
        )
        spec.generated = True
        return spec
    spec.spawns = check_spawns(fields, spec, raw_spawns, robot_radius_m=robot_radius_m, clearance_m=route_clearance_m)
    if num_robots is not None and num_robots > len(spec.spawns):
        raise fields.fail(
            "spawns", f"the world has {len(spec.spawns)} spawns, num_robots={num_robots} asks for more"
        )
    if raw_routes is None:
        keep = spec.spawns[: num_robots or len(spec.spawns)]
        spec.spawns, spec.routes, spec.route_clearance_m = generate(
            fields, spec, free_grid_of(spec), len(keep), seed, fixed_spawns=keep, **plan
        )
        spec.generated = True
    else:
        spec.routes = check_routes(fields, spec, raw_routes, clearance_m=route_clearance_m)
    if num_robots is not None:
        spec.spawns, spec.routes = spec.spawns[:num_robots], spec.routes[:num_robots]
    return spec


def _read_yaml(path: Path) -> dict:
    """The top-level mapping of a YAML file (safe_load).

    Raises:
        SimInputError: not text, not YAML, or not a mapping at the top level.
    """
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise SimInputError(f"{path}: not valid YAML: {exc}".replace("\n", " ")) from None
    except UnicodeDecodeError:
        raise SimInputError(f"{path}: not a text YAML file") from None
    except RecursionError:
        raise SimInputError(f"{path}: not valid YAML: nested too deeply") from None
    if not isinstance(data, dict):
        raise SimInputError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    return data
