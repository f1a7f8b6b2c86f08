"""CARMEN log reading: the aces slice, the whole logs when present, malformed logs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cslam.errors import InputError
from cslam.io.carmen import read_carmen
from cslam.io.logs import read_log
from tests.cslam.datasets import DATASETS

DATA = Path(__file__).resolve().parents[1] / "data"
SLICE = DATA / "aces_head300.clf"
needs_datasets = pytest.mark.skipif(not DATASETS.is_dir(), reason=f"real logs not present at {DATASETS}")


def slice_lines() -> list[str]:
    return SLICE.read_text().splitlines(keepends=True)


def flaser_linenos(lines: list[str]) -> list[int]:
    """1-based line numbers of the FLASER lines."""
    return [i + 1 for i, line in enumerate(lines) if line.startswith("FLASER")]


def test_aces_slice_counts_spec_and_values() -> None:
    data = read_log(SLICE)
    assert len(data.readings) == 300
    assert data.skipped_lines == 0 and data.ignored_lines == 0
    assert data.stats["lines_ODOM"] == 300 and data.stats["lines_PARAM"] == 4
    spec = data.spec
    assert spec.n_beams == 180
    # CARMEN's FLASER geometry: first beam at -90 deg, 1 deg apart, the last at +89 deg
    np.testing.assert_allclose(np.rad2deg(spec.angles_rad[[0, 1, 90, 179]]), [-90.0, -89.0, 0.0, 89.0], atol=1e-9)
    assert spec.max_range_m == 50.0 and spec.laser_offset == (0.0, 0.0, 0.0)
    first, last = data.readings[0], data.readings[-1]
    assert first.t == 70.2899 and last.t == 117.829999
    np.testing.assert_array_equal(first.odom_pose, [-0.000602, 0.012727, -1.570796])
    np.testing.assert_array_equal(last.odom_pose, [-0.057797, 0.944001, 0.803643])
    assert last.ranges_m.dtype == np.float32
    np.testing.assert_allclose(last.ranges_m[:2], [3.66, 3.76], atol=1e-6)
    assert np.all(np.diff(data.timestamps) > 0)
    # aces reports "no return" as 50.0: exactly those readings are no-returns
    ranges = data.ranges
    valid = spec.valid_mask(ranges)
    assert int((ranges == 50.0).sum()) == 760
    np.testing.assert_array_equal(valid, ranges < 50.0)
    assert spec.valid_mask(np.array([47.37, 49.99, 50.0, 81.91, 0.0, np.nan])).tolist() == [
        True, True, False, False, False, False,
    ]
    t_odom, odom = data.odometry
    assert t_odom.size == 300 and t_odom[0] == 70.179699
    np.testing.assert_array_equal(odom[-1], [-0.057797, 0.944001, 0.803643])


@needs_datasets
def test_whole_fr079() -> None:
    data = read_log(DATASETS / "fr079" / "fr079.clf")
    assert len(data.readings) == 4934 and data.skipped_lines == 0
    # reversing logged as forward motion (module docstring of cslam/io/carmen.py)
    assert data.stats["odom_reversed_steps_repaired"] == 472
    spec = data.spec
    assert spec.n_beams == 360
    np.testing.assert_allclose(np.rad2deg(spec.angles_rad[[0, 1, 359]]), [-90.0, -89.5, 89.5], atol=1e-9)
    assert spec.laser_offset == (-0.04, 0.0, 0.0)  # PARAM robot_frontlaser_offset, and the pose pairs agree
    ranges = data.ranges
    assert np.all(~spec.valid_mask(ranges[ranges == np.float32(81.91)]))
    assert int((~spec.valid_mask(ranges)).sum()) == int((ranges >= np.float32(81.91)).sum())
    _check_relations_match(data, DATASETS / "fr079" / "fr079.relations", 1685)


@needs_datasets
def test_whole_aces() -> None:
    data = read_log(DATASETS / "aces" / "aces.clf")
    assert len(data.readings) == 7374 and data.skipped_lines == 0
    assert data.stats["duplicate_odom_lines"] == 1  # one ODOM line is sent twice, identical
    assert data.stats["odom_reversed_steps_repaired"] == 0  # aces never reverses
    assert data.spec.n_beams == 180 and data.spec.max_range_m == 50.0
    _check_relations_match(data, DATASETS / "aces" / "aces.relations", 1279)


def _check_relations_match(data, rel_path: Path, count: int) -> None:
    from cslam.relations import load_relations

    rel = load_relations(rel_path)
    assert len(rel) == count
    t = data.timestamps
    # every relation timestamp is a FLASER ipc timestamp, exactly
    assert np.isin(rel.t1, t).all() and np.isin(rel.t2, t).all()


def _write(tmp_path: Path, lines: list[str], name: str = "bad.clf") -> Path:
    path = tmp_path / name
    path.write_text("".join(lines))
    return path


def _assert_bad(path: Path, lineno: int, what: str, *, kept: int = 299) -> None:
    with pytest.raises(InputError, match=rf"bad\.clf:{lineno}: .*{what}"):
        read_log(path)
    data = read_log(path, skip_bad=True)
    assert data.skipped_lines == 1 and len(data.readings) == kept
    assert data.skip_reasons[0].startswith(f"{path}:{lineno}: ")


def test_truncated_line(tmp_path: Path) -> None:
    lines = slice_lines()
    last = flaser_linenos(lines)[-1]
    lines[last - 1] = lines[last - 1][:400]  # cut inside the ranges, no newline: as a killed logger leaves it
    _assert_bad(_write(tmp_path, lines), last, "expects 191 fields")


def test_wrong_field_count(tmp_path: Path) -> None:
    lines = slice_lines()
    k = flaser_linenos(lines)[10]
    tok = lines[k - 1].split()
    del tok[5]  # one range fewer than the count says
    lines[k - 1] = " ".join(tok) + "\n"
    _assert_bad(_write(tmp_path, lines), k, "FLASER with 180 ranges expects 191 fields, got 190")


def test_non_numeric_field(tmp_path: Path) -> None:
    lines = slice_lines()
    k = flaser_linenos(lines)[20]
    tok = lines[k - 1].split()
    tok[40] = "1.2x"
    lines[k - 1] = " ".join(tok) + "\n"
    _assert_bad(_write(tmp_path, lines), k, r"field 40 \('1\.2x'\) is not a number")


def test_non_integer_beam_count(tmp_path: Path) -> None:
    lines = slice_lines()
    k = flaser_linenos(lines)[3]
    lines[k - 1] = lines[k - 1].replace("FLASER 180", "FLASER 18O", 1)
    _assert_bad(_write(tmp_path, lines), k, "num_readings")


def test_non_monotonic_timestamp(tmp_path: Path) -> None:
    lines = slice_lines()
    nos = flaser_linenos(lines)
    a, b = nos[50], nos[51]
    lines[a - 1], lines[b - 1] = lines[b - 1], lines[a - 1]  # two readings out of order
    _assert_bad(_write(tmp_path, lines), b, r"timestamp 77.629599 does not increase \(previous 77.791200\)")


def test_bad_odom_line(tmp_path: Path) -> None:
    lines = slice_lines()
    k = next(i + 1 for i, line in enumerate(lines) if line.startswith("ODOM"))
    lines[k - 1] = "ODOM 1.0 2.0\n"
    _assert_bad(_write(tmp_path, lines), k, "ODOM expects 10 fields, got 3", kept=300)


def test_first_error_in_file_order_is_reported(tmp_path: Path) -> None:
    lines = slice_lines()
    nos = flaser_linenos(lines)
    lines[nos[200] - 1] = "FLASER 3 1 2\n"
    lines[nos[100] - 1] = "FLASER 180 x\n"
    path = _write(tmp_path, lines)
    with pytest.raises(InputError, match=rf"bad\.clf:{nos[100]}:"):
        read_log(path)
    assert read_log(path, skip_bad=True).skipped_lines == 2


def test_empty_and_laserless_files(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"empty\.clf: empty file"):
        read_log(_write(tmp_path, [], "empty.clf"))
    with pytest.raises(InputError, match=r"blank\.clf: empty file"):
        read_log(_write(tmp_path, ["\n", "   \n"], "blank.clf"))
    odom_only = [line for line in slice_lines() if not line.startswith("FLASER")]
    with pytest.raises(InputError, match=r"odom\.clf: no laser lines"):
        read_log(_write(tmp_path, odom_only, "odom.clf"))
    with pytest.raises(InputError, match=r"missing\.clf: no such file"):
        read_log(tmp_path / "missing.clf")


def test_unknown_messages_are_ignored_and_counted(tmp_path: Path) -> None:
    lines = slice_lines()
    lines.insert(20, "TRUEPOS 1 2 3 1 2 3 70.3 nohost 0\n")
    lines.insert(30, "SONAR whatever here\n")
    data = read_log(_write(tmp_path, lines, "extra.clf"))
    assert data.ignored_lines == 2 and data.skipped_lines == 0 and len(data.readings) == 300
    assert data.stats["lines_TRUEPOS"] == 1


def _flaser(tag: str, ranges: list[float], laser: tuple, robot: tuple, t: float) -> str:
    nums = " ".join(f"{v:.6f}" for v in [*ranges, *laser, *robot])
    return f"{tag} {len(ranges)} {nums} {t:.6f} host {t - 100:.6f}\n"


def test_flaser_361_beams_with_param_resolution_and_offset(tmp_path: Path) -> None:
    lines = ["PARAM laser_front_laser_resolution 0.5 1.0 host 0\n", "PARAM robot_front_laser_max 30.0 1.0 host 0\n"]
    rng = np.random.default_rng(3)
    for k in range(4):
        robot = (1.0 + k, 2.0, 0.3 * k)
        # laser 0.25 m ahead of the base, along its heading
        laser = (robot[0] + 0.25 * np.cos(robot[2]), robot[1] + 0.25 * np.sin(robot[2]), robot[2])
        ranges = list(rng.uniform(0.5, 20.0, 361))
        ranges[7] = 81.91
        lines.append(_flaser("FLASER", ranges, laser, robot, 10.0 + k))
    data = read_log(_write(tmp_path, lines, "f361.clf"))
    np.testing.assert_allclose(np.rad2deg(data.spec.angles_rad[[0, 180, 360]]), [-90.0, 0.0, 90.0], atol=1e-9)
    assert data.spec.max_range_m == 30.0  # the PARAM maximum, below the 81.91 no-return
    np.testing.assert_allclose(data.spec.laser_offset, (0.25, 0.0, 0.0), atol=2e-6)
    np.testing.assert_allclose(data.readings[2].odom_pose, (3.0, 2.0, 0.6), atol=1e-9)
    assert not data.spec.valid_mask(data.readings[0].ranges_m)[7]


def test_rlaser_only_log(tmp_path: Path) -> None:
    lines = []
    for k in range(3):
        robot = (0.5 * k, 0.0, 0.1)
        laser = (robot[0] - 0.2 * np.cos(0.1), -0.2 * np.sin(0.1), 0.1 + np.pi)  # rear-facing, 0.2 m behind
        lines.append(_flaser("RLASER", [1.0] * 180 + [], laser, robot, 5.0 + k))
    data = read_log(_write(tmp_path, lines, "rear.clf"))
    assert len(data.readings) == 3
    x, y, yaw = data.spec.laser_offset
    assert x == pytest.approx(-0.2, abs=2e-6) and y == pytest.approx(0.0, abs=2e-6)
    assert abs(abs(yaw) - np.pi) < 1e-5


def _robotlaser(n: int, ranges: list[float], laser: tuple, robot: tuple, t: float) -> str:
    cfg = "0 -1.000000 2.000000 0.500000 8.000000 0.010000 0"
    rem = "2 0.5 0.5"
    poses = " ".join(f"{v:.6f}" for v in [*laser, *robot])
    return f"ROBOTLASER1 {cfg} {n} {' '.join(f'{r:.3f}' for r in ranges)} {rem} {poses} 0.1 0.0 0.5 0.3 1.0 {t:.6f} host {t:.6f}\n"


def test_robotlaser1(tmp_path: Path) -> None:
    lines = []
    for k in range(3):
        robot = (float(k), 1.0, -0.5)
        c, s = np.cos(-0.5), np.sin(-0.5)
        laser = (robot[0] + 0.1 * c - 0.05 * s, robot[1] + 0.1 * s + 0.05 * c, -0.5 + 0.2)
        lines.append(_robotlaser(5, [1.0, 2.0, 8.0, 3.0, 0.0], laser, robot, 100.0 + k))
    lines.insert(1, _flaser("FLASER", [1.0] * 180, (0, 0, 0), (0, 0, 0), 100.5))  # ROBOTLASER1 wins
    data = read_carmen(_write(tmp_path, lines, "robot.clf"))
    assert len(data.readings) == 3 and data.ignored_lines == 1
    np.testing.assert_allclose(data.spec.angles_rad, [-1.0, -0.5, 0.0, 0.5, 1.0], atol=1e-12)
    assert data.spec.max_range_m == 8.0
    np.testing.assert_allclose(data.spec.laser_offset, (0.1, 0.05, 0.2), atol=2e-6)
    np.testing.assert_array_equal(data.spec.valid_mask(data.readings[0].ranges_m), [True, True, False, True, False])
    np.testing.assert_allclose(data.readings[1].odom_pose, (1.0, 1.0, -0.5))
    bad = lines[:]
    bad[2] = bad[2].replace(" 2 0.5 0.5 ", " 3 0.5 0.5 ")  # remission count no longer matches
    with pytest.raises(InputError, match=r"robot2\.clf:3: ROBOTLASER1 with 5 ranges and 3 remissions"):
        read_carmen(_write(tmp_path, bad, "robot2.clf"))


# Reversing segment: tv of ODOM lines 0..15 and the robot's true distance along
# its (constant) heading; lines 7..10 reverse, 6 and 11 stand still.
_TV = [0.5] * 6 + [0.0] + [-0.5] * 4 + [0.0, 0.0] + [0.5] * 3
_S_TRUE = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.5, 0.4, 0.3, 0.2, 0.1, 0.0, 0.0, 0.1, 0.2, 0.3]
_HEADING = 0.5


def _s_logged_forward() -> list[float]:
    """What fr079's recorder wrote: every step's length counted forward."""
    return list(np.concatenate([[0.0], np.cumsum(np.abs(np.diff(_S_TRUE)))]))


def _reversing_log(tmp_path: Path, s_odom: list[float], name: str) -> Path:
    """ODOM lines at t = 0.2 k with the given distances; a FLASER line between
    each pair of them, its odometry midway (the robot moves at constant speed)."""
    c, s = np.cos(_HEADING), np.sin(_HEADING)
    x0, y0 = 2.0, -1.0

    def pose(d: float) -> tuple:
        return (x0 + d * c, y0 + d * s, _HEADING)

    lines = []
    for k, (d, tv) in enumerate(zip(s_odom, _TV)):
        x, y, th = pose(d)
        lines.append(f"ODOM {x:.6f} {y:.6f} {th:.6f} {tv:.6f} 0.000000 0.000000 {0.2 * k:.6f} host {0.2 * k:.6f}\n")
        if k + 1 < len(s_odom):
            mid = pose(0.5 * (d + s_odom[k + 1]))
            lines.append(_flaser("FLASER", [1.0, 2.0, 3.0], mid, mid, 0.2 * k + 0.1))
    return _write(tmp_path, lines, name)


def _distance(poses: np.ndarray) -> np.ndarray:
    """Signed distance along the heading from the start (2, -1)."""
    return (poses[:, 0] - 2.0) * np.cos(_HEADING) + (poses[:, 1] + 1.0) * np.sin(_HEADING)


def test_reversing_logged_forward_is_repaired(tmp_path: Path) -> None:
    path = _reversing_log(tmp_path, _s_logged_forward(), "fwd.clf")
    data = read_log(path)
    # five steps move forward while tv says reversing: 6->7 (0, -0.5) .. 10->11 (-0.5, 0)
    assert data.stats["odom_reversed_steps_repaired"] == 5
    _, odom = data.odometry
    np.testing.assert_allclose(_distance(odom), _S_TRUE, atol=2e-6)
    true_mid = 0.5 * (np.array(_S_TRUE[:-1]) + np.array(_S_TRUE[1:]))
    np.testing.assert_allclose(_distance(data.odom_poses), true_mid, atol=2e-6)
    # the poses stay on the heading's line and the rotation is untouched
    d_lat = -(data.odom_poses[:, 0] - 2.0) * np.sin(_HEADING) + (data.odom_poses[:, 1] + 1.0) * np.cos(_HEADING)
    np.testing.assert_allclose(d_lat, 0.0, atol=2e-6)
    np.testing.assert_array_equal(data.odom_poses[:, 2], _HEADING)
    # the readings before the first repaired step keep their logged values exactly
    raw = read_carmen(path, repair_reversed_odometry=False)
    np.testing.assert_array_equal(data.odom_poses[:6], raw.odom_poses[:6])
    # the last reading is 0.25 m from the start, not the 1.25 m the log says
    assert abs(_distance(raw.odom_poses)[-1] - 1.25) < 2e-6 and abs(_distance(data.odom_poses)[-1] - 0.25) < 2e-6


def test_repair_can_be_turned_off(tmp_path: Path) -> None:
    path = _reversing_log(tmp_path, _s_logged_forward(), "fwd.clf")
    for data in (read_carmen(path, repair_reversed_odometry=False), read_log(path, repair_reversed_odometry=False)):
        assert data.stats["odom_reversed_steps_repaired"] == 0
        np.testing.assert_allclose(_distance(data.odometry[1]), _s_logged_forward(), atol=2e-6)
        s_mid = np.array(_s_logged_forward())
        np.testing.assert_allclose(_distance(data.odom_poses), 0.5 * (s_mid[:-1] + s_mid[1:]), atol=2e-6)


def test_correctly_logged_reversing_is_untouched(tmp_path: Path) -> None:
    path = _reversing_log(tmp_path, _S_TRUE, "back.clf")
    data = read_log(path)
    raw = read_carmen(path, repair_reversed_odometry=False)
    assert data.stats["odom_reversed_steps_repaired"] == 0
    np.testing.assert_array_equal(data.odom_poses, raw.odom_poses)
    np.testing.assert_array_equal(data.odometry[1], raw.odometry[1])
    np.testing.assert_allclose(_distance(data.odometry[1]), _S_TRUE, atol=2e-6)


def test_aces_slice_odometry_not_repaired() -> None:
    data = read_log(SLICE)
    raw = read_log(SLICE, repair_reversed_odometry=False)
    assert data.stats["odom_reversed_steps_repaired"] == 0
    np.testing.assert_array_equal(data.odom_poses, raw.odom_poses)
    np.testing.assert_array_equal(data.odometry[1], raw.odometry[1])


def test_slam_log_flag_turns_repair_off() -> None:
    import argparse

    from cslam.commands import slam_log

    parser = argparse.ArgumentParser()
    slam_log.add_arguments(parser)
    assert parser.parse_args(["x.clf", "--no-odom-repair"]).no_odom_repair is True
    assert parser.parse_args(["x.clf"]).no_odom_repair is False
