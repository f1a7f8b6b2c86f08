"""The robot description: what the simulator and odometry need from a URDF.

Everything geometric is read from the URDF file with yourdfpy, so nothing about
the robot is duplicated in code:

- wheel joints: the two `continuous` (or `revolute`) joints whose child link has
  a `<collision><cylinder>` (or the ones named by the overrides); the left wheel
  is the one at +y in the base frame;
- wheel radius: that collision cylinder's `radius` (both wheels must agree);
- wheel separation: the distance between the two wheel joint origins;
- wheel speed / torque limits: the wheel joints' `<limit velocity effort>`;
- laser frame: the root link -> `base_scan` chain (x, y, z, yaw);
- mass: the sum of the links' `<inertial><mass>`; footprint radius: the
  furthest collision-geometry point from the base origin, in the floor plane.

The base frame is the URDF's root link (`base_footprint`): on the floor, midway
between the wheels. Body limits (v, w, a, alpha) have no URDF element, so they
live in a sidecar YAML next to the URDF (`<stem>.yaml`, keys `v_max_mps`,
`w_max_radps`, `a_max_mps2`, `alpha_max_radps2`), as ROS keeps them in
parameter files. Any field can be overridden by keyword (e.g. `v_max_mps=0.1`);
an override of a geometric field changes what the controller and odometry
assume, not the body PyBullet loads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from lxml import etree

from sim.errors import SimInputError
from sim.paths import ROBOTS_URDF_DIR

LIMIT_KEYS = ("v_max_mps", "w_max_radps", "a_max_mps2", "alpha_max_radps2")
_WHEEL_JOINT_TYPES = ("continuous", "revolute")
# The wheel axle must be within this of the base y axis (cos of ~2.6 degrees).
_AXLE_ALIGN_MIN = 0.999
# The axle midpoint may sit this far from the base origin (m).
_AXLE_CENTRE_TOL_M = 1e-3


@dataclass(frozen=True)
class RobotDescription:
    """One differential-drive robot as the simulator and odometry see it.

    Attributes:
        urdf_path: the URDF file PyBullet loads.
        name: the URDF's robot name.
        wheel_radius_m, wheel_separation_m: drive geometry.
        left_wheel_joint, right_wheel_joint: joint names.
        laser_link: the laser's link name.
        laser_offset: (x, y, z, yaw) of the laser in the base frame (base origin
            on the floor between the wheels).
        v_max_mps, w_max_radps, a_max_mps2, alpha_max_radps2: body limits.
        mass_kg: total mass.
        footprint_radius_m: furthest collision point from the base origin (xy).
        wheel_speed_max_radps: wheel joint speed limit (extension).
        wheel_torque_max_nm: wheel motor torque limit (extension).
        wheel_axis_signs: (left, right) +1 when a positive joint speed drives
            that wheel forward, -1 when the joint axis points along -y (extension).
        base_link: the root link, the base frame (extension).
        limits_path: the sidecar YAML read, or None (extension).
    """

    urdf_path: Path
    name: str
    wheel_radius_m: float
    wheel_separation_m: float
    left_wheel_joint: str
    right_wheel_joint: str
    laser_link: str
    laser_offset: tuple[float, float, float, float]
    v_max_mps: float
    w_max_radps: float
    a_max_mps2: float
    alpha_max_radps2: float
    mass_kg: float
    footprint_radius_m: float
    wheel_speed_max_radps: float
    wheel_torque_max_nm: float
    wheel_axis_signs: tuple[float, float] = (1.0, 1.0)
    base_link: str = "base_footprint"
    limits_path: Path | None = None


_FIELD_NAMES = tuple(f.name for f in fields(RobotDescription))
_POSITIVE_FIELDS = (
    "wheel_radius_m", "wheel_separation_m", "v_max_mps", "w_max_radps", "a_max_mps2",
    "alpha_max_radps2", "mass_kg", "footprint_radius_m", "wheel_speed_max_radps",
    "wheel_torque_max_nm",
)
# Overrides consumed while parsing (they choose what to read).
_PARSE_OVERRIDES = ("left_wheel_joint", "right_wheel_joint", "laser_link")


def resolve_urdf_path(name_or_path: str | Path) -> Path:
    """Map a robot name (`turtlebot3_burger`) or a path to an existing URDF file.

    Raises:
        SimInputError: when the file does not exist.
    """
    text = str(name_or_path)
    looks_like_path = isinstance(name_or_path, Path) or text.endswith(".urdf") or "/" in text or "\\" in text
    path = Path(text) if looks_like_path else ROBOTS_URDF_DIR / f"{text}.urdf"
    if not path.is_file():
        known = sorted(p.stem for p in ROBOTS_URDF_DIR.glob("*.urdf"))
        raise SimInputError(f"{path}: no such robot description file (known robots: {', '.join(known)})")
    return path.resolve()


def load_robot_description(name_or_path: str | Path, **overrides: Any) -> RobotDescription:
    """Read a robot's drive geometry, laser frame and limits from its URDF.

    Args:
        name_or_path: a name in robots/urdf/ (`turtlebot3_burger`,
            `turtlebot3_waffle`) or a path to a .urdf file.
        **overrides: any RobotDescription field except `urdf_path`
            (e.g. `v_max_mps=0.1`, `laser_link="laser"`).

    Returns:
        The frozen description.

    Raises:
        SimInputError: missing file, broken XML, missing or ambiguous wheel
            joints, a non-positive wheel radius, a missing laser link, a bad
            sidecar YAML or override; the message names the file (and line) and
            the element or field.
    """
    path = resolve_urdf_path(name_or_path)
    bad = sorted(set(overrides) - set(_FIELD_NAMES) | ({"urdf_path"} & set(overrides)))
    if bad:
        raise SimInputError(f"{path}: unknown robot override(s) {bad} (allowed: {', '.join(_FIELD_NAMES[1:])})")
    xml_root = _parse_xml_strict(path)
    model = _load_yourdfpy(path)
    base = model.base_link
    left, right, signs = _find_wheel_joints(path, xml_root, model, base, overrides)
    radius = _wheel_radius(path, xml_root, model, left, right)
    p_left = model.get_transform(model.joint_map[left].child, base)[:3, 3]
    p_right = model.get_transform(model.joint_map[right].child, base)[:3, 3]
    separation = float(np.hypot(*(p_left - p_right)[:2]))
    middle = 0.5 * (p_left + p_right)
    if separation <= 0.0:
        raise SimInputError(f"{_where(path, xml_root, 'joint', left)}: wheel joints '{left}' and '{right}' coincide")
    if np.hypot(middle[0], middle[1]) > _AXLE_CENTRE_TOL_M:
        raise SimInputError(
            f"{path}: link '{base}': the wheel axle midpoint is at x={middle[0]:.4f}, y={middle[1]:.4f} m; "
            "the base frame must sit on the floor midway between the wheels"
        )
    speed_max, torque_max = _wheel_limits(path, xml_root, model, left, right)
    laser_link = overrides.get("laser_link", "base_scan")
    if laser_link not in model.link_map:
        raise SimInputError(f"{path}: no link '{laser_link}' (the laser frame; set laser_link= to choose another)")
    t_laser = model.get_transform(laser_link, base)
    laser_offset = (
        float(t_laser[0, 3]), float(t_laser[1, 3]), float(t_laser[2, 3]),
        float(math.atan2(t_laser[1, 0], t_laser[0, 0])),
    )
    limits_path, limits = _read_limits(path, overrides)
    desc = RobotDescription(
        urdf_path=path,
        name=str(model.robot.name),
        wheel_radius_m=radius,
        wheel_separation_m=separation,
        left_wheel_joint=left,
        right_wheel_joint=right,
        laser_link=laser_link,
        laser_offset=laser_offset,
        mass_kg=_total_mass(model),
        footprint_radius_m=_footprint_radius(model, base),
        wheel_speed_max_radps=speed_max,
        wheel_torque_max_nm=torque_max,
        wheel_axis_signs=signs,
        base_link=base,
        limits_path=limits_path,
        **limits,
    )
    rest = {k: v for k, v in overrides.items() if k not in _PARSE_OVERRIDES}
    if rest:
        desc = replace(desc, **rest)
    _check_values(desc, path, set(overrides))
    return desc


def _parse_xml_strict(path: Path) -> etree._Element:
    """Parse strictly: yourdfpy silently recovers from broken XML."""
    try:
        root = etree.parse(str(path), etree.XMLParser(remove_comments=True)).getroot()
    except etree.XMLSyntaxError as exc:
        line = exc.lineno if exc.lineno is not None else "?"
        raise SimInputError(f"{path}:{line}: broken XML: {exc.msg}") from None
    if root.tag != "robot":
        raise SimInputError(f"{path}:{root.sourceline}: root element is <{root.tag}>, expected <robot>")
    links = set()
    for link in root.iter("link"):
        if link.getparent() is not root:
            continue
        name = link.get("name")
        if not name:
            raise SimInputError(f"{path}:{link.sourceline}: <link> has no name")
        links.add(name)
    for joint in root.findall("joint"):
        for end in ("parent", "child"):
            el = joint.find(end)
            target = None if el is None else el.get("link")
            if target not in links:
                raise SimInputError(
                    f"{path}:{joint.sourceline}: joint '{joint.get('name')}': <{end} link=\"{target}\"> names no link"
                )
    return root


def _load_yourdfpy(path: Path):
    import yourdfpy

    try:
        model = yourdfpy.URDF.load(str(path), load_meshes=False, build_collision_scene_graph=False)
    except Exception as exc:  # yourdfpy raises KeyError/ValueError/... on malformed elements
        raise SimInputError(f"{path}: not a valid URDF: {type(exc).__name__}: {exc}") from None
    if model.base_link is None or not model.robot.links:
        raise SimInputError(f"{path}: URDF has no links")
    return model


def _where(path: Path, root: etree._Element, tag: str, name: str) -> str:
    """`file:line` of the element `<tag name=...>`, for error messages."""
    for el in root.iter(tag):
        if el.get("name") == name:
            return f"{path}:{el.sourceline}: {tag} '{name}'"
    return f"{path}: {tag} '{name}'"


def _cylinders(link) -> list:
    return [c for c in link.collisions if c.geometry is not None and c.geometry.cylinder is not None]


def _find_wheel_joints(path, root, model, base, overrides) -> tuple[str, str, tuple[float, float]]:
    names = [overrides.get("left_wheel_joint"), overrides.get("right_wheel_joint")]
    for name in names:
        if name is not None and name not in model.joint_map:
            raise SimInputError(f"{path}: no joint '{name}' (named as a wheel joint)")
    if None in names:
        candidates = [
            j.name for j in model.robot.joints
            if j.type in _WHEEL_JOINT_TYPES and j.child in model.link_map and _cylinders(model.link_map[j.child])
        ]
        if len(candidates) != 2:
            raise SimInputError(
                f"{path}: expected two wheel joints (<joint type=\"continuous\"> whose child link has a "
                f"<collision><cylinder>), found {len(candidates)}: {candidates}"
            )
        ys = [model.get_transform(model.joint_map[n].child, base)[1, 3] for n in candidates]
        by_y = [n for _, n in sorted(zip(ys, candidates), reverse=True)]
        names = [names[0] or by_y[0], names[1] or by_y[1]]
    left, right = names
    if left == right:
        raise SimInputError(f"{path}: left and right wheel joint are both '{left}'")
    signs = []
    for name in (left, right):
        joint = model.joint_map[name]
        if joint.type not in _WHEEL_JOINT_TYPES:
            raise SimInputError(f"{_where(path, root, 'joint', name)}: type '{joint.type}', a wheel must be continuous")
        axis = np.asarray(joint.axis if joint.axis is not None else (1.0, 0.0, 0.0), dtype=float)
        axis_base = model.get_transform(joint.child, base)[:3, :3] @ (axis / np.linalg.norm(axis))
        if abs(axis_base[1]) < _AXLE_ALIGN_MIN:
            raise SimInputError(
                f"{_where(path, root, 'joint', name)}: <axis> points along {np.round(axis_base, 3).tolist()} in "
                f"the base frame; a wheel axle must lie along the base y axis"
            )
        signs.append(1.0 if axis_base[1] > 0 else -1.0)
    y_left = model.get_transform(model.joint_map[left].child, base)[1, 3]
    y_right = model.get_transform(model.joint_map[right].child, base)[1, 3]
    if not y_left > y_right:
        raise SimInputError(f"{path}: left wheel joint '{left}' is not to the left (+y) of '{right}'")
    return left, right, (signs[0], signs[1])


def _wheel_radius(path, root, model, left: str, right: str) -> float:
    radii = []
    for name in (left, right):
        child = model.joint_map[name].child
        cyl = _cylinders(model.link_map[child])
        if not cyl:
            raise SimInputError(
                f"{_where(path, root, 'link', child)}: wheel link has no <collision><cylinder> "
                "(the wheel radius is read from it)"
            )
        r = cyl[0].geometry.cylinder.radius
        if r is None or not np.isfinite(r) or r <= 0.0:
            raise SimInputError(
                f"{_where(path, root, 'link', child)}: wheel <cylinder radius=\"{r}\"> must be a positive number"
            )
        radii.append(float(r))
    if abs(radii[0] - radii[1]) > 1e-9:
        raise SimInputError(
            f"{path}: wheel radii differ: '{left}' {radii[0]} m, '{right}' {radii[1]} m; they must be equal"
        )
    return radii[0]


def _wheel_limits(path, root, model, left: str, right: str) -> tuple[float, float]:
    speeds, torques = [], []
    for name in (left, right):
        limit = model.joint_map[name].limit
        vel = None if limit is None else limit.velocity
        eff = None if limit is None else limit.effort
        for what, value in (("velocity", vel), ("effort", eff)):
            if value is None or not np.isfinite(value) or value <= 0.0:
                raise SimInputError(
                    f"{_where(path, root, 'joint', name)}: <limit {what}=\"{value}\"> must be a positive number "
                    "(wheel speed in rad/s, motor torque in N m)"
                )
        speeds.append(float(vel))
        torques.append(float(eff))
    return min(speeds), min(torques)


def _read_limits(path: Path, overrides: dict) -> tuple[Path | None, dict[str, float]]:
    """Body limits from the sidecar YAML; overrides may stand in for it."""
    side = path.with_suffix(".yaml")
    data: dict = {}
    if side.is_file():
        try:
            data = yaml.safe_load(side.read_text()) or {}
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            line = f":{mark.line + 1}" if mark is not None else ""
            raise SimInputError(f"{side}{line}: broken YAML: {exc}") from None
        if not isinstance(data, dict):
            raise SimInputError(f"{side}: expected a mapping of {', '.join(LIMIT_KEYS)}")
        unknown = sorted(set(data) - set(LIMIT_KEYS))
        if unknown:
            raise SimInputError(f"{side}: unknown key(s) {unknown} (allowed: {', '.join(LIMIT_KEYS)})")
    limits = {}
    for key in LIMIT_KEYS:
        if key in overrides:
            limits[key] = overrides[key]
            continue
        if key not in data:
            where = side if side.is_file() else f"{side} (missing; body limits live there)"
            raise SimInputError(f"{where}: field '{key}' is missing")
        value = data[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
            raise SimInputError(f"{side}: field '{key}' must be a positive number, got {value!r}")
        limits[key] = float(value)
    return (side if side.is_file() else None), limits


def _check_values(desc: RobotDescription, path: Path, overridden: set[str]) -> None:
    for name in _POSITIVE_FIELDS:
        value = getattr(desc, name)
        ok = not isinstance(value, bool) and isinstance(value, (int, float)) and np.isfinite(value) and value > 0
        if not ok:
            src = "override" if name in overridden else "value"
            raise SimInputError(f"{path}: {src} '{name}' must be a positive number, got {value!r}")
    offset = np.asarray(desc.laser_offset, dtype=float)
    if offset.shape != (4,) or not np.all(np.isfinite(offset)):
        raise SimInputError(f"{path}: laser_offset must be 4 finite numbers (x, y, z, yaw), got {desc.laser_offset!r}")


def _total_mass(model) -> float:
    return float(sum(l.inertial.mass for l in model.robot.links if l.inertial is not None and l.inertial.mass))


def _footprint_radius(model, base: str) -> float:
    """Furthest collision point from the base origin, measured in the floor plane."""
    ring = np.linspace(0.0, 2.0 * np.pi, 32, endpoint=False)
    best = 0.0
    for link in model.robot.links:
        if not link.collisions:
            continue
        t_link = model.get_transform(link.name, base)
        for col in link.collisions:
            geo = col.geometry
            t = t_link @ (col.origin if col.origin is not None else np.eye(4))
            if geo.box is not None:
                half = 0.5 * np.asarray(geo.box.size, dtype=float)
                pts = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
            elif geo.cylinder is not None:
                r, h = geo.cylinder.radius, geo.cylinder.length
                circle = np.stack([r * np.cos(ring), r * np.sin(ring)], axis=1)
                pts = np.concatenate([np.c_[circle, np.full(32, -h / 2)], np.c_[circle, np.full(32, h / 2)]])
            elif geo.sphere is not None:
                centre = t[:2, 3]
                best = max(best, float(np.hypot(*centre) + geo.sphere.radius))
                continue
            else:  # meshes are not used by our robots; skip rather than guess
                continue
            world = (t[:3, :3] @ pts.T).T + t[:3, 3]
            best = max(best, float(np.max(np.hypot(world[:, 0], world[:, 1]))))
    return best
