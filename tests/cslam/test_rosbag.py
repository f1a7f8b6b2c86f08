"""ROS bag reading: bags written here with rosbags' own writers read back exactly."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin, Writer as Writer2
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from cslam.errors import InputError
from cslam.io.logs import read_log

N_BEAMS = 8
ANGLE_MIN = -1.5
ANGLE_INC = 0.4
RANGE_MIN = 0.12
RANGE_MAX = 3.5
SCAN_T = [10.0, 10.2, 10.4, 10.6, 10.8, 12.5]  # the last one lies past the odometry
ODOM_T = [9.9 + 0.1 * j for j in range(13)]  # 9.9 .. 11.1
# laser at (-0.032, 0.01, 0.172) with yaw 0.1 on base_link, base_link 0.01 above base_footprint
LASER_XYZ_YAW = (-0.032, 0.01, 0.172, 0.1)


def odom_truth(t: np.ndarray) -> np.ndarray:
    """Linear in time, so linear interpolation is exact; yaw crosses +pi."""
    t = np.asarray(t, dtype=np.float64)
    yaw = 3.0 + 0.5 * (t - 9.9)
    return np.column_stack([0.5 * (t - 9.9), -0.2 * (t - 9.9), (yaw + np.pi) % (2 * np.pi) - np.pi])


def scan_ranges(k: int) -> np.ndarray:
    # 0.0, NaN, inf, below range_min, above range_max, == range_max, two real returns
    return np.array([0.0, np.nan, np.inf, 0.05, 4.0, RANGE_MAX, 1.0 + 0.1 * k, 2.5], dtype=np.float32)


EXPECTED_VALID = np.array([False, False, False, False, False, False, True, True])


def _time(ts, t: float):
    sec = int(np.floor(t))
    return ts.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((t - sec) * 1e9)))


def _header(ts, t: float, frame: str, ros1: bool):
    Header = ts.types["std_msgs/msg/Header"]
    if ros1:
        return Header(seq=0, stamp=_time(ts, t), frame_id=frame)
    return Header(stamp=_time(ts, t), frame_id=frame)


def _quat(ts, yaw: float):
    return ts.types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=np.sin(yaw / 2), w=np.cos(yaw / 2))


def _vec(ts, x: float, y: float, z: float):
    return ts.types["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)


def make_messages(ts, ros1: bool, odd_scan: bool = False) -> list[tuple[str, str, float, object]]:
    """(topic, msgtype, bag time, message), bag times 50 ms after the header stamps."""
    T = ts.types
    out = []
    tf = T["tf2_msgs/msg/TFMessage"](
        transforms=[
            T["geometry_msgs/msg/TransformStamped"](
                header=_header(ts, 9.0, "base_footprint", ros1),
                child_frame_id="base_link",
                transform=T["geometry_msgs/msg/Transform"](translation=_vec(ts, 0.0, 0.0, 0.01), rotation=_quat(ts, 0.0)),
            ),
            T["geometry_msgs/msg/TransformStamped"](
                header=_header(ts, 9.0, "base_link", ros1),
                child_frame_id="base_scan",
                transform=T["geometry_msgs/msg/Transform"](
                    translation=_vec(ts, *LASER_XYZ_YAW[:3]), rotation=_quat(ts, LASER_XYZ_YAW[3])
                ),
            ),
        ]
    )
    out.append(("/tf_static", "tf2_msgs/msg/TFMessage", 9.0, tf))
    poses = odom_truth(ODOM_T)
    for t, (x, y, yaw) in zip(ODOM_T, poses):
        pose = T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=_quat(ts, yaw)),
            covariance=np.zeros(36),
        )
        twist = T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](linear=_vec(ts, 0.0, 0.0, 0.0), angular=_vec(ts, 0.0, 0.0, 0.0)),
            covariance=np.zeros(36),
        )
        msg = T["nav_msgs/msg/Odometry"](
            header=_header(ts, t, "odom", ros1), child_frame_id="base_footprint", pose=pose, twist=twist
        )
        out.append(("/odom", "nav_msgs/msg/Odometry", t + 0.05, msg))
    for k, t in enumerate(SCAN_T):
        msg = T["sensor_msgs/msg/LaserScan"](
            header=_header(ts, t, "base_scan", ros1),
            angle_min=ANGLE_MIN,
            angle_max=ANGLE_MIN + ANGLE_INC * (N_BEAMS - 1),
            angle_increment=ANGLE_INC,
            time_increment=0.0,
            scan_time=0.2,
            range_min=RANGE_MIN,
            range_max=RANGE_MAX,
            ranges=scan_ranges(k),
            intensities=np.zeros(N_BEAMS, dtype=np.float32),
        )
        out.append(("/scan", "sensor_msgs/msg/LaserScan", t + 0.05, msg))
    if odd_scan:  # one scan from another laser: 4 beams
        msg = T["sensor_msgs/msg/LaserScan"](
            header=_header(ts, 10.9, "base_scan", ros1), angle_min=0.0, angle_max=3.0, angle_increment=1.0,
            time_increment=0.0, scan_time=0.2, range_min=RANGE_MIN, range_max=RANGE_MAX,
            ranges=np.ones(4, dtype=np.float32), intensities=np.zeros(4, dtype=np.float32),
        )
        out.append(("/scan", "sensor_msgs/msg/LaserScan", 10.95, msg))
    out.sort(key=lambda m: m[2])
    return out


def write_ros1(path: Path, odd_scan: bool = False) -> Path:
    ts = get_typestore(Stores.ROS1_NOETIC)
    # the Noetic store lacks tf2_msgs; its definition is one line
    ts.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage"))
    with Writer1(path) as writer:
        conns = {}
        for topic, msgtype, t, msg in make_messages(ts, ros1=True, odd_scan=odd_scan):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[topic], int(round(t * 1e9)), ts.serialize_ros1(msg, msgtype))
    return path


def write_ros2(path: Path, plugin: StoragePlugin) -> Path:
    ts = get_typestore(Stores.ROS2_HUMBLE)
    with Writer2(path, version=9, storage_plugin=plugin) as writer:
        conns = {}
        for topic, msgtype, t, msg in make_messages(ts, ros1=False):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            writer.write(conns[topic], int(round(t * 1e9)), ts.serialize_cdr(msg, msgtype))
    return path


def strip_definitions(bag_dir: Path) -> None:
    """Make a sqlite3 bag look like an older ROS 2 bag: no message definitions stored."""
    (db,) = bag_dir.glob("*.db3")
    con = sqlite3.connect(db)
    con.execute("DELETE FROM message_definitions")
    con.commit()
    con.close()


def check_log(data) -> None:
    # the scan at 12.5 s lies past the last odometry (11.1 s): dropped and counted
    assert len(data.readings) == 5
    assert data.stats["scans"] == 6 and data.stats["scans_without_odom"] == 1
    t = data.timestamps
    np.testing.assert_allclose(t, SCAN_T[:5], atol=1e-9)  # header stamps, not bag times (+50 ms)
    for k, r in enumerate(data.readings):
        assert r.ranges_m.dtype == np.float32
        np.testing.assert_array_equal(r.ranges_m, scan_ranges(k))  # raw, NaN and inf included
        np.testing.assert_array_equal(data.spec.valid_mask(r.ranges_m), EXPECTED_VALID)
    np.testing.assert_allclose(data.odom_poses, odom_truth(SCAN_T[:5]), atol=1e-9)
    spec = data.spec
    assert spec.n_beams == N_BEAMS
    np.testing.assert_allclose(spec.angles_rad, ANGLE_MIN + ANGLE_INC * np.arange(N_BEAMS), atol=1e-6)
    assert spec.min_range_m == pytest.approx(RANGE_MIN, abs=1e-6)
    assert spec.max_range_m == pytest.approx(RANGE_MAX, abs=1e-6)
    np.testing.assert_allclose(spec.laser_offset, (LASER_XYZ_YAW[0], LASER_XYZ_YAW[1], LASER_XYZ_YAW[3]), atol=1e-9)
    assert data.stats["laser_offset_from_tf"] == 1
    assert data.odometry is not None and data.odometry[0].size == len(ODOM_T)


def test_ros1_bag_reads_back_exactly(tmp_path: Path) -> None:
    check_log(read_log(write_ros1(tmp_path / "run.bag")))


@pytest.mark.parametrize("plugin", [StoragePlugin.SQLITE3, StoragePlugin.MCAP], ids=["sqlite3", "mcap"])
def test_ros2_bag_reads_back_exactly(tmp_path: Path, plugin: StoragePlugin) -> None:
    bag = write_ros2(tmp_path / "run", plugin)
    check_log(read_log(bag))
    # the bare storage file reads the same as the bag directory
    (storage,) = [p for p in bag.iterdir() if p.suffix in (".db3", ".mcap")]
    check_log(read_log(storage))


def test_ros2_bag_without_message_definitions_uses_distro_types(tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader, AnyReaderError

    bag = write_ros2(tmp_path / "old", StoragePlugin.SQLITE3)
    strip_definitions(bag)
    with pytest.raises(AnyReaderError):  # the bag really carries no definitions now
        with AnyReader([bag]):
            pass
    check_log(read_log(bag))


def test_bag_without_tf_static_has_zero_offset(tmp_path: Path) -> None:
    bag = write_ros1(tmp_path / "run.bag")
    data = read_log(bag, tf_topic="/no_tf")
    assert data.spec.laser_offset == (0.0, 0.0, 0.0)
    assert data.stats["laser_offset_from_tf"] == 0


def test_topics_are_configurable_and_missing_topic_is_named(tmp_path: Path) -> None:
    bag = write_ros1(tmp_path / "run.bag")
    with pytest.raises(InputError, match=r"no topic '/base_scan'.*/scan \(sensor_msgs/msg/LaserScan\)"):
        read_log(bag, scan_topic="/base_scan")
    with pytest.raises(InputError, match=r"topic '/odom' is nav_msgs/msg/Odometry, expected sensor_msgs"):
        read_log(bag, scan_topic="/odom")


def test_truncated_empty_and_corrupt_bags_raise_input_error(tmp_path: Path) -> None:
    bag = write_ros1(tmp_path / "run.bag")
    raw = bag.read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(InputError, match=r"cut\.bag"):
        read_log(cut)
    empty = tmp_path / "empty.bag"
    empty.write_bytes(b"")
    with pytest.raises(InputError, match=r"empty\.bag: empty file"):
        read_log(empty)
    junk = tmp_path / "junk.db3"
    junk.write_bytes(b"SQLite format 3\x00" + b"\x07" * 500)
    with pytest.raises(InputError, match=r"junk\.db3: cannot read bag"):
        read_log(junk)
    ros2 = write_ros2(tmp_path / "r2", StoragePlugin.MCAP)
    (mcap,) = ros2.glob("*.mcap")
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(InputError, match=r"r2"):
        read_log(ros2)


def test_scan_with_other_geometry_raises_or_is_skipped(tmp_path: Path) -> None:
    bag = write_ros1(tmp_path / "odd.bag", odd_scan=True)
    with pytest.raises(InputError, match=r"odd\.bag: message \d+ on /scan .*scan geometry .*\(4, "):
        read_log(bag)
    data = read_log(bag, skip_bad=True)
    assert data.skipped_lines == 1 and "scan geometry" in data.skip_reasons[0]
    check_log(data)
