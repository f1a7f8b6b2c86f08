"""ROS bag reader (rosbags library): sensor_msgs/LaserScan + nav_msgs/Odometry.

Reads ROS 1 `.bag` files and ROS 2 bags (a directory with metadata.yaml, or a
bare `.db3` / `.mcap` file). Older ROS 2 bags carry no message definitions; the
types then come from a ROS 2 distro's typestore (Humble), which holds these
standard messages unchanged since Foxy.

- Time is each message's header stamp (the bag's receive time only where a
  stamp is zero, counted in `stats["stamps_from_bag_time"]`).
- Ranges stay as recorded (float32). The spec takes the scan's range_min and
  range_max, so 0.0, NaN, inf and readings outside them are no-returns by the
  `ScanSpec` rule; a reading equal to range_max is a no-return too (drivers
  report "nothing seen" as range_max).
- The odometry pose at each scan is interpolated linearly (yaw unwrapped)
  between the odometry messages around its stamp; scans outside the odometry's
  time span are dropped and counted (`stats["scans_without_odom"]`).
- The laser's mounting offset is the static transform chain from the base frame
  (the odometry's child_frame_id, else base_footprint, else base_link) to the
  scan's frame_id on the tf topic; without one it is zero
  (`stats["laser_offset_from_tf"] = 0`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cslam.errors import InputError
from cslam.io.logs import LaserReading, LogData, wrap_angle
from cslam.scan import ScanSpec

SCAN_TYPE = "sensor_msgs/msg/LaserScan"
ODOM_TYPE = "nav_msgs/msg/Odometry"
TF_TYPE = "tf2_msgs/msg/TFMessage"
_ODOM_TIME_TOL_S = 1e-6


def _stamp(msg: Any) -> float:
    return float(msg.header.stamp.sec) + 1e-9 * float(msg.header.stamp.nanosec)


def _yaw(q: Any) -> float:
    return float(np.arctan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z)))


def _quat_matrix(q: Any) -> np.ndarray:
    x, y, z, w = q.x, q.y, q.z, q.w
    n = np.sqrt(x * x + y * y + z * z + w * w)
    if n < 1e-12:
        raise ValueError("zero quaternion")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _frame(name: str) -> str:
    return name.lstrip("/")


def _laser_offset(
    transforms: dict[str, tuple[str, np.ndarray]], laser_frame: str, base_candidates: list[str], path: Path
) -> tuple[float, float, float] | None:
    """(x, y, yaw) of `laser_frame` in the first base candidate above it, or None."""
    chain = [laser_frame]
    while chain[-1] in transforms and len(chain) < 64:
        chain.append(transforms[chain[-1]][0])
    base = next((b for b in base_candidates if b in chain), None)
    if base is None:
        return None
    t_base_laser = np.eye(4)
    for child in chain[: chain.index(base)]:
        t_base_laser = transforms[child][1] @ t_base_laser
    rot = t_base_laser[:3, :3]
    if rot[2, 2] < 0.99:
        raise InputError(
            f"{path}: laser frame {laser_frame!r} is tilted or upside down in the static transforms "
            f"(z axis {rot[:, 2].round(3).tolist()} in {base!r}); only level lasers are supported"
        )
    return (float(t_base_laser[0, 3]), float(t_base_laser[1, 3]), float(np.arctan2(rot[1, 0], rot[0, 0])))


def _typestore_fallback(reader: Any, is_ros2: bool) -> None:
    """Give the reader the standard types the bag does not define itself."""
    from rosbags.typesys import Stores, get_typestore

    default = get_typestore(Stores.ROS2_HUMBLE if is_ros2 else Stores.ROS1_NOETIC)
    missing = {k: v for k, v in default.fielddefs.items() if k not in reader.typestore.types}
    if missing:
        reader.typestore.register(missing)


def read_bag(
    path: str | Path,
    *,
    scan_topic: str = "/scan",
    odom_topic: str = "/odom",
    tf_topic: str = "/tf_static",
    skip_bad: bool = False,
) -> LogData:
    """Read laser scans and odometry from a ROS 1 or ROS 2 bag.

    Args:
        path: `.bag`, ROS 2 bag directory, `.db3` or `.mcap`.
        scan_topic: sensor_msgs/LaserScan topic.
        odom_topic: nav_msgs/Odometry topic.
        tf_topic: tf2_msgs/TFMessage topic with the static transforms.
        skip_bad: drop undecodable messages and scans whose geometry differs
            from the first, counting them, instead of raising.

    Returns:
        LogData, one reading per scan inside the odometry's time span.

    Raises:
        InputError: unreadable/corrupt/empty bag, missing topic, bad messages.
    """
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    path = Path(path)
    is_ros2 = not (path.is_file() and path.suffix == ".bag")
    if path.is_file() and path.stat().st_size == 0:
        raise InputError(f"{path}: empty file")
    if path.is_file() and path.suffix != ".bag":
        with open(path, "rb") as f:
            if f.read(10).startswith(b"#ROSBAG"):
                raise InputError(f"{path}: a ROS 1 bag must be named *.bag to be read")
    default = get_typestore(Stores.ROS2_HUMBLE if is_ros2 else Stores.ROS1_NOETIC)

    scans: list[tuple[float, np.ndarray]] = []
    odom: list[tuple[float, float, float, float]] = []
    transforms: dict[str, tuple[str, np.ndarray]] = {}
    geometry: tuple | None = None
    laser_frame = ""
    odom_child = ""
    bad: list[str] = []
    from_bag_time = 0
    try:
        with AnyReader([path], default_typestore=default) as reader:
            _typestore_fallback(reader, is_ros2)
            topics = {c.topic: c.msgtype for c in reader.connections}
            if not topics:
                raise InputError(f"{path}: the bag has no topics (empty bag)")
            for topic, msgtype in ((scan_topic, SCAN_TYPE), (odom_topic, ODOM_TYPE)):
                if topic not in topics:
                    listing = ", ".join(f"{k} ({v})" for k, v in sorted(topics.items()))
                    raise InputError(f"{path}: no topic {topic!r} ({msgtype}); the bag has: {listing}")
                if topics[topic] != msgtype:
                    raise InputError(f"{path}: topic {topic!r} is {topics[topic]}, expected {msgtype}")
            conns = [c for c in reader.connections if c.topic in (scan_topic, odom_topic, tf_topic)]
            for k, (conn, bag_ns, raw) in enumerate(reader.messages(connections=conns)):
                where = f"{path}: message {k} on {conn.topic} (bag time {bag_ns} ns)"
                try:
                    msg = reader.deserialize(raw, conn.msgtype)
                except Exception as exc:  # corrupt payloads raise many kinds
                    if not skip_bad:
                        raise InputError(f"{where}: cannot decode: {exc}") from None
                    bad.append(f"{where}: cannot decode")
                    continue
                if conn.topic == tf_topic:
                    if conn.msgtype != TF_TYPE:
                        continue
                    for tr in msg.transforms:
                        mat = np.eye(4)
                        mat[:3, :3] = _quat_matrix(tr.transform.rotation)
                        v = tr.transform.translation
                        mat[:3, 3] = (v.x, v.y, v.z)
                        transforms[_frame(tr.child_frame_id)] = (_frame(tr.header.frame_id), mat)
                    continue
                t = _stamp(msg)
                if t == 0.0:
                    t = bag_ns * 1e-9
                    from_bag_time += 1
                if conn.topic == odom_topic:
                    p = msg.pose.pose
                    odom.append((t, float(p.position.x), float(p.position.y), _yaw(p.orientation)))
                    odom_child = odom_child or _frame(msg.child_frame_id)
                    continue
                ranges = np.asarray(msg.ranges, dtype=np.float32)
                geo = (ranges.size, msg.angle_min, msg.angle_increment, msg.range_min, msg.range_max)
                if geometry is None:
                    geometry, laser_frame = geo, _frame(msg.header.frame_id)
                elif geo != geometry:
                    what = f"{where}: scan geometry (n, angle_min, increment, range_min, range_max) {geo} differs from the first scan's {geometry}"
                    if not skip_bad:
                        raise InputError(what)
                    bad.append(what)
                    continue
                scans.append((t, ranges))
    except InputError:
        raise
    except Exception as exc:  # truncated / corrupt bags surface as many error types
        raise InputError(f"{path}: cannot read bag: {type(exc).__name__}: {exc}") from None

    if not scans:
        raise InputError(f"{path}: no LaserScan messages on {scan_topic!r}")
    if not odom:
        raise InputError(f"{path}: no Odometry messages on {odom_topic!r}")
    n, angle_min, angle_inc, range_min, range_max = geometry  # type: ignore[misc]
    if not (n > 0 and np.isfinite(angle_min) and np.isfinite(angle_inc) and 0.0 <= range_min < range_max):
        raise InputError(f"{path}: {scan_topic}: bad scan geometry n={n}, range_min={range_min}, range_max={range_max}")

    odom_arr = np.array(sorted(odom))
    keep = np.concatenate([[True], np.diff(odom_arr[:, 0]) > 0])  # equal stamps: first wins
    odom_arr = odom_arr[keep]
    yaw_unwrapped = np.unwrap(odom_arr[:, 3])

    scans.sort(key=lambda s: s[0])
    t_scan = np.array([s[0] for s in scans])
    unique = np.concatenate([[True], np.diff(t_scan) > 0])
    inside = (t_scan >= odom_arr[0, 0] - _ODOM_TIME_TOL_S) & (t_scan <= odom_arr[-1, 0] + _ODOM_TIME_TOL_S)
    use = unique & inside
    if not use.any():
        raise InputError(
            f"{path}: no scan stamp ({t_scan[0]:.3f}..{t_scan[-1]:.3f} s) falls within the odometry's "
            f"({odom_arr[0, 0]:.3f}..{odom_arr[-1, 0]:.3f} s)"
        )
    tq = t_scan[use]
    poses = np.column_stack(
        [
            np.interp(tq, odom_arr[:, 0], odom_arr[:, 1]),
            np.interp(tq, odom_arr[:, 0], odom_arr[:, 2]),
            wrap_angle(np.interp(tq, odom_arr[:, 0], yaw_unwrapped)),
        ]
    )

    candidates = [c for c in (odom_child, "base_footprint", "base_link") if c]
    offset = _laser_offset(transforms, laser_frame, candidates, path) if laser_frame else None
    spec = ScanSpec.uniform(
        int(n), float(angle_min), float(angle_inc), float(range_min), float(range_max), offset or (0.0, 0.0, 0.0)
    )
    idx = np.flatnonzero(use)
    readings = [LaserReading(float(tq[j]), scans[i][1], poses[j]) for j, i in enumerate(idx)]
    odom_poses = odom_arr[:, 1:4].copy()
    odom_poses[:, 2] = wrap_angle(odom_poses[:, 2])
    stats = {
        "scans": len(scans),
        "odom_messages": int(odom_arr.shape[0]),
        "readings": len(readings),
        "scans_without_odom": int((~inside).sum()),
        "duplicate_scan_stamps": int((~unique).sum()),
        "stamps_from_bag_time": from_bag_time,
        "laser_offset_from_tf": int(offset is not None),
    }
    return LogData(
        readings=readings,
        spec=spec,
        skipped_lines=len(bad),
        source=path,
        odometry=(odom_arr[:, 0].copy(), odom_poses),
        ignored_lines=0,
        skip_reasons=bad[:100],
        params={"laser_frame": laser_frame},
        stats=stats,
    )
