"""Recorded laser logs as plain data: one `LogData` whatever the file format.

`read_log` picks the reader from the file itself (CARMEN text log, ROS 1 bag,
ROS 2 bag as a directory, `.db3` or `.mcap`), so `cslam slam-log` takes any of
them. Readings keep the file's raw ranges; `LogData.spec` says which of them are
returns (see `cslam/scan.py`: the SICK's 81.91 / 50.0 no-return values sit at
or above `spec.max_range_m`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cslam.errors import InputError
from cslam.scan import ScanSpec

_CARMEN_SUFFIXES = {".clf", ".log", ".txt", ".gfs", ".carmen"}
_ROS2_SUFFIXES = {".db3", ".mcap"}


@dataclass(frozen=True)
class LaserReading:
    """One laser scan with the robot's odometry pose at its timestamp.

    Attributes:
        t: timestamp in seconds (CARMEN ipc_timestamp; ROS header stamp).
        ranges_m: float32 ranges in beam order, raw as recorded.
        odom_pose: (3,) float64 x, y, yaw of the robot base in the odometry frame.
    """

    t: float
    ranges_m: np.ndarray
    odom_pose: np.ndarray


@dataclass
class LogData:
    """Everything a log gives the filter.

    Attributes:
        readings: laser readings in time order.
        spec: beam geometry, range limits and laser offset for every reading.
        skipped_lines: malformed lines / messages dropped under `skip_bad`.
        source: the file or bag read.
        odometry: (t (K,), poses (K,3)) of the stand-alone odometry messages, if any.
        ignored_lines: lines of message types the reader does not use.
        skip_reasons: `file:line: what` for each skipped line (first 100).
        params: CARMEN PARAM name -> value (empty for bags).
        stats: further counts (per message type, scans without odometry, ...).
    """

    readings: list[LaserReading]
    spec: ScanSpec
    skipped_lines: int
    source: Path
    odometry: tuple[np.ndarray, np.ndarray] | None = None
    ignored_lines: int = 0
    skip_reasons: list[str] = field(default_factory=list)
    params: dict[str, str] = field(default_factory=dict)
    stats: dict[str, int] = field(default_factory=dict)

    @property
    def timestamps(self) -> np.ndarray:
        """(N,) float64 reading timestamps."""
        return np.array([r.t for r in self.readings], dtype=np.float64)

    @property
    def odom_poses(self) -> np.ndarray:
        """(N,3) float64 odometry pose at each reading."""
        return np.array([r.odom_pose for r in self.readings], dtype=np.float64).reshape(-1, 3)

    @property
    def ranges(self) -> np.ndarray:
        """(N, n_beams) float32 ranges of all readings."""
        return np.array([r.ranges_m for r in self.readings], dtype=np.float32).reshape(-1, self.spec.n_beams)


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap angles to [-pi, pi); angles already inside keep their exact value."""
    a = np.asarray(a, dtype=np.float64)
    inside = (a >= -np.pi) & (a < np.pi)
    wrapped = (a + np.pi) % (2.0 * np.pi) - np.pi
    # the modulo can round up to exactly 2*pi (e.g. a just below -pi), giving +pi
    wrapped = np.where(wrapped >= np.pi, wrapped - 2.0 * np.pi, wrapped)
    return np.where(inside, a, wrapped)


def detect_format(path: Path) -> str:
    """Say which reader a path needs: "carmen", "ros1" or "ros2".

    Raises:
        InputError: the path is missing or is none of the known formats.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file or directory")
    if path.is_dir():
        if (path / "metadata.yaml").exists():
            return "ros2"
        raise InputError(f"{path}: a directory without metadata.yaml is not a ROS 2 bag")
    with open(path, "rb") as f:
        head = f.read(16)
    if head.startswith(b"#ROSBAG V2"):
        return "ros1"
    if head.startswith(b"\x89MCAP") or head.startswith(b"SQLite format 3"):
        return "ros2"
    suffix = path.suffix.lower()
    if suffix == ".bag":
        return "ros1"
    if suffix in _ROS2_SUFFIXES:
        return "ros2"
    return "carmen"


def read_log(
    path: str | Path,
    *,
    skip_bad: bool = False,
    scan_topic: str = "/scan",
    odom_topic: str = "/odom",
    tf_topic: str = "/tf_static",
    max_range_m: float | None = None,
    repair_reversed_odometry: bool = True,
) -> LogData:
    """Read a CARMEN log or a ROS 1 / ROS 2 bag.

    Args:
        path: `.clf`/`.log` CARMEN file, `.bag`, ROS 2 bag directory, `.db3` or `.mcap`.
        skip_bad: drop malformed lines (CARMEN) / undecodable messages (bags)
            and count them instead of raising.
        scan_topic, odom_topic, tf_topic: bag topics (ignored for CARMEN).
        max_range_m: override the no-return threshold (CARMEN only; default:
            taken from the log).
        repair_reversed_odometry: CARMEN only: flip odometry steps logged
            forward while the logged tv says the robot reversed (see
            `cslam/io/carmen.py`); False keeps the log's odometry.

    Returns:
        The log's readings, spec and counts.

    Raises:
        InputError: unreadable, empty or malformed input, naming file and line.
    """
    path = Path(path)
    kind = detect_format(path)
    if kind == "carmen":
        from cslam.io.carmen import read_carmen

        return read_carmen(
            path, skip_bad=skip_bad, max_range_m=max_range_m, repair_reversed_odometry=repair_reversed_odometry
        )
    from cslam.io.rosbag import read_bag

    return read_bag(path, scan_topic=scan_topic, odom_topic=odom_topic, tf_topic=tf_topic, skip_bad=skip_bad)


def bench_read_log(path: str | Path, repeats: int = 3) -> dict[str, float | int]:
    """Parse-time figures for `cslam bench`: best of `repeats` whole reads.

    Returns:
        dict with read_s (best wall time), readings, ms_per_reading, and
        split_s / read_over_split: the time of only splitting the file into
        tokens, measured in the same run, and how many times that the full
        read takes (a machine-independent ratio).
    """
    import time

    path = Path(path)
    best = np.inf
    data = None
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        data = read_log(path)
        best = min(best, time.perf_counter() - t0)
    split_best = np.inf
    if detect_format(path) == "carmen":
        for _ in range(max(1, repeats)):
            t0 = time.perf_counter()
            _ = [line.split() for line in path.read_text(errors="replace").splitlines()]
            split_best = min(split_best, time.perf_counter() - t0)
    n = len(data.readings) if data is not None else 0
    return {
        "read_s": float(best),
        "readings": n,
        "ms_per_reading": float(1e3 * best / max(n, 1)),
        "split_s": float(split_best) if np.isfinite(split_best) else float("nan"),
        "read_over_split": float(best / split_best) if np.isfinite(split_best) else float("nan"),
    }
