"""A differential-drive robot in PyBullet: commands in, true pose and odometry out.

Two modes:
- dynamic (default): the URDF is a free multibody; each physics step the wheel
  joints get VELOCITY_CONTROL targets with the URDF's torque limit. Wheels grip
  and the caster slides because of the URDF's <contact> frictions. The floor's
  top must be at z = 0 (the robot is placed there).
- kinematic (fast mode for sweeps): the body is a fixed-base multibody that is
  moved with resetBasePositionAndOrientation along the exact diff-drive arc;
  wheel angles are integrated from the wheel speeds so odometry (ticks, noise)
  works as in dynamic mode. After each move the robot asks PyBullet for its
  closest points with every body whose AABB overlaps its own; a penetration
  other than ground support (a contact normal within ~45 degrees of vertical)
  undoes the move, stops the robot and sets `in_collision()`. It gives up
  wheel slip, tipping, pushing objects and being pushed; stepSimulation is not
  needed to move it. The arc is exact for any dt, so a caller may step it at
  its control rate; collisions are checked at the end of each move only (a
  move longer than a wall is thick can pass through it).

Both modes turn a command (v, w) into wheel speeds the same way: the command is
clipped to the description's v_max / w_max, ramped at a_max / alpha_max, and
both wheel speeds are scaled down together (keeping the curvature) so neither
exceeds the wheel joints' <limit velocity>.

The robot's pose is that of the URDF root link (`base_footprint`, on the floor
between the wheels); odometry starts at (0, 0, 0) at each reset.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb

from sim.errors import SimInputError
from sim.odometry import OdomNoise, WheelOdometry, wrap_angle
from sim.urdf import RobotDescription

_LOAD_FLAGS = pb.URDF_USE_INERTIA_FROM_FILE | pb.URDF_USE_IMPLICIT_CYLINDER  # true cylinders roll smoothly
# A contact normal more vertical than this is ground support, not a collision.
_GROUND_NORMAL_Z = 0.7
# Dynamic mode: manifold points farther apart than this are not touching (m).
_TOUCH_DIST_M = 5e-4


def _quat_yaw(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw))


def _quat_to_matrix(q) -> np.ndarray:
    x, y, z, w = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def arc_step(pose: tuple[float, float, float], v: float, w: float, dt: float) -> tuple[float, float, float]:
    """Exact diff-drive motion: constant (v, w) for dt from pose (x, y, yaw)."""
    x, y, th = pose
    dth = w * dt
    if abs(dth) < 1e-9:
        x += v * dt * math.cos(th + 0.5 * dth)
        y += v * dt * math.sin(th + 0.5 * dth)
    else:
        radius = v / w
        x += radius * (math.sin(th + dth) - math.sin(th))
        y -= radius * (math.cos(th + dth) - math.cos(th))
    return (x, y, wrap_angle(th + dth))


def _quat_mul(a, b) -> tuple[float, float, float, float]:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def _check_pose(pose_world, what: str) -> np.ndarray:
    p = np.asarray(pose_world, dtype=np.float64)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise SimInputError(f"{what}: pose must be 3 finite numbers (x, y, yaw), got {pose_world!r}")
    return np.array([p[0], p[1], wrap_angle(p[2])])


class DiffDriveRobot:
    """One differential-drive robot in a PyBullet client.

    Args:
        client_id: the PyBullet physics client.
        desc: the robot description (sim.urdf.load_robot_description).
        pose_world: start pose (x, y, yaw) in the world frame.
        kinematic: the fast mode (see module docstring).
        odom_noise: wheel-odometry errors; None for exact encoders.
        rng: this robot's generator (or an int seed), handed to its odometry.

    Raises:
        SimInputError: a bad pose, or a URDF PyBullet cannot load.
    """

    def __init__(
        self,
        client_id: int,
        desc: RobotDescription,
        pose_world,
        *,
        kinematic: bool = False,
        odom_noise: OdomNoise | None = None,
        rng: np.random.Generator | int,
    ) -> None:
        self.client_id = int(client_id)
        self.desc = desc
        self.kinematic = bool(kinematic)
        if rng is None:
            raise SimInputError(f"DiffDriveRobot({desc.name}): rng must be a numpy Generator or an int seed")
        self._rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        start = _check_pose(pose_world, f"DiffDriveRobot({desc.name})")
        try:
            self.body_id = pb.loadURDF(
                str(desc.urdf_path), basePosition=(float(start[0]), float(start[1]), 0.0),
                baseOrientation=_quat_yaw(start[2]), useFixedBase=self.kinematic, flags=_LOAD_FLAGS,
                physicsClientId=self.client_id,
            )
        except pb.error as exc:
            raise SimInputError(f"{desc.urdf_path}: PyBullet cannot load it: {exc}") from None
        names, links = {}, {}
        for j in range(pb.getNumJoints(self.body_id, physicsClientId=self.client_id)):
            info = pb.getJointInfo(self.body_id, j, physicsClientId=self.client_id)
            names[info[1].decode()] = j
            links[info[12].decode()] = j
        self._laser_link_index = links.get(desc.laser_link, -1)
        try:
            self._wheel_joints = [names[desc.left_wheel_joint], names[desc.right_wheel_joint]]
        except KeyError as exc:
            raise SimInputError(f"{desc.urdf_path}: PyBullet finds no wheel joint {exc}") from None
        self._signs = (float(desc.wheel_axis_signs[0]), float(desc.wheel_axis_signs[1]))
        dyn = pb.getDynamicsInfo(self.body_id, -1, physicsClientId=self.client_id)
        # PyBullet reports the base's inertial frame; keep the URDF link frame.
        self._inertial_pos = np.asarray(dyn[3], dtype=np.float64)
        self._inertial_quat = tuple(float(q) for q in dyn[4])
        self._inertial_rot = _quat_to_matrix(dyn[4])
        self._inertial_pos_t = tuple(float(v) for v in dyn[3])
        self._height_m = self._measure_height()
        self._encoder_filter = None
        self._planes: dict[int, bool] = {}  # body id -> is a ground plane (kinematic collision checks)
        self._odom = WheelOdometry(desc.wheel_radius_m, desc.wheel_separation_m, odom_noise, self._rng)
        self.reset(start)

    # ----------------------------------------------------------------- setup
    def _measure_height(self) -> float:
        top = -math.inf
        base_z = self._base_link_pose3d()[0][2]
        for link in range(-1, pb.getNumJoints(self.body_id, physicsClientId=self.client_id)):
            top = max(top, pb.getAABB(self.body_id, link, physicsClientId=self.client_id)[1][2])
        return float(top - base_z)

    def _place(self, pose) -> None:
        """Put the base link frame at pose (floor height z = 0)."""
        x, y, yaw = float(pose[0]), float(pose[1]), float(pose[2])
        c, s = math.cos(yaw), math.sin(yaw)
        px, py, pz = self._inertial_pos
        pos = (x + c * px - s * py, y + s * px + c * py, float(pz))
        orn = _quat_mul(_quat_yaw(yaw), self._inertial_quat)
        pb.resetBasePositionAndOrientation(self.body_id, pos, orn, physicsClientId=self.client_id)

    def reset(self, pose_world) -> None:
        """Place the robot at rest at pose_world; odometry restarts at (0, 0, 0)."""
        pose = _check_pose(pose_world, f"DiffDriveRobot({self.desc.name}).reset")
        self._place(pose)
        pb.resetBaseVelocity(self.body_id, [0, 0, 0], [0, 0, 0], physicsClientId=self.client_id)
        for j in self._wheel_joints:
            pb.resetJointState(self.body_id, j, 0.0, 0.0, physicsClientId=self.client_id)
        self._pose_kin = (float(pose[0]), float(pose[1]), float(pose[2]))
        self._wheel_angles = (0.0, 0.0)  # rad, forward positive
        self._last_read = (0.0, 0.0)  # wheel angles at the previous post_physics_step
        self._last_move = None  # kinematic: (start pose, v, w, dt) of the last move, for poses along it
        self._target = (0.0, 0.0)  # (v, w) commanded
        self._ramped = (0.0, 0.0)  # (v, w) after the acceleration ramp
        self._wheel_speeds = (0.0, 0.0)  # rad/s, forward positive
        self._collided = False
        self._stepped = False  # contacts from before a reset are stale
        self._enc_angles = (0.0, 0.0)  # what the encoders counted (differs from the wheels' under a filter)
        self._odom.reset((0.0, 0.0, 0.0), 0.0, 0.0)
        if not self.kinematic:
            self._drive_wheels((0.0, 0.0))

    # --------------------------------------------------------------- control
    def set_command(self, v: float, w: float) -> tuple[float, float]:
        """Set the (v m/s, w rad/s) target, clipped to the limits.

        Returns:
            The clipped target.

        Raises:
            SimInputError: v or w is NaN or infinite.
        """
        v, w = float(v), float(w)
        if not (math.isfinite(v) and math.isfinite(w)):
            raise SimInputError(f"{self.desc.name}: command must be finite, got v={v}, w={w}")
        d = self.desc
        self._target = (min(max(v, -d.v_max_mps), d.v_max_mps), min(max(w, -d.w_max_radps), d.w_max_radps))
        return self._target

    def _ramp_and_wheel_speeds(self, dt: float) -> tuple[float, float]:
        # Plain floats: this runs every physics step for every robot.
        d = self.desc
        dv_max, dw_max = d.a_max_mps2 * dt, d.alpha_max_radps2 * dt
        v = self._ramped[0] + min(max(self._target[0] - self._ramped[0], -dv_max), dv_max)
        w = self._ramped[1] + min(max(self._target[1] - self._ramped[1], -dw_max), dw_max)
        self._ramped = (v, w)
        half_b = 0.5 * d.wheel_separation_m
        left, right = (v - w * half_b) / d.wheel_radius_m, (v + w * half_b) / d.wheel_radius_m
        peak = max(abs(left), abs(right))
        if peak > d.wheel_speed_max_radps:
            scale = d.wheel_speed_max_radps / peak
            left, right = left * scale, right * scale
        return left, right

    def _drive_wheels(self, speeds: tuple[float, float]) -> None:
        force = self.desc.wheel_torque_max_nm
        pb.setJointMotorControlArray(
            self.body_id, self._wheel_joints, pb.VELOCITY_CONTROL,
            targetVelocities=(speeds[0] * self._signs[0], speeds[1] * self._signs[1]), forces=(force, force),
            physicsClientId=self.client_id,
        )

    def pre_physics_step(self, dt: float) -> None:
        """Apply the ramped command for the coming dt seconds.

        Dynamic: set the wheel motors (the caller then steps physics).
        Kinematic: move the body along the exact arc, undoing a colliding move.
        """
        if not (math.isfinite(dt) and dt > 0.0):
            raise SimInputError(f"{self.desc.name}: dt must be a positive number, got {dt}")
        speeds = self._ramp_and_wheel_speeds(dt)
        self._wheel_speeds = speeds
        if not self.kinematic:
            self._drive_wheels(speeds)
            return
        r, b = self.desc.wheel_radius_m, self.desc.wheel_separation_m
        v = 0.5 * r * (speeds[0] + speeds[1])
        w = r * (speeds[1] - speeds[0]) / b
        new_pose = arc_step(self._pose_kin, v, w, dt)
        self._place(new_pose)
        if self._penetrates(new_pose):
            self._place(self._pose_kin)
            self._collided = True
            self._last_move = None  # it stayed put
            self._ramped = (0.0, 0.0)
            self._wheel_speeds = (0.0, 0.0)
            return
        self._collided = False
        self._last_move = (self._pose_kin, v, w, dt)
        self._pose_kin = new_pose
        # Wheel joints in PyBullet are left alone (a turned cylinder looks the
        # same to rays); the angles odometry reads are integrated here.
        self._wheel_angles = (self._wheel_angles[0] + speeds[0] * dt, self._wheel_angles[1] + speeds[1] * dt)

    def _penetrates(self, pose: tuple[float, float, float]) -> bool:
        reach = self.desc.footprint_radius_m + 0.01
        lo = (pose[0] - reach, pose[1] - reach, 0.0)
        hi = (pose[0] + reach, pose[1] + reach, self._height_m)
        found = pb.getOverlappingObjects(lo, hi, physicsClientId=self.client_id) or ()
        for other in {body for body, _ in found if body != self.body_id}:
            if self._is_ground_plane(other):  # a plane only ever supports: skip its query
                continue
            for pt in pb.getClosestPoints(self.body_id, other, 0.0, physicsClientId=self.client_id):
                if pt[8] < 0.0 and abs(pt[7][2]) < _GROUND_NORMAL_Z:
                    return True
        return False

    def set_encoder_filter(self, encoder_increments) -> None:
        """Let the encoders count something other than the wheels' rotation (faults).

        Args:
            encoder_increments: ``f(d_left_rad, d_right_rad) -> (d_left_rad, d_right_rad)``
                called each `post_physics_step` with the wheel rotations since
                the previous one; the odometry integrates the accumulated
                result. None restores plain encoders. Kept across `reset`.
        """
        if encoder_increments is not None and not callable(encoder_increments):
            raise SimInputError(f"{self.desc.name}: encoder filter must be callable or None")
        self._encoder_filter = encoder_increments

    def _feed_odometry(self, prev: tuple[float, float]) -> None:
        if self._encoder_filter is None:
            # Absolute angles straight in: no float accumulation, bit-identical runs.
            self._odom.update(self._wheel_angles[0], self._wheel_angles[1])
            return
        d_l, d_r = self._encoder_filter(self._wheel_angles[0] - prev[0], self._wheel_angles[1] - prev[1])
        self._enc_angles = (self._enc_angles[0] + float(d_l), self._enc_angles[1] + float(d_r))
        self._odom.update(self._enc_angles[0], self._enc_angles[1])

    def _is_ground_plane(self, body: int) -> bool:
        known = self._planes.get(body)
        if known is None:
            shapes = pb.getCollisionShapeData(body, -1, physicsClientId=self.client_id)
            known = bool(shapes) and all(s[2] == pb.GEOM_PLANE for s in shapes)
            self._planes[body] = known
        return known

    def post_physics_step(self, dt: float) -> None:
        """Read the wheel angles and update odometry."""
        prev = self._last_read
        if self.kinematic:
            self._last_read = self._wheel_angles
            self._feed_odometry(prev)
            return
        states = pb.getJointStates(self.body_id, self._wheel_joints, physicsClientId=self.client_id)
        self._wheel_angles = (states[0][0] * self._signs[0], states[1][0] * self._signs[1])
        self._last_read = self._wheel_angles
        self._feed_odometry(prev)
        self._stepped = True

    # ----------------------------------------------------------------- state
    def _base_link_pose3d(self) -> tuple[np.ndarray, np.ndarray]:
        pos, orn = pb.getBasePositionAndOrientation(self.body_id, physicsClientId=self.client_id)
        rot_com = _quat_to_matrix(orn)
        rot = rot_com @ self._inertial_rot.T
        return np.asarray(pos) - rot @ self._inertial_pos, rot

    def _base_link_xyz_yaw(self) -> tuple[float, float, float, float]:
        """(x, y, z, yaw) of the base link frame, in scalar math (it runs every substep)."""
        pos, orn = pb.getBasePositionAndOrientation(self.body_id, physicsClientId=self.client_id)
        ix, iy, iz, iw = self._inertial_quat
        x, y, z, w = _quat_mul(orn, (-ix, -iy, -iz, iw))  # link = com * inertial^-1
        # The inertial offset rotated into the world by the link orientation.
        px, py, pz = self._inertial_pos_t
        tx, ty, tz = 2.0 * (y * pz - z * py), 2.0 * (z * px - x * pz), 2.0 * (x * py - y * px)
        rx = px + w * tx + (y * tz - z * ty)
        ry = py + w * ty + (z * tx - x * tz)
        rz = pz + w * tz + (x * ty - y * tx)
        yaw = math.atan2(2.0 * (x * y + z * w), 1.0 - 2.0 * (y * y + z * z))
        return pos[0] - rx, pos[1] - ry, pos[2] - rz, yaw

    def true_pose(self) -> np.ndarray:
        """True (x, y, yaw) of the base frame in the world."""
        if self.kinematic:
            return np.array(self._pose_kin)
        x, y, _, yaw = self._base_link_xyz_yaw()
        return np.array([x, y, yaw])

    def odom_pose(self) -> np.ndarray:
        """Odometry (x, y, yaw) in the odometry frame (the pose at the last reset)."""
        return self._odom.pose

    def laser_pose_world(self) -> np.ndarray:
        """True (x, y, z, yaw) of the laser frame in the world (tilt ignored)."""
        return np.array(self.laser_pose_tuple())

    def laser_pose_tuple(self, frac: float = 1.0) -> tuple[float, float, float, float]:
        """`laser_pose_world` as plain floats (the env reads it every substep).

        Args:
            frac: kinematic mode only: the pose this fraction of the way along
                the last move's exact arc (1.0 = now, where the move ended).
        """
        lx, ly, lz, lyaw = self.desc.laser_offset
        if self.kinematic:
            x, y, yaw = self._pose_kin
            if frac < 1.0 and self._last_move is not None:
                start, v, w, dt = self._last_move
                x, y, yaw = arc_step(start, v, w, max(0.0, frac) * dt)
            z = lz
        else:
            x, y, z, yaw = self._base_link_xyz_yaw()
            z += lz
        c, s = math.cos(yaw), math.sin(yaw)
        return (x + c * lx - s * ly, y + s * lx + c * ly, z, wrap_angle(yaw + lyaw))

    def in_collision(self) -> bool:
        """True when the last step touched something other than the ground.

        Dynamic mode asks PyBullet for the contacts of the latest physics step
        (on demand, so a caller that only asks once per control step pays once).
        """
        if self.kinematic:
            return self._collided
        if not self._stepped:
            return False
        return any(
            pt[2] != self.body_id and pt[8] < _TOUCH_DIST_M and abs(pt[7][2]) < _GROUND_NORMAL_Z
            for pt in pb.getContactPoints(bodyA=self.body_id, physicsClientId=self.client_id)
        )

    @property
    def housing_radius_m(self) -> float:
        """Radius of the laser link's collision cylinder (what other lasers see), 0 if it has none."""
        shapes = pb.getCollisionShapeData(self.body_id, self._laser_link_index, physicsClientId=self.client_id)
        radii = [float(s[3][1]) for s in shapes if s[2] == pb.GEOM_CYLINDER]
        return max(radii, default=0.0)

    @property
    def wheel_angles_rad(self) -> np.ndarray:
        """(left, right) wheel angles, forward positive."""
        return np.array(self._wheel_angles)

    @property
    def wheel_speeds_radps(self) -> np.ndarray:
        """(left, right) wheel speeds applied in the last pre_physics_step."""
        return np.array(self._wheel_speeds)

    @property
    def odometry(self) -> WheelOdometry:
        """The robot's odometry object (its drawn radius errors, ticks)."""
        return self._odom
