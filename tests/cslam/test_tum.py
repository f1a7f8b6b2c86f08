"""TUM trajectory files: round trip, the written layout, read errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cslam.errors import InputError
from cslam.io.tum import read_tum, write_tum


def test_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(7)
    n = 500
    t = 1134864629.895182 + np.cumsum(rng.integers(1, 200_000, n)) * 1e-6  # microsecond stamps, epoch-sized
    poses = np.column_stack([rng.uniform(-80, 80, n), rng.uniform(-80, 80, n), rng.uniform(-np.pi, np.pi, n)])
    path = tmp_path / "traj.tum"
    write_tum(path, t, poses)
    t2, poses2 = read_tum(path)
    np.testing.assert_allclose(t2, t, rtol=0, atol=1e-6)
    np.testing.assert_allclose(poses2[:, :2], poses[:, :2], rtol=0, atol=1e-9)
    dyaw = (poses2[:, 2] - poses[:, 2] + np.pi) % (2 * np.pi) - np.pi
    assert np.max(np.abs(dyaw)) < 1e-8
    assert np.all((poses2[:, 2] >= -np.pi) & (poses2[:, 2] < np.pi))


def test_written_layout_is_yaw_only_quaternion(tmp_path: Path) -> None:
    path = tmp_path / "traj.tum"
    write_tum(path, [1.5, 2.0], [[1.0, 2.0, np.pi / 2], [-3.0, 0.5, -np.pi / 3]])
    rows = [line.split() for line in path.read_text().splitlines() if not line.startswith("#")]
    assert len(rows) == 2 and all(len(r) == 8 for r in rows)
    vals = np.array(rows, dtype=float)
    np.testing.assert_allclose(vals[0], [1.5, 1.0, 2.0, 0, 0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4)], atol=1e-9)
    np.testing.assert_allclose(vals[1, 6:], [np.sin(-np.pi / 6), np.cos(-np.pi / 6)], atol=1e-9)


def test_reads_unnormalised_and_general_quaternions(tmp_path: Path) -> None:
    path = tmp_path / "other.tum"
    yaw = 0.7
    # a quaternion scaled by 2, and one from another tool with a tiny roll
    path.write_text(
        f"# from another tool\n0.0 1 2 0.3 0 0 {2 * np.sin(yaw / 2)} {2 * np.cos(yaw / 2)}\n\n"
        f"1.0 1 2 0.3 0.001 0 {np.sin(yaw / 2)} {np.cos(yaw / 2)}\n"
    )
    t, poses = read_tum(path)
    assert t.tolist() == [0.0, 1.0]
    assert poses[0, 2] == pytest.approx(yaw, abs=1e-12)
    assert poses[1, 2] == pytest.approx(yaw, abs=1e-5)


@pytest.mark.parametrize(
    "content, pattern",
    [
        ("0 1 2 0 0 0 0 1\n1 1 2 0 0 0 1\n", r"t\.tum:2: TUM line expects 8 fields"),
        ("0 1 2 0 0 0 0 1\n1 1 two 0 0 0 0 1\n", r"t\.tum:2: field 3 \('two'\) is not a number"),
        ("0 1 2 0 0 0 0 1\n0 1 2 0 0 0 0 1\n", r"t\.tum:2: timestamp 0\.000000 does not increase"),
        ("# c\n0 1 2 0 0 0 0 0\n", r"t\.tum:2: zero quaternion"),
        ("0 1 nan 0 0 0 0 1\n", r"t\.tum:1: non-finite"),
        ("# only a comment\n", r"t\.tum: no poses"),
        ("", r"t\.tum: no poses"),
    ],
)
def test_read_errors_name_file_and_line(tmp_path: Path, content: str, pattern: str) -> None:
    path = tmp_path / "t.tum"
    path.write_text(content)
    with pytest.raises(InputError, match=pattern):
        read_tum(path)


def test_write_rejects_bad_shapes(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="poses"):
        write_tum(tmp_path / "x.tum", [0.0, 1.0], np.zeros((3, 3)))
    with pytest.raises(ValueError, match="finite"):
        write_tum(tmp_path / "x.tum", [0.0], [[np.nan, 0.0, 0.0]])
