"""World files: loading, strict validation, rasters, map_server maps, generated routes."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from scipy import ndimage

from sim.errors import SimInputError
from sim.astar import astar_grid
from sim.paths import WORLDS_DIR
from sim.worlds import (
    ROBOT_RADIUS_M,
    ROUTE_CLEARANCE_M,
    Box,
    Cylinder,
    WorldSpec,
    cells_to_rects,
    distance_to_obstacles,
    load_world,
    rasterize,
    read_pgm,
    world_names,
)

WORLDS = ["lab", "loop", "office", "maze"]
RES = 0.05


def cell(occ: np.ndarray, origin: tuple[float, float], x: float, y: float) -> bool:
    ix = int(math.floor((x - origin[0]) / RES))
    iy = int(math.floor((y - origin[1]) / RES))
    return bool(occ[iy, ix])


def dense(route: np.ndarray, step: float = 0.01) -> np.ndarray:
    pts = []
    for a, b in zip(route[:-1], route[1:]):
        n = max(2, int(np.ceil(np.linalg.norm(b - a) / step)) + 1)
        pts.append(a + np.linspace(0, 1, n)[:, None] * (b - a))
    return np.concatenate(pts)


# --------------------------------------------------------------------------- shipped worlds


def test_the_four_worlds_are_shipped():
    assert set(WORLDS) <= set(world_names())


@pytest.mark.parametrize(
    "name,size",
    [("lab", (5.1, 5.1)), ("loop", (12.1, 8.1)), ("office", (20.1, 15.1)), ("maze", (8.1, 8.1))],
)
def test_world_loads_with_four_closed_routes_that_keep_clearance(name, size):
    spec = load_world(name)
    assert spec.name == name
    np.testing.assert_allclose(spec.size_m, size, atol=1e-9)
    assert len(spec.spawns) == 4 and len(spec.routes) == 4
    assert not spec.generated
    occ, origin = rasterize(spec, RES, min_height_m=0.0)
    # independent of the exact geometry code: clearance from the raster's distance transform
    clear_m = ndimage.distance_transform_edt(~occ) * RES
    for spawn, route in zip(spec.spawns, spec.routes):
        np.testing.assert_allclose(route[0], spawn[:2])
        np.testing.assert_allclose(route[-1], spawn[:2])
        assert np.linalg.norm(np.diff(route, axis=0), axis=1).sum() > 7.0
        pts = dense(route)
        assert distance_to_obstacles(spec, pts).min() >= ROUTE_CLEARANCE_M
        ix = np.floor((pts[:, 0] - origin[0]) / RES).astype(int)
        iy = np.floor((pts[:, 1] - origin[1]) / RES).astype(int)
        # a cell centre within 0.3 m of a wall would show < 0.3 - cell diagonal
        assert clear_m[iy, ix].min() >= ROUTE_CLEARANCE_M - RES * math.sqrt(2)
    for i in range(4):
        for j in range(i + 1, 4):
            assert np.linalg.norm(spec.spawns[i][:2] - spec.spawns[j][:2]) > 2 * ROBOT_RADIUS_M


def test_reflectivity_varies_within_each_world():
    for name in WORLDS:
        spec = load_world(name)
        refl = np.array([b.reflectivity for b in spec.boxes] + [c.reflectivity for c in spec.cylinders])
        assert refl.min() <= 0.25 and refl.max() >= 0.85, name


def test_loop_lap_is_long():
    spec = load_world("loop")
    np.testing.assert_allclose(spec.route_lengths_m(), 34.4, atol=1e-9)


@pytest.mark.parametrize(
    "name,occupied,free",
    [
        # south wall centre line y=0 (thickness 0.1); the partition (5,2.5)-(4,2.5); the metal bin r=0.12 at (2.95,3.4)
        ("lab", [(2.5, 0.0), (4.5, 2.5), (3.98, 2.52), (2.95, 3.4), (2.95, 3.51)], [(2.5, 0.1), (4.5, 2.58), (3.93, 2.5), (2.95, 3.57)]),
        # block wall at y=1.4; corridor; hollow inside of the block; a pilaster at (6.8, 0.1)
        ("loop", [(6.0, 1.4), (10.6, 4.0), (6.8, 0.18)], [(6.0, 0.7), (6.0, 4.0), (6.8, 0.22)]),
        # the south corridor wall with a door at x=2.5 (free 2.0..3.0); north door at x=10
        ("office", [(1.0, 6.5), (1.97, 6.5), (10.0, 8.5 - 3.0)], [(2.5, 6.5), (2.03, 6.5), (10.0, 8.5)]),
        # maze: wall x=1.6 from y=4.8 to 6.4; passage between cells (0,0) and (1,0)
        ("maze", [(1.6, 5.6), (1.62, 4.76)], [(1.6, 0.8), (1.6, 4.0)]),
    ],
)
def test_raster_has_walls_where_the_yaml_says(name, occupied, free):
    spec = load_world(name)
    occ, origin = rasterize(spec, RES)
    assert origin == (spec.bounds[0], spec.bounds[1])
    for x, y in occupied:
        assert cell(occ, origin, x, y), (x, y)
    for x, y in free:
        assert not cell(occ, origin, x, y), (x, y)


# --------------------------------------------------------------------------- rasterize


def _spec(boxes=(), cylinders=(), bounds=(0.0, 0.0, 4.0, 4.0)) -> WorldSpec:
    return WorldSpec(name="t", source="test", bounds=bounds, boxes=list(boxes), cylinders=list(cylinders))


def test_axis_aligned_box_marks_exactly_the_cells_it_covers():
    # spans x 1.0..1.5, y 2.0..2.25: exactly 10 x 5 cells, edges on cell borders
    occ, _ = rasterize(_spec([Box(1.25, 2.125, 0.5, 0.25, 0.0, 0.5, 0.5)]), RES)
    assert occ.shape == (80, 80)
    iy, ix = np.nonzero(occ)
    assert occ.sum() == 50
    assert (ix.min(), ix.max(), iy.min(), iy.max()) == (20, 29, 40, 44)
    # shifted by a quarter cell it covers one more column and row
    occ2, _ = rasterize(_spec([Box(1.2625, 2.1375, 0.5, 0.25, 0.0, 0.5, 0.5)]), RES)
    assert occ2.sum() == 11 * 6


def test_rotated_box_and_cylinder_match_a_supersampled_area():
    spec = _spec([Box(2.0, 1.7, 1.2, 0.3, math.radians(33), 0.5, 0.5)], [Cylinder(1.0, 3.0, 0.37, 0.5, 0.5)])
    occ, origin = rasterize(spec, RES)
    # 16 x 16 samples per cell: a cell with any sample inside must be marked,
    # and a marked cell must lie within half a cell diagonal of a shape
    sub = (np.arange(16) + 0.5) / 16 * RES
    ny, nx = occ.shape
    xs = (np.arange(nx)[:, None] * RES + sub).ravel()
    ys = (np.arange(ny)[:, None] * RES + sub).ravel()
    gx, gy = np.meshgrid(xs, ys)
    d = distance_to_obstacles(spec, np.stack([gx.ravel(), gy.ravel()], axis=1)).reshape(gy.shape)
    hit = (d < 0).reshape(ny, 16, nx, 16).any(axis=(1, 3))
    assert (occ >= hit).all()
    centres = np.stack(np.meshgrid((np.arange(nx) + 0.5) * RES, (np.arange(ny) + 0.5) * RES), axis=-1).reshape(-1, 2)
    dc = distance_to_obstacles(spec, centres).reshape(ny, nx)
    assert (dc[occ] < RES * math.sqrt(2) / 2 + 1e-9).all()
    assert 0 < (occ & ~hit).sum() < 0.05 * occ.sum()  # only sliver overlaps the sampling missed


def test_min_height_leaves_out_low_obstacles():
    spec = _spec([Box(1.0, 1.0, 0.4, 0.4, 0.0, 0.1, 0.5), Box(3.0, 3.0, 0.4, 0.4, 0.0, 0.5, 0.5)])
    occ, _ = rasterize(spec, RES)
    assert occ.sum() == 64
    occ0, _ = rasterize(spec, RES, min_height_m=0.0)
    assert occ0.sum() == 128


def test_raster_origin_and_shape_place_the_same_walls():
    spec = load_world("lab")
    occ, origin = rasterize(spec, RES)
    occ2, origin2 = rasterize(spec, RES, origin_xy=(-1.05, -2.05), shape=(200, 150))
    assert origin2 == (-1.05, -2.05) and occ2.shape == (200, 150)
    np.testing.assert_array_equal(occ2[40:40 + occ.shape[0], 20:20 + occ.shape[1]][:, :130], occ[:, :130])
    assert occ2[:40].sum() == 0
    with pytest.raises(SimInputError, match="resolution_m"):
        rasterize(spec, 0.0)


# --------------------------------------------------------------------------- map_server maps


def draw_room() -> np.ndarray:
    """A 12 x 8 m floor plan at 0.05 m: outer walls, a partition, a table, a pillar, an unknown patch."""
    img = np.full((160, 240), 254, np.uint8)
    cv2.rectangle(img, (2, 2), (237, 157), 0, 3)
    cv2.line(img, (120, 2), (120, 100), 0, 3)
    cv2.rectangle(img, (40, 60), (70, 90), 0, -1)
    cv2.circle(img, (180, 50), 12, 0, -1)
    cv2.rectangle(img, (150, 110), (200, 130), 205, -1)  # p = 0.2: unknown
    return img


def write_map(tmp: Path, img: np.ndarray, image_name: str = "room.pgm", **extra) -> Path:
    if image_name.endswith(".pgm") and not extra.pop("ascii", False):
        assert cv2.imwrite(str(tmp / image_name), img)
    elif image_name.endswith(".pgm"):
        body = " ".join(str(v) for v in img.ravel())
        (tmp / image_name).write_text(f"P2\n# drawn by a test\n{img.shape[1]} {img.shape[0]}\n255\n{body}\n")
    else:
        assert cv2.imwrite(str(tmp / image_name), img)
    meta = dict(image=image_name, resolution=0.05, origin=[-1.0, -2.0, 0.0], negate=0,
                occupied_thresh=0.65, free_thresh=0.196)
    meta.update(extra)
    path = tmp / (Path(image_name).stem + ".yaml")
    path.write_text(yaml.safe_dump(meta))
    return path


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("room")
    img = draw_room()
    return img, write_map(tmp, img)


def test_mapserver_boxes_cover_exactly_the_occupied_cells(room):
    img, path = room
    spec = load_world(path, seed=1)
    truth = ((255.0 - img[::-1]) / 255.0) > 0.65
    occ, origin = rasterize(spec, 0.05, origin_xy=(-1.0, -2.0), shape=truth.shape)
    np.testing.assert_array_equal(occ, truth)
    assert spec.bounds == (-1.0, -2.0, 11.0, 6.0)
    assert len(spec.boxes) < truth.sum() / 50  # merged: 5774 cells into a few dozen boxes
    assert all(b.height == 0.5 and b.reflectivity == 0.7 for b in spec.boxes)


def test_mapserver_generated_spawns_and_routes_are_free_clear_and_closed(room):
    img, path = room
    spec = load_world(path, seed=1)
    assert spec.generated and len(spec.spawns) == 4 and spec.route_clearance_m == 0.3
    p = (255.0 - img[::-1]) / 255.0
    unknown = (p >= 0.196) & (p <= 0.65)
    xy = np.array([s[:2] for s in spec.spawns])
    assert distance_to_obstacles(spec, xy).min() >= 0.3
    assert min(np.linalg.norm(a - b) for i, a in enumerate(xy) for b in xy[i + 1:]) >= 0.5
    for spawn, route in zip(spec.spawns, spec.routes):
        np.testing.assert_allclose(route[0], spawn[:2])
        np.testing.assert_allclose(route[-1], spawn[:2])
        # the spawn faces its first waypoint
        d = route[1] - route[0]
        assert abs(math.remainder(spawn[2] - math.atan2(d[1], d[0]), 2 * math.pi)) < 1e-9
        pts = dense(route)
        assert distance_to_obstacles(spec, pts).min() >= 0.3
        ix = np.floor((pts[:, 0] + 1.0) / 0.05).astype(int)
        iy = np.floor((pts[:, 1] + 2.0) / 0.05).astype(int)
        assert not unknown[iy, ix].any()
        # a tour of a good part of the map: the route spans most of both axes
        span = pts.max(axis=0) - pts.min(axis=0)
        assert span[0] > 0.5 * 12 and span[1] > 0.5 * 8
        assert len(route) < 60  # simplified to waypoints, not a cell path


def test_generated_routes_are_seeded(room):
    _, path = room
    a, b, c = load_world(path, seed=5), load_world(path, seed=5), load_world(path, seed=6)
    for ra, rb in zip(a.routes, b.routes):
        np.testing.assert_array_equal(ra, rb)
    np.testing.assert_array_equal(np.array(a.spawns), np.array(b.spawns))
    assert not np.allclose(np.array(a.spawns), np.array(c.spawns))
    assert any(ra.shape != rc.shape or not np.allclose(ra, rc) for ra, rc in zip(a.routes, c.routes))


def test_mapserver_num_robots(room):
    _, path = room
    spec = load_world(path, num_robots=2, seed=0)
    assert len(spec.spawns) == len(spec.routes) == 2
    with pytest.raises(SimInputError, match="num_robots"):
        load_world(path, num_robots=0)


@pytest.mark.parametrize("kind", ["ascii", "png", "negate"])
def test_mapserver_p2_png_and_negate_read_the_same_occupancy(tmp_path, room, kind):
    img, path = room
    ref = load_world(path, num_robots=1)
    if kind == "ascii":
        other = write_map(tmp_path, img, "room.pgm", ascii=True)
    elif kind == "png":
        other = write_map(tmp_path, img, "room.png")
    else:
        other = write_map(tmp_path, 255 - img, "room.pgm", negate=1)
    spec = load_world(other, num_robots=1)
    assert spec.boxes == ref.boxes


def test_read_pgm_16_bit(tmp_path):
    px = np.array([[0, 1000], [65535, 30000]], dtype=">u2")
    (tmp_path / "a.pgm").write_bytes(b"P5\n2 2\n65535\n" + px.tobytes())
    np.testing.assert_array_equal(read_pgm(tmp_path / "a.pgm"), [[0, 4], [255, 117]])


def _check_cover(occ: np.ndarray, rects: np.ndarray) -> None:
    cover = np.zeros(occ.shape, int)
    for ix, iy, w, h in rects:
        cover[iy:iy + h, ix:ix + w] += 1
    np.testing.assert_array_equal(cover, occ.astype(int))  # union = occ, no overlaps


def test_cells_to_rects_is_an_exact_disjoint_cover_with_few_rects():
    rng = np.random.default_rng(3)
    for _ in range(5):
        occ = np.zeros((200, 300), bool)
        for _ in range(12):  # walls and furniture: a union of 12 rectangles
            x, y = rng.integers(0, 280), rng.integers(0, 180)
            occ[y:y + rng.integers(2, 40), x:x + rng.integers(2, 80)] = True
        rects = cells_to_rects(occ)
        _check_cover(occ, rects)
        row_runs = (np.diff(np.pad(occ.astype(int), ((0, 0), (1, 0))), axis=1) == 1).sum()
        assert len(rects) <= 2 * 12 and len(rects) < row_runs / 5
    blobs = ndimage.binary_dilation(rng.random((60, 80)) < 0.03, iterations=2)
    _check_cover(blobs, cells_to_rects(blobs))
    assert cells_to_rects(np.zeros((4, 4), bool)).shape == (0, 4)


def test_yaml_world_without_spawns_gets_generated_ones(tmp_path):
    data = yaml.safe_load((WORLDS_DIR / "maze.yaml").read_text())
    del data["spawns"], data["routes"]
    (tmp_path / "m.yaml").write_text(yaml.safe_dump(data))
    spec = load_world(tmp_path / "m.yaml", seed=2)
    assert spec.generated and len(spec.routes) == 4
    for r in spec.routes:
        assert distance_to_obstacles(spec, dense(r)).min() >= 0.3
        np.testing.assert_allclose(r[0], r[-1])
    # spawns given, routes left out: routes start from the given spawns
    data = yaml.safe_load((WORLDS_DIR / "lab.yaml").read_text())
    del data["routes"]
    (tmp_path / "l.yaml").write_text(yaml.safe_dump(data))
    spec = load_world(tmp_path / "l.yaml", num_robots=2)
    assert len(spec.routes) == 2
    np.testing.assert_allclose(spec.routes[1][0], [4.4, 4.4])
    assert spec.route_lengths_m().min() > 5.0


def test_num_robots_keeps_the_first_spawns_and_refuses_too_many():
    spec = load_world("office", num_robots=2)
    assert len(spec.spawns) == len(spec.routes) == 2
    np.testing.assert_allclose(spec.spawns[1], [18.8, 7.5, math.pi * (-1 if spec.spawns[1][2] < 0 else 1)])
    with pytest.raises(SimInputError, match=r"office.yaml: spawns: the world has 4 spawns, num_robots=5"):
        load_world("office", num_robots=5)


# --------------------------------------------------------------------------- bad files


def _lab() -> dict:
    return yaml.safe_load((WORLDS_DIR / "lab.yaml").read_text())


def _bad(edit):
    def make():
        d = _lab()
        edit(d)
        return d
    return make


BAD_YAML = [
    ("missing field", _bad(lambda d: d["walls"][1].pop("end")), r"walls\[1\]\.end: missing required field"),
    ("wrong type", _bad(lambda d: d["boxes"][0].update(size="big")), r"boxes\[0\]\.size: expected a list of 2 numbers"),
    ("bool as number", _bad(lambda d: d["boxes"][1].update(height=True)), r"boxes\[1\]\.height: expected a number"),
    ("negative thickness", _bad(lambda d: d["walls"][1].update(thickness=-0.1)), r"walls\[1\]\.thickness: must be > 0"),
    ("negative size", _bad(lambda d: d["boxes"][1].update(size=[0.5, -0.4])), r"boxes\[1\]\.size\[1\]: must be > 0"),
    ("zero radius", _bad(lambda d: d["cylinders"][0].update(radius=0)), r"cylinders\[0\]\.radius: must be > 0"),
    ("reflectivity", _bad(lambda d: d["cylinders"][1].update(reflectivity=1.5)), r"cylinders\[1\]\.reflectivity: must be in \[0, 1\]"),
    ("unknown top key", _bad(lambda d: d.update(colour="red")), r"lab.yaml: colour: unknown key"),
    ("unknown nested key", _bad(lambda d: d["boxes"][0].update(colour="red")), r"boxes\[0\]\.colour: unknown key"),
    ("unknown default", _bad(lambda d: d["defaults"]["wall"].update(width=1)), r"defaults\.wall\.width: unknown key"),
    ("spawn in wall", _bad(lambda d: d["spawns"][1].update(xy=[2.5, 0.02])), r"spawns\[1\]\.xy: \[2\.5, 0\.02\] is inside an obstacle"),
    ("spawn near wall", _bad(lambda d: d["spawns"][1].update(xy=[2.5, 0.25])), r"spawns\[1\]\.xy: .* need >= 0\.3 m"),
    ("spawn outside", _bad(lambda d: d["spawns"][2].update(xy=[9.0, 9.0])), r"spawns\[2\]\.xy: .* outside the world bounds"),
    ("overlapping spawns", _bad(lambda d: d["spawns"][3].update(xy=[0.75, 0.65])), r"spawns\[3\]\.xy: overlaps spawns\[0\]"),
    ("route through wall", _bad(lambda d: d["routes"][2].insert(1, [0.6, -1.0])), r"routes\[2\]: segment 1 .* passes through an obstacle"),
    ("route near furniture", _bad(lambda d: d["routes"][0].insert(0, [1.1, 0.85])), r"routes\[0\]: segment 0 .* need >= 0\.3 m"),
    ("route count", _bad(lambda d: d["routes"].pop()), r"routes: 3 routes for 4 spawns"),
    ("waypoint type", _bad(lambda d: d["routes"][1].__setitem__(0, [1.0, "x"])), r"routes\[1\]\[0\]\[1\]: expected a number"),
    ("routes without spawns", _bad(lambda d: d.pop("spawns")), r"routes: given without spawns"),
    ("bounds", _bad(lambda d: d.update(bounds=[5, 0, 0, 5])), r"bounds: need xmin < xmax"),
    ("wall form", _bad(lambda d: d["walls"][0].update(closed="yes")), r"walls\[0\]\.closed: expected true or false"),
]


@pytest.mark.parametrize("label,make,pattern", BAD_YAML, ids=[b[0] for b in BAD_YAML])
def test_bad_world_file_names_the_file_and_field(tmp_path, label, make, pattern):
    path = tmp_path / "lab.yaml"
    path.write_text(yaml.safe_dump(make(), sort_keys=False))
    with pytest.raises(SimInputError, match=pattern) as info:
        load_world(path)
    assert str(path) in str(info.value)


def test_unparsable_and_missing_files(tmp_path):
    (tmp_path / "x.yaml").write_text("walls: [ {start: [0, 0]\n")
    with pytest.raises(SimInputError, match=r"x\.yaml: not valid YAML"):
        load_world(tmp_path / "x.yaml")
    (tmp_path / "y.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(SimInputError, match=r"y\.yaml: expected a mapping"):
        load_world(tmp_path / "y.yaml")
    with pytest.raises(SimInputError, match="known worlds: .*lab"):
        load_world("atlantis")
    with pytest.raises(SimInputError, match="not found"):
        load_world(tmp_path / "nope.yaml")


def test_bad_mapserver_files(tmp_path):
    img = draw_room()
    path = write_map(tmp_path, img)
    full = (tmp_path / "room.pgm").read_bytes()
    (tmp_path / "room.pgm").write_bytes(full[: len(full) // 2])
    with pytest.raises(SimInputError, match=r"room\.pgm: truncated PGM: 240x160 needs 38400 bytes"):
        load_world(path)
    (tmp_path / "room.pgm").write_text("this is no image\n")
    with pytest.raises(SimInputError, match=r"room\.pgm: not a PGM file"):
        load_world(path)
    (tmp_path / "room.pgm").write_bytes(b"P5\n240 \n")
    with pytest.raises(SimInputError, match=r"room\.pgm: PGM header"):
        load_world(path)
    (tmp_path / "fake.png").write_text("not a png either")
    bad_png = write_map(tmp_path, img, "fake.png")
    (tmp_path / "fake.png").write_text("not a png either")
    with pytest.raises(SimInputError, match=r"fake\.yaml: image: .*fake\.png is not an image"):
        load_world(bad_png)
    for key, value, pattern in [
        ("resolution", -0.05, r"resolution: must be > 0"),
        ("origin", [0, 0], r"origin: expected a list of 3 numbers"),
        ("origin", [0, 0, 0.5], r"origin\[2\]: a rotated map origin"),
        ("negate", 2, r"negate: must be 0 or 1"),
        ("free_thresh", 0.9, r"free_thresh: must be below occupied_thresh"),
        ("colour", "red", r"colour: unknown key"),
        ("image", "missing.pgm", r"image: image file .*missing\.pgm not found"),
    ]:
        cv2.imwrite(str(tmp_path / "room.pgm"), img)
        meta = yaml.safe_load(path.read_text())
        meta[key] = value
        path.write_text(yaml.safe_dump(meta))
        with pytest.raises(SimInputError, match=pattern) as info:
            load_world(path)
        assert "room.yaml" in str(info.value)
        write_map(tmp_path, img)
    meta = yaml.safe_load(path.read_text())
    del meta["resolution"]
    path.write_text(yaml.safe_dump(meta))
    with pytest.raises(SimInputError, match=r"room\.yaml: resolution: missing required field"):
        load_world(path)


def test_tight_map_steps_the_route_clearance_down(tmp_path):
    img = np.zeros((60, 80), np.uint8)  # 4 x 3 m of wall ...
    img[4:56, 4:76] = 254  # ... with a room inside it ...
    img[16:44, 16:64] = 0  # ... filled by a block: a ring corridor 0.6 m wide
    spec = load_world(write_map(tmp_path, img), num_robots=2, seed=0)
    assert spec.route_clearance_m == 0.2
    for r in spec.routes:
        d = distance_to_obstacles(spec, dense(r))
        assert 0.2 <= d.min() <= 0.3 + 1e-9
        assert np.linalg.norm(np.diff(r, axis=0), axis=1).sum() > 5.0


def test_map_without_free_space_is_refused(tmp_path):
    img = np.zeros((40, 40), np.uint8)
    img[10:20, 10:20] = 254  # a 0.5 x 0.5 m hole: no room for a robot with 0.15 m clearance
    path = write_map(tmp_path, img)
    with pytest.raises(SimInputError, match=r"room\.yaml: cannot generate spawns and routes for 4 robots"):
        load_world(path)


# --------------------------------------------------------------------------- A* (numba)


def _path_cost(path: np.ndarray, cost: np.ndarray) -> float:
    step = np.linalg.norm(np.diff(path, axis=0), axis=1)
    c = cost[path[:, 1], path[:, 0]]
    return float((step * 0.5 * (c[:-1] + c[1:])).sum())


def test_astar_goes_around_a_wall_on_the_shortest_8_connected_path():
    region = np.ones((20, 20), dtype=bool)
    region[0:15, 10] = False  # wall at x = 10 from y = 0 to 14: the only way past is y >= 15
    path = astar_grid(region, np.ones((20, 20)), (5, 5), (15, 5))
    assert path.dtype == np.int64 and path[0].tolist() == [5, 5] and path[-1].tolist() == [15, 5]
    steps = np.abs(np.diff(path, axis=0))
    assert steps.max() == 1 and (steps.sum(axis=1) > 0).all()
    assert region[path[:, 1], path[:, 0]].all()
    # via cell (10, 15): octile distance 5 sqrt2 + 5 each way
    assert _path_cost(path, np.ones((20, 20))) == pytest.approx(10 * math.sqrt(2) + 10, abs=1e-9)


def test_astar_detours_around_expensive_cells():
    region = np.ones((5, 21), dtype=bool)
    cost = np.ones((5, 21))
    cost[2, 5:16] = 3.0  # the straight row y = 2 is expensive in its middle
    path = astar_grid(region, cost, (0, 2), (20, 2))
    assert (cost[path[:, 1], path[:, 0]] == 1.0).all()
    assert _path_cost(path, cost) == pytest.approx(18 + 2 * math.sqrt(2), abs=1e-9)


def test_astar_unreachable_goal_and_bad_input():
    region = np.ones((10, 10), dtype=bool)
    region[:, 4] = False
    assert astar_grid(region, np.ones((10, 10)), (1, 1), (8, 8)).shape == (0, 2)
    with pytest.raises(SimInputError, match="outside the 10 x 10 grid"):
        astar_grid(region, np.ones((10, 10)), (1, 1), (10, 3))
    with pytest.raises(SimInputError, match="same 2-D shape"):
        astar_grid(region, np.ones((10, 9)), (1, 1), (2, 2))


def test_astar_compiles_one_specialisation_whatever_the_argument_types():
    from sim.astar import _astar_grid

    region = np.ones((30, 40), dtype=bool)
    astar_grid(region, np.ones((30, 40)), (0, 0), (39, 29))
    # int32 cells, float32 and non-contiguous arrays reach the kernel as the same types
    wide = np.ones((30, 80), dtype=np.float32)
    path = astar_grid(region.astype(np.uint8)[:, :], wide[:, ::2], np.array([3, 4], np.int32), np.array([30, 20], np.int32))
    assert len(path) == 28  # the start and max(dx, dy) = 27 steps
    assert len(_astar_grid.signatures) == 1
    stats = _astar_grid.stats
    # compiled, or loaded from the cache, exactly once in this process
    assert sum(stats.cache_hits.values()) + sum(stats.cache_misses.values()) == 1


_CACHE_PROBE = """
import json
import numpy as np
from sim.astar import _astar_grid, astar_grid
astar_grid(np.ones((20, 20), bool), np.ones((20, 20)), (0, 0), (19, 19))
s = _astar_grid.stats
print(json.dumps({"hits": sum(s.cache_hits.values()), "misses": sum(s.cache_misses.values()),
                  "path": s.cache_path}))
"""


@pytest.mark.slow
def test_astar_cache_is_written_next_to_the_source_of_a_fresh_clone(tmp_path):
    import json
    import os
    import shutil
    import subprocess
    import sys

    import sim

    clone = tmp_path / "sim"
    clone.mkdir()
    for name in ("__init__.py", "errors.py", "astar.py"):
        shutil.copy(Path(sim.__file__).parent / name, clone / name)  # new mtimes, as a clone has
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["PYTHONPATH"] = str(tmp_path)
    runs = []
    for _ in range(2):
        out = subprocess.run([sys.executable, "-c", _CACHE_PROBE], cwd=tmp_path, env=env,
                             capture_output=True, text=True, check=True)
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    assert [(r["hits"], r["misses"]) for r in runs] == [(0, 1), (1, 0)]
    assert Path(runs[0]["path"]) == clone / "__pycache__"
    assert list((clone / "__pycache__").glob("astar._astar_grid-*.nbc"))
