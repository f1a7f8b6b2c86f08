"""sim.urdf: the robot description is read from the URDF file, bad files refused."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from sim.errors import SimInputError
from sim.paths import ROBOTS_URDF_DIR
from sim.urdf import RobotDescription, load_robot_description

BURGER = ROBOTS_URDF_DIR / "turtlebot3_burger.urdf"


def copy_model(tmp_path: Path, name: str = "turtlebot3_burger", stem: str = "robot") -> Path:
    """Copy a model and its limits sidecar into tmp_path; return the URDF path."""
    urdf = tmp_path / f"{stem}.urdf"
    shutil.copy(ROBOTS_URDF_DIR / f"{name}.urdf", urdf)
    shutil.copy(ROBOTS_URDF_DIR / f"{name}.yaml", tmp_path / f"{stem}.yaml")
    return urdf


def edit(path: Path, old: str, new: str, count: int | None = None) -> None:
    text = path.read_text()
    n = text.count(old)
    assert n >= 1, f"{old!r} not in {path}"
    if count is not None:
        assert n == count, f"{old!r} found {n} times, expected {count}"
    path.write_text(text.replace(old, new))


def test_burger_description_matches_the_model():
    d = load_robot_description("turtlebot3_burger")
    assert isinstance(d, RobotDescription)
    assert d.urdf_path == BURGER.resolve()
    assert d.name == "turtlebot3_burger"
    assert d.wheel_radius_m == pytest.approx(0.033, abs=1e-12)
    assert d.wheel_separation_m == pytest.approx(0.160, abs=1e-12)
    assert (d.left_wheel_joint, d.right_wheel_joint) == ("wheel_left_joint", "wheel_right_joint")
    assert d.laser_link == "base_scan"
    assert d.laser_offset == pytest.approx((-0.032, 0.0, 0.180, 0.0), abs=1e-9)
    assert d.mass_kg == pytest.approx(1.0, abs=0.05)
    assert (d.v_max_mps, d.w_max_radps) == (0.22, 2.84)
    assert d.a_max_mps2 > 0 and d.alpha_max_radps2 > 0
    assert d.wheel_speed_max_radps == 7.0 and d.wheel_torque_max_nm == 1.5
    assert d.wheel_axis_signs == (1.0, 1.0)
    # The chassis corner (-0.101, +-0.065) is the furthest point in the floor plane.
    assert d.footprint_radius_m == pytest.approx(np.hypot(0.101, 0.065), abs=1e-6)


def test_waffle_is_a_different_robot():
    d = load_robot_description("turtlebot3_waffle")
    assert d.wheel_separation_m == pytest.approx(0.287, abs=1e-12)
    assert d.wheel_radius_m == pytest.approx(0.033, abs=1e-12)
    assert 0.12 <= d.laser_offset[2] <= 0.13
    assert (d.v_max_mps, d.w_max_radps) == (0.26, 1.82)
    assert d.mass_kg > load_robot_description("turtlebot3_burger").mass_kg


def test_parameters_follow_an_edited_copy_of_the_file(tmp_path):
    urdf = copy_model(tmp_path)
    edit(urdf, '<cylinder radius="0.033" length="0.018"/>', '<cylinder radius="0.041" length="0.018"/>', count=4)
    edit(urdf, 'xyz="0 0.080 0"', 'xyz="0 0.110 0"', count=1)
    edit(urdf, 'xyz="0 -0.080 0"', 'xyz="0 -0.110 0"', count=1)
    edit(urdf, 'xyz="-0.032 0 0.147" rpy="0 0 0"', 'xyz="-0.050 0.010 0.120" rpy="0 0 0.3"', count=1)
    edit(urdf, 'velocity="7.0"', 'velocity="5.5"', count=2)
    edit(tmp_path / "robot.yaml", "v_max_mps: 0.22", "v_max_mps: 0.15")
    d = load_robot_description(urdf)
    assert d.urdf_path == urdf.resolve()
    assert d.wheel_radius_m == pytest.approx(0.041, abs=1e-12)
    assert d.wheel_separation_m == pytest.approx(0.220, abs=1e-12)
    assert d.laser_offset == pytest.approx((-0.050, 0.010, 0.033 + 0.120, 0.3), abs=1e-9)
    assert d.wheel_speed_max_radps == 5.5
    assert d.v_max_mps == 0.15


def test_wheel_joints_found_by_geometry_not_by_name(tmp_path):
    urdf = copy_model(tmp_path)
    edit(urdf, "wheel_left_joint", "axle_a")
    edit(urdf, "wheel_right_joint", "axle_b")
    d = load_robot_description(urdf)
    assert (d.left_wheel_joint, d.right_wheel_joint) == ("axle_a", "axle_b")


def test_reversed_wheel_axis_gives_a_negative_sign(tmp_path):
    urdf = copy_model(tmp_path)
    edit(urdf, 'xyz="0 -0.080 0" rpy="-1.5707963267948966 0 0"', 'xyz="0 -0.080 0" rpy="1.5707963267948966 0 0"')
    d = load_robot_description(urdf)
    assert d.wheel_axis_signs == (1.0, -1.0)


def test_overrides_replace_fields():
    d = load_robot_description("turtlebot3_burger", v_max_mps=0.1, a_max_mps2=0.3)
    assert (d.v_max_mps, d.a_max_mps2, d.w_max_radps) == (0.1, 0.3, 2.84)


@pytest.mark.parametrize("overrides, pattern", [
    ({"wheel_radius": 0.05}, r"unknown robot override.*wheel_radius"),
    ({"urdf_path": "x.urdf"}, r"unknown robot override.*urdf_path"),
    ({"v_max_mps": -0.1}, r"override 'v_max_mps' must be a positive number"),
    ({"w_max_radps": float("nan")}, r"override 'w_max_radps' must be a positive number"),
    ({"laser_link": "lidar"}, r"no link 'lidar'"),
    ({"left_wheel_joint": "nope"}, r"no joint 'nope'"),
])
def test_bad_overrides_are_refused(overrides, pattern):
    with pytest.raises(SimInputError, match=pattern) as info:
        load_robot_description("turtlebot3_burger", **overrides)
    assert "turtlebot3_burger.urdf" in str(info.value)


def test_missing_file_names_the_file(tmp_path):
    with pytest.raises(SimInputError, match=r"no_such_bot\.urdf: no such robot description file"):
        load_robot_description("no_such_bot")
    with pytest.raises(SimInputError, match=re.escape(str(tmp_path / "gone.urdf"))):
        load_robot_description(tmp_path / "gone.urdf")


def test_broken_xml_names_file_and_line(tmp_path):
    urdf = copy_model(tmp_path)
    edit(urdf, '<joint name="wheel_right_joint" type="continuous">', '<joint name="wheel_right_joint" type="continuous"', count=1)
    with pytest.raises(SimInputError, match=re.escape(str(urdf.resolve())) + r":\d+: broken XML"):
        load_robot_description(urdf)


def test_joint_to_a_missing_link_is_refused(tmp_path):
    urdf = copy_model(tmp_path)
    edit(urdf, '<child link="caster_back_link"/>', '<child link="ghost"/>', count=1)
    with pytest.raises(SimInputError, match=r"robot\.urdf:\d+: joint 'caster_back_joint': <child link=\"ghost\"> names no link"):
        load_robot_description(urdf)


def test_missing_wheel_joint_is_refused(tmp_path):
    urdf = copy_model(tmp_path)
    edit(urdf, '<joint name="wheel_right_joint" type="continuous">', '<joint name="wheel_right_joint" type="fixed">')
    with pytest.raises(SimInputError, match=r"robot\.urdf: expected two wheel joints.*found 1: \['wheel_left_joint'\]"):
        load_robot_description(urdf)


@pytest.mark.parametrize("radius", ["0.0", "-0.033"])
def test_non_positive_wheel_radius_is_refused(tmp_path, radius):
    urdf = copy_model(tmp_path)
    edit(urdf, '<cylinder radius="0.033" length="0.018"/>', f'<cylinder radius="{radius}" length="0.018"/>')
    with pytest.raises(SimInputError, match=r"robot\.urdf:\d+: link 'wheel_left_link': wheel <cylinder radius=.*positive"):
        load_robot_description(urdf)


def test_unequal_wheel_radii_are_refused(tmp_path):
    urdf = copy_model(tmp_path)
    text = urdf.read_text()
    right = text.index('<link name="wheel_right_link">')
    text = text[:right] + text[right:].replace('radius="0.033"', 'radius="0.030"')
    urdf.write_text(text)
    with pytest.raises(SimInputError, match=r"wheel radii differ.*0\.033.*0\.03 m"):
        load_robot_description(urdf)


def test_wheel_axle_not_lateral_is_refused(tmp_path):
    urdf = copy_model(tmp_path)
    edit(urdf, 'xyz="0 0.080 0" rpy="-1.5707963267948966 0 0"', 'xyz="0 0.080 0" rpy="0 0 0"')
    with pytest.raises(SimInputError, match=r"joint 'wheel_left_joint': <axis> points along .* base y axis"):
        load_robot_description(urdf)


def test_off_centre_base_frame_is_refused(tmp_path):
    urdf = copy_model(tmp_path)
    edit(urdf, '<origin xyz="0 0 0.033" rpy="0 0 0"/>', '<origin xyz="0.05 0 0.033" rpy="0 0 0"/>', count=1)
    with pytest.raises(SimInputError, match=r"link 'base_footprint': the wheel axle midpoint is at x=0\.0500"):
        load_robot_description(urdf)


def test_missing_wheel_speed_limit_is_refused(tmp_path):
    urdf = copy_model(tmp_path)
    edit(urdf, '<limit effort="1.5" velocity="7.0"/>', "", count=2)
    with pytest.raises(SimInputError, match=r"joint 'wheel_left_joint': <limit velocity=\"None\">"):
        load_robot_description(urdf)


def test_missing_laser_link_is_refused(tmp_path):
    urdf = copy_model(tmp_path)
    edit(urdf, "base_scan", "lidar_frame")
    with pytest.raises(SimInputError, match=r"robot\.urdf: no link 'base_scan'"):
        load_robot_description(urdf)
    assert load_robot_description(urdf, laser_link="lidar_frame").laser_offset[2] == pytest.approx(0.18)


def test_missing_limits_sidecar_is_refused_unless_overridden(tmp_path):
    urdf = copy_model(tmp_path)
    (tmp_path / "robot.yaml").unlink()
    with pytest.raises(SimInputError, match=r"robot\.yaml \(missing; body limits live there\): field 'v_max_mps'"):
        load_robot_description(urdf)
    d = load_robot_description(urdf, v_max_mps=0.2, w_max_radps=2.0, a_max_mps2=1.0, alpha_max_radps2=2.0)
    assert d.limits_path is None and d.v_max_mps == 0.2


@pytest.mark.parametrize("text, pattern", [
    ("v_max_mps: fast\nw_max_radps: 2.84\na_max_mps2: 1.0\nalpha_max_radps2: 3.2\n",
     r"robot\.yaml: field 'v_max_mps' must be a positive number, got 'fast'"),
    ("v_max_mps: 0.22\nw_max_radps: 2.84\na_max_mps2: 1.0\n", r"robot\.yaml: field 'alpha_max_radps2' is missing"),
    ("v_max_mps: 0.22\nw_max_radps: 2.84\na_max_mps2: 1.0\nalpha_max_radps2: 3.2\nturbo: 1\n",
     r"robot\.yaml: unknown key\(s\) \['turbo'\]"),
    ("v_max_mps: [0.22\n", r"robot\.yaml:\d+: broken YAML"),
])
def test_bad_limits_sidecar_is_refused(tmp_path, text, pattern):
    urdf = copy_model(tmp_path)
    (tmp_path / "robot.yaml").write_text(text)
    with pytest.raises(SimInputError, match=pattern):
        load_robot_description(urdf)


def test_errors_are_value_errors(tmp_path):
    with pytest.raises(ValueError):
        load_robot_description(tmp_path / "none.urdf")
