"""ROS map_server maps as worlds: occupied cells become boxes.

A map_server YAML (as map_server writes it)::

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
cells are no bodies but are never driven through (they are not in the free grid).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sim.errors import SimInputError
from sim.worldspec import Box, WorldSpec
from sim.yamlfields import Fields

MAP_WALL_HEIGHT_M = 0.5
MAP_REFLECTIVITY = 0.7
_REQUIRED = ("image", "resolution", "origin")
_OPTIONAL = ("negate", "occupied_thresh", "free_thresh", "mode", "name", "wall_height", "reflectivity")


def load_mapserver(fields: Fields, path: Path, data: dict) -> tuple[WorldSpec, tuple[np.ndarray, float, tuple[float, float]]]:
    """A map_server map as a world without spawns and routes, and its free cells.

    Args:
        fields: readers naming `path`.
        path: the map's YAML (the image path is relative to its folder).
        data: the YAML's top-level mapping.

    Returns:
        (spec, (free bool [ny, nx] with row = y from the lower-left, resolution m,
        origin xy)).

    Raises:
        SimInputError: naming the file and field of any bad content, or the image.
    """
    fields.mapping(data, "", _REQUIRED, _OPTIONAL)
    if not isinstance(data["image"], str) or not data["image"]:
        raise fields.fail("image", f"expected a file name, got {data['image']!r}")
    res = fields.number(data["resolution"], "resolution", positive=True)
    origin = fields.vector(data["origin"], "origin", 3)
    if abs(origin[2]) > 1e-9:
        raise fields.fail("origin[2]", f"a rotated map origin (yaw {origin[2]}) is not supported; rotate the image")
    negate = data.get("negate", 0)
    if isinstance(negate, bool):
        negate = int(negate)
    if negate not in (0, 1):
        raise fields.fail("negate", f"must be 0 or 1, got {negate!r}")
    occ_t = fields.number(data.get("occupied_thresh", 0.65), "occupied_thresh", unit=True)
    free_t = fields.number(data.get("free_thresh", 0.196), "free_thresh", unit=True)
    if not free_t < occ_t:
        raise fields.fail("free_thresh", f"must be below occupied_thresh ({free_t} >= {occ_t})")
    if "mode" in data and data["mode"] not in ("trinary", "scale", "raw"):
        raise fields.fail("mode", f"must be trinary, scale or raw, got {data['mode']!r}")
    height = fields.number(data.get("wall_height", MAP_WALL_HEIGHT_M), "wall_height", positive=True)
    refl = fields.number(data.get("reflectivity", MAP_REFLECTIVITY), "reflectivity", unit=True)
    name = data.get("name", path.stem)
    if not isinstance(name, str):
        raise fields.fail("name", f"expected a string, got {name!r}")
    img_path = Path(data["image"])
    if not img_path.is_absolute():
        img_path = path.parent / img_path
    img = _read_image(fields, img_path)
    v = img.astype(np.float64)[::-1]  # top row first on disk; row = y from the lower-left here
    p = v / 255.0 if negate else (255.0 - v) / 255.0
    occupied = p > occ_t
    free = p < free_t
    ox, oy = float(origin[0]), float(origin[1])
    boxes = [Box(ox + (ix + w / 2) * res, oy + (iy + h / 2) * res, w * res, h * res, 0.0, height, refl)
             for ix, iy, w, h in cells_to_rects(occupied).tolist()]
    ny, nx = occupied.shape
    spec = WorldSpec(name=name, source=path, bounds=(ox, oy, ox + nx * res, oy + ny * res), boxes=boxes)
    return spec, (free, res, (ox, oy))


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
        except (ValueError, OverflowError):
            raise SimInputError(f"{path}: P2 PGM has a pixel value that is not an integer in 0..maxval") from None
    if px.min(initial=0) < 0:
        raise SimInputError(f"{path}: PGM pixel value {int(px.min())} is negative")
    if px.max(initial=0) > maxval:
        raise SimInputError(f"{path}: PGM pixel value {int(px.max())} exceeds maxval {maxval}")
    return np.round(px.reshape(height, width) * (255.0 / maxval)).astype(np.uint8)


def _read_image(fields: Fields, path: Path) -> np.ndarray:
    if not path.is_file():
        raise fields.fail("image", f"image file {path} not found")
    with open(path, "rb") as f:
        head = f.read(2)
    if path.suffix.lower() == ".pgm" or head in (b"P5", b"P2"):
        return read_pgm(path)
    import cv2  # heavy import, only for non-PGM images

    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise fields.fail("image", f"{path} is not an image OpenCV can read")
    return img
