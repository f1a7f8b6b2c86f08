"""Two robots' maps of one `cslam run`, kept in tests/data (its README says which run)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cslam.io.mapserver import load_map
from cslam.maps import OccupancyMap

DATA = Path(__file__).resolve().parents[1] / "data"

#: robot_1's map into robot_0's in every `loop` pair there, from the spawns
#: robot_0 (3.0, 0.7, 0) and robot_1 (11.3, 3.0, pi/2)
LOOP_TRUTH = np.array([8.3, 2.3, np.pi / 2])


def robot_maps(folder: str) -> tuple[OccupancyMap, OccupancyMap]:
    """(robot_0, robot_1): the maps of tests/data/`folder`."""
    return load_map(DATA / folder / "robot_0.yaml"), load_map(DATA / folder / "robot_1.yaml")
