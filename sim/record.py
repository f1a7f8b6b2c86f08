"""Recording a simulated run, per robot, as a ROS 2 bag and as a CARMEN log.

Other SLAM systems (GMapping, slam_toolbox, Cartographer) can then run on
exactly the data our RBPF saw.

ROS 2 bag (written with `rosbags`, one bag folder per robot, `<agent>_bag/`):
- `/scan` `sensor_msgs/msg/LaserScan` as the LDS-01 driver (hls_lfcd_lds_driver)
  publishes it: frame `base_scan`, angle_min 0, angle_increment 1 deg,
  range_min 0.12, range_max 3.5, 0.0 for no return, time_increment = scan_time / n,
  scan_time 0.2 s, intensities filled; the stamp is the time of the first beam.
- `/odom` `nav_msgs/msg/Odometry` (frame `odom`, child `base_footprint`).
- `/tf` `odom -> base_footprint` with each odometry message.
- `/tf_static` `base_footprint -> base_scan` once at the start (offered
  transient-local, as robot_state_publisher does).
- `/ground_truth` `geometry_msgs/msg/PoseStamped` in frame `map`: the true pose.

CARMEN log (`<agent>.log`): header comments, `PARAM` lines with the range limits
(`robot_front_laser_max`, `robot_front_laser_min`, `laser_front_laser_resolution`,
`laser_front_laser_fov`), and per step `ODOM x y theta tv rv accel`, `TRUEPOS`
(true pose then odometry pose) and the scan. CARMEN's old `FLASER` line implies
180 beams from -90 deg; our 360 beams start at 0, so the scan goes into a
`ROBOTLASER1` line, which carries start angle, field of view, resolution and
max range explicitly:

    ROBOTLASER1 laser_type start_angle fov resolution max_range accuracy
        remission_mode num_readings r_1..r_n num_remissions m_1..m_n
        laser_x laser_y laser_theta robot_x robot_y robot_theta
        tv rv forward_safety_dist side_safety_dist turn_axis
        timestamp hostname logger_timestamp

Poses in CARMEN lines are odometry poses (what a robot logs); the laser pose
is the odometry pose composed with the laser offset. No-returns stay 0.0.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from sim.errors import SimInputError

SCAN_TOPIC = "/scan"
ODOM_TOPIC = "/odom"
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
TRUTH_TOPIC = "/ground_truth"
HOSTNAME = "cslam-sim"


@dataclass(frozen=True)
class ScanFormat:
    """The static facts of the recorded laser.

    Attributes:
        angle_min_rad: bearing of beam 0 in the laser frame.
        angle_increment_rad: step between beams.
        n_beams: beams per turn.
        range_min_m, range_max_m: range limits.
        scan_time_s: one turn.
        laser_offset: (x, y, z, yaw) of `base_scan` in `base_footprint`.
    """

    angle_min_rad: float
    angle_increment_rad: float
    n_beams: int
    range_min_m: float
    range_max_m: float
    scan_time_s: float
    laser_offset: tuple[float, float, float, float]

    @classmethod
    def lds01(cls, laser_offset: Sequence[float] = (0.0, 0.0, 0.18, 0.0)) -> "ScanFormat":
        """The LDS-01 driver's conventions."""
        return cls(0.0, float(np.deg2rad(1.0)), 360, 0.12, 3.5, 0.2, tuple(float(v) for v in laser_offset))


def _stamp(typestore, t: float):
    ns = int(round(t * 1e9))
    return typestore.types["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _yaw_quat(typestore, yaw: float):
    return typestore.types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=float(np.sin(yaw / 2)), w=float(np.cos(yaw / 2)))


class _BagWriter:
    """One robot's ROS 2 bag."""

    def __init__(self, path: Path, fmt: ScanFormat) -> None:
        from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
        from rosbags.rosbag2 import Writer
        from rosbags.typesys import Stores, get_typestore

        self.ts = get_typestore(Stores.ROS2_HUMBLE)
        self.fmt = fmt
        self.writer = Writer(path, version=8)
        self.writer.open()
        zero = QosTime(sec=0, nsec=0)
        latched = Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL,
                      zero, zero, QosLiveliness.AUTOMATIC, zero, False)
        add = self.writer.add_connection
        self.c_scan = add(SCAN_TOPIC, "sensor_msgs/msg/LaserScan", typestore=self.ts)
        self.c_odom = add(ODOM_TOPIC, "nav_msgs/msg/Odometry", typestore=self.ts)
        self.c_tf = add(TF_TOPIC, "tf2_msgs/msg/TFMessage", typestore=self.ts)
        self.c_tf_static = add(TF_STATIC_TOPIC, "tf2_msgs/msg/TFMessage", typestore=self.ts,
                               offered_qos_profiles=[latched])
        self.c_truth = add(TRUTH_TOPIC, "geometry_msgs/msg/PoseStamped", typestore=self.ts)
        self._static_written = False

    def _write(self, conn, t: float, msg, typename: str) -> None:
        self.writer.write(conn, int(round(t * 1e9)), bytes(self.ts.serialize_cdr(msg, typename)))

    def _transform(self, t: float, parent: str, child: str, x: float, y: float, z: float, yaw: float):
        T = self.ts.types
        return T["geometry_msgs/msg/TransformStamped"](
            header=T["std_msgs/msg/Header"](stamp=_stamp(self.ts, t), frame_id=parent),
            child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z)),
                rotation=_yaw_quat(self.ts, yaw),
            ),
        )

    def add(self, t: float, ranges_m: np.ndarray, intensity: np.ndarray, odom: np.ndarray,
            twist: tuple[float, float], truth: np.ndarray, scan_t: float) -> None:
        T = self.ts.types
        f = self.fmt
        if not self._static_written:
            lx, ly, lz, lyaw = f.laser_offset
            tf = T["tf2_msgs/msg/TFMessage"](transforms=[self._transform(t, "base_footprint", "base_scan", lx, ly, lz, lyaw)])
            self._write(self.c_tf_static, t, tf, "tf2_msgs/msg/TFMessage")
            self._static_written = True
        header = T["std_msgs/msg/Header"](stamp=_stamp(self.ts, scan_t), frame_id="base_scan")
        scan = T["sensor_msgs/msg/LaserScan"](
            header=header,
            angle_min=float(f.angle_min_rad),
            angle_max=float(f.angle_min_rad + f.angle_increment_rad * (f.n_beams - 1)),
            angle_increment=float(f.angle_increment_rad),
            time_increment=float(f.scan_time_s / f.n_beams),
            scan_time=float(f.scan_time_s),
            range_min=float(f.range_min_m),
            range_max=float(f.range_max_m),
            ranges=np.asarray(ranges_m, dtype=np.float32),
            intensities=np.asarray(intensity, dtype=np.float32),
        )
        self._write(self.c_scan, scan_t, scan, "sensor_msgs/msg/LaserScan")

        cov = np.zeros(36, dtype=np.float64)
        pose = T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](x=float(odom[0]), y=float(odom[1]), z=0.0),
            orientation=_yaw_quat(self.ts, float(odom[2])),
        )
        odom_msg = T["nav_msgs/msg/Odometry"](
            header=T["std_msgs/msg/Header"](stamp=_stamp(self.ts, t), frame_id="odom"),
            child_frame_id="base_footprint",
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=cov),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](
                twist=T["geometry_msgs/msg/Twist"](
                    linear=T["geometry_msgs/msg/Vector3"](x=float(twist[0]), y=0.0, z=0.0),
                    angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=float(twist[1])),
                ),
                covariance=cov.copy(),
            ),
        )
        self._write(self.c_odom, t, odom_msg, "nav_msgs/msg/Odometry")
        tf = T["tf2_msgs/msg/TFMessage"](
            transforms=[self._transform(t, "odom", "base_footprint", odom[0], odom[1], 0.0, odom[2])])
        self._write(self.c_tf, t, tf, "tf2_msgs/msg/TFMessage")
        truth_msg = T["geometry_msgs/msg/PoseStamped"](
            header=T["std_msgs/msg/Header"](stamp=_stamp(self.ts, t), frame_id="map"),
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=float(truth[0]), y=float(truth[1]), z=0.0),
                orientation=_yaw_quat(self.ts, float(truth[2])),
            ),
        )
        self._write(self.c_truth, t, truth_msg, "geometry_msgs/msg/PoseStamped")

    def close(self) -> None:
        self.writer.close()


class _CarmenWriter:
    """One robot's CARMEN log."""

    def __init__(self, path: Path, fmt: ScanFormat) -> None:
        self.fmt = fmt
        self.f = open(path, "w")
        w = self.f.write
        w("# CARMEN Logfile\n# file format is one message per line\n")
        w("# message_name [message contents] ipc_timestamp ipc_hostname logger_timestamp\n")
        w("# written by cslam sim (sim/record.py); ranges 0.0 = no return (LDS-01 driver convention)\n")
        w("# ODOM x y theta tv rv accel\n# TRUEPOS true_x true_y true_theta odom_x odom_y odom_theta\n")
        w("# ROBOTLASER1 laser_type start_angle field_of_view angular_resolution maximum_range accuracy "
          "remission_mode num_readings [range_readings] num_remissions [remissions] laser_pose_x laser_pose_y "
          "laser_pose_theta robot_pose_x robot_pose_y robot_pose_theta laser_tv laser_rv forward_safety_dist "
          "side_safety_dist turn_axis\n")
        fov = fmt.angle_increment_rad * fmt.n_beams
        for name, value in (("robot_front_laser_max", fmt.range_max_m), ("robot_front_laser_min", fmt.range_min_m),
                            ("laser_front_laser_resolution", np.rad2deg(fmt.angle_increment_rad)),
                            ("laser_front_laser_fov", np.rad2deg(fov))):
            w(f"PARAM {name} {value:g} 0.000000 {HOSTNAME} 0.000000\n")

    def add(self, t: float, ranges_m: np.ndarray, intensity: np.ndarray, odom: np.ndarray,
            twist: tuple[float, float], truth: np.ndarray, scan_t: float) -> None:
        f = self.fmt
        tv, rv = twist
        ts = f"{t:.6f} {HOSTNAME} {t:.6f}"
        ox, oy, oth = (float(v) for v in odom)
        lx, ly, _, lyaw = f.laser_offset
        c, s = np.cos(oth), np.sin(oth)
        laser = (ox + c * lx - s * ly, oy + s * lx + c * ly, float(np.arctan2(np.sin(oth + lyaw), np.cos(oth + lyaw))))
        r = np.asarray(ranges_m, dtype=np.float64)
        r = np.where(np.isfinite(r), r, 0.0)
        m = np.asarray(intensity, dtype=np.float64)
        m = np.where(np.isfinite(m), m, 0.0)
        fov = f.angle_increment_rad * f.n_beams
        self.f.write(f"ODOM {ox:.6f} {oy:.6f} {oth:.6f} {tv:.6f} {rv:.6f} 0.000000 {ts}\n")
        self.f.write(f"TRUEPOS {truth[0]:.6f} {truth[1]:.6f} {truth[2]:.6f} {ox:.6f} {oy:.6f} {oth:.6f} {ts}\n")
        self.f.write(
            f"ROBOTLASER1 0 {f.angle_min_rad:.6f} {fov:.6f} {f.angle_increment_rad:.6f} {f.range_max_m:g} 0.001 0 "
            f"{r.size} {' '.join(f'{v:.3f}' for v in r)} {m.size} {' '.join(f'{v:.1f}' for v in m)} "
            f"{laser[0]:.6f} {laser[1]:.6f} {laser[2]:.6f} {ox:.6f} {oy:.6f} {oth:.6f} "
            f"{tv:.6f} {rv:.6f} 0.000000 0.000000 0.000000 {ts}\n"
        )

    def close(self) -> None:
        self.f.close()


class Recorder:
    """Records each robot's scans, odometry and true pose, step by step.

    Args:
        out_dir: folder to write into (created); per agent `<agent>_bag/` and `<agent>.log`.
        agents: agent names.
        fmt: the laser's static facts.
        bag: write the ROS 2 bags.
        carmen: write the CARMEN logs.

    Raises:
        SimInputError: if a bag folder already exists (rosbags refuses to overwrite).
    """

    def __init__(self, out_dir: Path | str, agents: Sequence[str], fmt: ScanFormat, *,
                 bag: bool = True, carmen: bool = True) -> None:
        self.out_dir = Path(out_dir)
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.fmt = fmt
        self.agents = list(agents)
        self._bags: dict[str, _BagWriter] = {}
        self._logs: dict[str, _CarmenWriter] = {}
        self._last: dict[str, tuple[float, np.ndarray]] = {}
        for a in self.agents:
            if bag:
                path = self.bag_path(a)
                if path.exists():
                    raise SimInputError(f"Recorder: {path} already exists; choose an empty --out folder")
                self._bags[a] = _BagWriter(path, fmt)
            if carmen:
                self._logs[a] = _CarmenWriter(self.carmen_path(a), fmt)
        self._closed = False

    def bag_path(self, agent: str) -> Path:
        return self.out_dir / f"{agent}_bag"

    def carmen_path(self, agent: str) -> Path:
        return self.out_dir / f"{agent}.log"

    def add(self, agent: str, t: float, ranges_m: np.ndarray, intensity: np.ndarray,
            odom_pose: np.ndarray, true_pose: np.ndarray, scan_t: float | None = None) -> None:
        """Record one turn of one robot.

        Args:
            agent: agent name given at construction.
            t: sim time (s) of the odometry and true pose (end of the turn).
            ranges_m, intensity: (n_beams,) the scan.
            odom_pose: (3,) odometry pose; velocities are derived from consecutive poses.
            true_pose: (3,) true world pose.
            scan_t: time of the turn's first beam, the LaserScan stamp (default t).

        Raises:
            SimInputError: unknown agent, wrong scan length, or recording after close().
        """
        if self._closed:
            raise SimInputError("Recorder.add: recorder is closed")
        if agent not in self.agents:
            raise SimInputError(f"Recorder.add: unknown agent {agent!r}; known {self.agents}")
        r = np.asarray(ranges_m)
        if r.shape != (self.fmt.n_beams,):
            raise SimInputError(f"Recorder.add: {agent} scan has shape {r.shape}, expected ({self.fmt.n_beams},)")
        odom = np.asarray(odom_pose, dtype=np.float64)
        truth = np.asarray(true_pose, dtype=np.float64)
        twist = (0.0, 0.0)
        if agent in self._last:
            t0, p0 = self._last[agent]
            dt = t - t0
            if dt > 0:
                d = odom[:2] - p0[:2]
                fwd = np.cos(p0[2]) * d[0] + np.sin(p0[2]) * d[1]
                dth = np.arctan2(np.sin(odom[2] - p0[2]), np.cos(odom[2] - p0[2]))
                twist = (float(fwd / dt), float(dth / dt))
        self._last[agent] = (t, odom)
        for sink in (self._bags.get(agent), self._logs.get(agent)):
            if sink is not None:
                sink.add(t, r, np.asarray(intensity), odom, twist, truth, t if scan_t is None else float(scan_t))

    def close(self) -> None:
        """Finish every bag and log (idempotent)."""
        if self._closed:
            return
        for sink in (*self._bags.values(), *self._logs.values()):
            sink.close()
        self._closed = True

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
