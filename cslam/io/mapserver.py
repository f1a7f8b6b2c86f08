"""ROS map_server maps: `name.pgm` + `name.yaml`, read and written as map_server does.

Reading follows map_server's semantics: a pixel value v gives the occupancy
probability p = (255 - v) / 255 (v / 255 when `negate: 1`); p > occupied_thresh
is occupied, p < free_thresh is free, anything between is unknown. In `trinary`
mode occupied / free cells get fixed log-odds (L_OCC / L_FREE); in `scale` mode
known cells keep the graded evidence logit(p). The image path is relative to
the YAML. PGM (P5 binary, P2 ASCII; 8 or 16 bit) is parsed here; PNG and other
formats go through cv2.

Writing follows map_saver: P5, top row first, 0 = occupied, 254 = free,
205 = unknown (`trinary`), or 255 * (1 - p) for known cells (`scale`). Both
files are written atomically (temp file + rename), image first, so a crash
never leaves a YAML pointing at half an image.

An origin yaw other than 0 is refused (InputError): `OccupancyMap` has no
rotation, and map_server's own consumers mostly ignore it.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import yaml

from cslam.errors import InputError
from cslam.io.atomic import atomic_write
from cslam.maps import FREE_THRESH, OCCUPIED_THRESH, OccupancyMap

# Log-odds given to cells of a trinary map: p = 0.9 / 0.1. Strong enough to be
# clearly classified, weak enough that two disagreeing maps cancel to unknown.
L_OCC = float(math.log(0.9 / 0.1))
L_FREE = -L_OCC
_P_CLIP = 0.02  # scale mode: keep logit(p) finite for pixels 0 and 255
_MODES = ("trinary", "scale")
_YAW_TOL_RAD = 1e-6


def save_map(
    path: str | os.PathLike,
    grid: OccupancyMap,
    *,
    occupied_thresh: float = OCCUPIED_THRESH,
    free_thresh: float = FREE_THRESH,
    mode: str = "trinary",
) -> Path:
    """Write `grid` as a map_server pair.

    Args:
        path: a stem (`out/map`) or the YAML path (`out/map.yaml`); the image is
            written next to it as `<stem>.pgm`.
        grid: the map.
        occupied_thresh, free_thresh: thresholds on occupancy probability that
            classify cells, also written into the YAML.
        mode: "trinary" (map_saver's 0/254/205) or "scale".

    Returns:
        The path of the YAML file.

    Raises:
        InputError: bad thresholds or mode, or an empty map.
    """
    if mode not in _MODES:
        raise InputError(f"save_map: mode must be one of {_MODES}, got {mode!r}")
    if not (0.0 <= free_thresh < occupied_thresh <= 1.0):
        raise InputError(
            f"save_map: need 0 <= free_thresh < occupied_thresh <= 1, got {free_thresh}, {occupied_thresh}"
        )
    if grid.log_odds.size == 0:
        raise InputError("save_map: the map is empty (0 cells)")
    path = Path(path)
    yaml_path = path if path.suffix in (".yaml", ".yml") else path.with_name(path.name + ".yaml")
    pgm_path = yaml_path.with_suffix(".pgm")
    yaml_path.parent.mkdir(parents=True, exist_ok=True)

    p = grid.probability()
    known = grid.known()
    if mode == "trinary":
        img = np.full(grid.shape, 205, dtype=np.uint8)
        img[known & (p < free_thresh)] = 254
        img[known & (p > occupied_thresh)] = 0
    else:
        img = np.clip(np.round(255.0 * (1.0 - p)), 0, 255).astype(np.uint8)
        img[~known] = 205
    img = img[::-1]  # PGM stores the top row first; our row 0 is the bottom
    header = f"P5\n# CREATOR: cslam.io.mapserver {grid.resolution_m:.6f} m/pix\n{img.shape[1]} {img.shape[0]}\n255\n"
    atomic_write(pgm_path, header.encode("ascii") + np.ascontiguousarray(img).tobytes())

    meta = {
        "image": pgm_path.name,
        "mode": mode,
        "resolution": float(grid.resolution_m),
        "origin": [float(grid.origin_xy[0]), float(grid.origin_xy[1]), 0.0],
        "negate": 0,
        "occupied_thresh": float(occupied_thresh),
        "free_thresh": float(free_thresh),
    }
    atomic_write(yaml_path, yaml.safe_dump(meta, sort_keys=False).encode("utf-8"))
    return yaml_path


def load_map(yaml_path: str | os.PathLike) -> OccupancyMap:
    """Read a map_server pair into an `OccupancyMap`.

    Args:
        yaml_path: the map's YAML file.

    Returns:
        The map, row 0 at the bottom, origin at the lower-left corner.

    Raises:
        InputError: unreadable YAML, a missing or non-numeric field, an origin
            yaw other than 0, a missing / truncated / corrupt image, an empty map.
    """
    yaml_path = Path(yaml_path)
    try:
        text = yaml_path.read_text()
    except FileNotFoundError:
        raise InputError(f"{yaml_path}: no such map YAML") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{yaml_path}: cannot read: {exc}") from None
    try:
        meta = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise InputError(f"{yaml_path}: not valid YAML: {str(exc).splitlines()[0]}") from None
    except RecursionError:
        raise InputError(f"{yaml_path}: not valid YAML: nested too deeply") from None
    if not isinstance(meta, dict):
        raise InputError(f"{yaml_path}: expected a mapping of map_server fields")

    def field(name: str, default: object = None) -> object:
        if name not in meta:
            if default is None:
                raise InputError(f"{yaml_path}: missing field `{name}`")
            return default
        return meta[name]

    def number(name: str, default: float | None = None) -> float:
        value = field(name, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise InputError(f"{yaml_path}: field `{name}` must be a finite number, got {value!r}")
        return float(value)

    image_name = field("image")
    if not isinstance(image_name, str) or not image_name:
        raise InputError(f"{yaml_path}: field `image` must be a file name, got {image_name!r}")
    resolution = number("resolution")
    if resolution <= 0:
        raise InputError(f"{yaml_path}: field `resolution` must be > 0, got {resolution}")
    origin = field("origin")
    if not isinstance(origin, (list, tuple)) or len(origin) not in (2, 3):
        raise InputError(f"{yaml_path}: field `origin` must be [x, y, yaw], got {origin!r}")
    for value in origin:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise InputError(f"{yaml_path}: field `origin` must hold finite numbers, got {origin!r}")
    if len(origin) == 3 and abs(float(origin[2])) > _YAW_TOL_RAD:
        raise InputError(f"{yaml_path}: field `origin` has yaw {origin[2]}; only yaw 0 is supported")
    negate = number("negate", 0)
    if negate not in (0.0, 1.0):
        raise InputError(f"{yaml_path}: field `negate` must be 0 or 1, got {meta['negate']!r}")
    occupied_thresh = number("occupied_thresh", OCCUPIED_THRESH)
    free_thresh = number("free_thresh", FREE_THRESH)
    if not (0.0 <= free_thresh <= occupied_thresh <= 1.0):
        raise InputError(
            f"{yaml_path}: fields `free_thresh` {free_thresh} / `occupied_thresh` {occupied_thresh} "
            "must satisfy 0 <= free <= occupied <= 1"
        )
    mode = field("mode", "trinary")
    if mode not in _MODES:
        raise InputError(f"{yaml_path}: field `mode` must be one of {_MODES}, got {mode!r}")

    image_path = Path(image_name)
    if not image_path.is_absolute():
        image_path = yaml_path.parent / image_path
    pixels = _read_image(image_path)  # float in [0, 1] after scaling by maxval, top row first
    if pixels.size == 0:
        raise InputError(f"{image_path}: the map image is empty (0 pixels)")
    p = pixels if negate else 1.0 - pixels
    p = p[::-1]  # our row 0 is the bottom row
    occupied = p > occupied_thresh
    free = p < free_thresh
    if mode == "trinary":
        log_odds = np.zeros(p.shape, dtype=np.float32)
        log_odds[occupied] = L_OCC
        log_odds[free] = L_FREE
    else:
        pc = np.clip(p, _P_CLIP, 1.0 - _P_CLIP)
        log_odds = np.where(occupied | free, np.log(pc / (1.0 - pc)), 0.0).astype(np.float32)
    return OccupancyMap(log_odds, resolution, (float(origin[0]), float(origin[1])))


def _read_image(path: Path) -> np.ndarray:
    """Pixels of a map image as float64 in [0, 1] (value / maxval), top row first."""
    if not path.is_file():
        raise InputError(f"{path}: map image not found (field `image`)")
    if path.suffix.lower() in (".pgm", ".pnm"):
        return _read_pgm(path)
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"{path}: cannot decode the map image (corrupt or unsupported format)")
    if img.ndim == 3:
        # map_server averages the colour channels and ignores alpha in trinary mode
        img = img[..., : min(3, img.shape[2])].mean(axis=2)
    maxval = 65535.0 if img.dtype == np.uint16 else 255.0
    return img.astype(np.float64) / maxval


def _read_pgm(path: Path) -> np.ndarray:
    """Parse a binary (P5) or ASCII (P2) PGM; raises InputError on anything malformed."""
    data = path.read_bytes()
    magic = data[:2]
    if magic not in (b"P5", b"P2"):
        raise InputError(f"{path}: not a PGM file (magic {magic!r}, expected P5 or P2)")
    tokens: list[bytes] = []
    pos = 2
    n = len(data)
    # header: width, height, maxval, whitespace-separated, '#' comments to end of line
    while len(tokens) < 3:
        while pos < n and data[pos : pos + 1].isspace():
            pos += 1
        if pos < n and data[pos : pos + 1] == b"#":
            while pos < n and data[pos : pos + 1] not in (b"\n", b"\r"):
                pos += 1
            continue
        start = pos
        while pos < n and not data[pos : pos + 1].isspace() and data[pos : pos + 1] != b"#":
            pos += 1
        if start == pos:
            raise InputError(f"{path}: truncated PGM header")
        tokens.append(data[start:pos])
    try:
        width, height, maxval = (int(t) for t in tokens)
    except ValueError:
        raise InputError(f"{path}: corrupt PGM header {b' '.join(tokens)!r}") from None
    if width <= 0 or height <= 0:
        raise InputError(f"{path}: the map image is empty ({width} x {height} pixels)")
    if not (0 < maxval < 65536):
        raise InputError(f"{path}: PGM maxval must be 1..65535, got {maxval}")
    count = width * height
    if magic == b"P5":
        pos += 1  # exactly one whitespace byte after maxval
        dtype = np.dtype(">u2") if maxval > 255 else np.dtype(np.uint8)
        need = count * dtype.itemsize
        if n - pos < need:
            raise InputError(f"{path}: truncated PGM: {width} x {height} needs {need} bytes, found {n - pos}")
        values = np.frombuffer(data, dtype=dtype, count=count, offset=pos)
    else:
        try:
            values = np.array(data[pos:].split(), dtype=np.int64)
        except (ValueError, OverflowError):
            raise InputError(f"{path}: corrupt P2 PGM: a pixel value is not an integer in 0..maxval") from None
        if values.size < count:
            raise InputError(f"{path}: truncated PGM: {width} x {height} needs {count} values, found {values.size}")
        values = values[:count]
    if values.max(initial=0) > maxval:
        raise InputError(f"{path}: corrupt PGM: a pixel exceeds maxval {maxval}")
    if values.min(initial=0) < 0:
        raise InputError(f"{path}: corrupt PGM: negative pixel value {int(values.min())}")
    return values.reshape(height, width).astype(np.float64) / float(maxval)
