"""ROS map_server IO: round trips, map_server semantics, bad files refused clearly."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from cslam.errors import InputError
from cslam.io.mapserver import L_FREE, L_OCC, load_map, save_map
from cslam.maps import OccupancyMap


def _map() -> OccupancyMap:
    rng = np.random.default_rng(3)
    lo = rng.choice([0.0, -2.0, 3.0], size=(37, 53), p=[0.4, 0.4, 0.2]).astype(np.float32)
    lo[0, 0] = 3.0  # lower-left corner occupied
    lo[-1, 0] = -2.0  # upper-left free
    return OccupancyMap(lo, 0.05, (-3.25, 12.5))


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _yaml(tmp_path: Path, image: str = "m.pgm", **overrides) -> Path:
    meta = {"image": image, "resolution": 0.1, "origin": [1.0, -2.0, 0.0], "negate": 0, "occupied_thresh": 0.65, "free_thresh": 0.196}
    meta.update(overrides)
    meta = {k: v for k, v in meta.items() if v is not None}
    return _write(tmp_path / "m.yaml", yaml.safe_dump(meta))


def test_round_trip_keeps_resolution_origin_and_cells(tmp_path):
    grid = _map()
    yaml_path = save_map(tmp_path / "robot0", grid)
    assert yaml_path == tmp_path / "robot0.yaml"
    back = load_map(yaml_path)
    assert back.resolution_m == 0.05
    assert back.origin_xy == (-3.25, 12.5)
    assert back.shape == grid.shape
    np.testing.assert_array_equal(back.trinary(), grid.trinary())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["robot0.pgm", "robot0.yaml"]  # no temp files left


def test_pgm_is_map_saver_trinary_top_row_first(tmp_path):
    grid = _map()
    save_map(tmp_path / "m.yaml", grid)
    data = (tmp_path / "m.pgm").read_bytes()
    assert data.startswith(b"P5\n")
    pixels = np.frombuffer(data[-grid.log_odds.size :], np.uint8).reshape(grid.shape)
    assert set(np.unique(pixels)) <= {0, 205, 254}
    assert pixels[-1, 0] == 0  # our row 0 (lower-left, occupied) is the file's last row
    assert pixels[0, 0] == 254  # our top-left (free) is the file's first row
    meta = yaml.safe_load((tmp_path / "m.yaml").read_text())
    assert meta["mode"] == "trinary" and meta["origin"] == [-3.25, 12.5, 0.0] and meta["negate"] == 0


def test_scale_mode_round_trip_keeps_classes(tmp_path):
    grid = _map()
    back = load_map(save_map(tmp_path / "s", grid, mode="scale"))
    np.testing.assert_array_equal(back.trinary(), grid.trinary())


def test_load_follows_map_server_thresholds_ascii_pgm(tmp_path):
    # p = (255 - v) / 255: 0 -> 1.0 occ; 80 -> 0.686 occ; 100 -> 0.608 unknown; 210 -> 0.176 free; 254 free
    _write(tmp_path / "m.pgm", "P2\n# comment\n5 1\n255\n0 80 100 210 254\n")
    grid = load_map(_yaml(tmp_path))
    np.testing.assert_array_equal(grid.log_odds[0], np.array([L_OCC, L_OCC, 0.0, L_FREE, L_FREE], np.float32))
    assert grid.resolution_m == 0.1 and grid.origin_xy == (1.0, -2.0)


def test_negate_inverts_pixels(tmp_path):
    _write(tmp_path / "m.pgm", "P2\n2 1\n255\n0 255\n")
    grid = load_map(_yaml(tmp_path, negate=1))
    assert grid.log_odds[0, 0] == pytest.approx(L_FREE) and grid.log_odds[0, 1] == pytest.approx(L_OCC)


def test_png_image_and_relative_path(tmp_path):
    (tmp_path / "img").mkdir()
    img = np.array([[0, 254], [205, 254]], np.uint8)  # top row first
    cv2.imwrite(str(tmp_path / "img" / "m.png"), img)
    grid = load_map(_yaml(tmp_path, image="img/m.png"))
    assert grid.trinary().tolist() == [[-1, 0], [100, 0]]  # row 0 = bottom row of the image


def test_yaml_without_resolution_is_refused(tmp_path):
    _write(tmp_path / "m.pgm", "P2\n1 1\n255\n0\n")
    with pytest.raises(InputError, match=r"m\.yaml.*resolution"):
        load_map(_yaml(tmp_path, resolution=None))


@pytest.mark.parametrize(
    "override, field",
    [({"resolution": "fine"}, "resolution"), ({"resolution": -1.0}, "resolution"), ({"origin": [0, "x", 0]}, "origin"), ({"origin": [0.0, 0.0, 0.5]}, "origin"), ({"negate": 2}, "negate"), ({"mode": "raw"}, "mode"), ({"occupied_thresh": 0.1}, "thresh")],
)
def test_bad_fields_are_refused_by_name(tmp_path, override, field):
    _write(tmp_path / "m.pgm", "P2\n1 1\n255\n0\n")
    with pytest.raises(InputError, match=field):
        load_map(_yaml(tmp_path, **override))


def test_corrupt_and_truncated_pgm_are_refused(tmp_path):
    yaml_path = _yaml(tmp_path)
    (tmp_path / "m.pgm").write_bytes(b"P5\n10 10\n255\n" + bytes(50))
    with pytest.raises(InputError, match=r"m\.pgm.*truncated"):
        load_map(yaml_path)
    (tmp_path / "m.pgm").write_bytes(b"P5\nten 10\n255\n" + bytes(100))
    with pytest.raises(InputError, match=r"m\.pgm.*corrupt"):
        load_map(yaml_path)
    (tmp_path / "m.pgm").write_bytes(b"GIF89a" + bytes(20))
    with pytest.raises(InputError, match=r"m\.pgm.*not a PGM"):
        load_map(yaml_path)
    (tmp_path / "m.pgm").write_bytes(b"P5\n10 10")
    with pytest.raises(InputError, match=r"m\.pgm.*truncated"):
        load_map(yaml_path)


def test_empty_map_and_missing_image_are_refused(tmp_path):
    yaml_path = _yaml(tmp_path)
    with pytest.raises(InputError, match=r"m\.pgm.*not found"):
        load_map(yaml_path)
    (tmp_path / "m.pgm").write_bytes(b"P5\n0 0\n255\n")
    with pytest.raises(InputError, match="empty"):
        load_map(yaml_path)
    with pytest.raises(InputError, match="empty"):
        save_map(tmp_path / "e", OccupancyMap(np.zeros((0, 4)), 0.05))


def test_missing_or_invalid_yaml_is_refused(tmp_path):
    with pytest.raises(InputError, match="no such map YAML"):
        load_map(tmp_path / "none.yaml")
    with pytest.raises(InputError, match="mapping"):
        load_map(_write(tmp_path / "l.yaml", "- 1\n- 2\n"))
    with pytest.raises(InputError, match="not valid YAML"):
        load_map(_write(tmp_path / "b.yaml", "image: [unclosed\n"))
    # safe_load only: a python tag is refused, not executed
    with pytest.raises(InputError, match="not valid YAML"):
        load_map(_write(tmp_path / "p.yaml", "image: !!python/object/apply:os.system ['true']\n"))
