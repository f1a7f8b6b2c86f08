"""Metrics: a perfect map scores zero, a shifted map scores its shift."""

import numpy as np
import pytest

from cslam.maps import OccupancyMap
from cslam import metrics

RES = 0.05


def _room(n=100):
    """Truth raster: a 5 x 5 m square room, walls one cell thick, at 0.05 m."""
    occ = np.zeros((n, n), dtype=bool)
    occ[10, 10:90] = occ[89, 10:90] = True
    occ[10:90, 10] = occ[10:90, 89] = True
    return occ


def _perfect_map(occ):
    lo = np.where(occ, 2.0, -2.0).astype(np.float32)
    return OccupancyMap(lo, RES, (0.0, 0.0))


def test_perfect_map_scores_zero_error_and_iou_one():
    occ = _room()
    m = metrics.map_error(_perfect_map(occ), np.zeros(3), occ, (0.0, 0.0), RES)
    assert m["map_err_mean_m"] == 0.0
    assert m["map_completeness_mean_m"] == 0.0
    assert m["iou_occupied"] == pytest.approx(1.0)
    assert m["iou_free"] == pytest.approx(1.0)
    assert m["ssim"] > 0.99
    assert m["map_frac_near_wall"] == 1.0


def test_map_shifted_by_10cm_scores_about_10cm():
    occ = np.zeros((100, 100), dtype=bool)
    for ix in (20, 50, 80):  # vertical walls only, so a shift in x is a distance of 0.10 m
        occ[5:95, ix] = True
    est = _perfect_map(occ)
    m = metrics.map_error(est, np.array([0.10, 0.0, 0.0]), occ, (0.0, 0.0), RES)
    assert m["map_err_mean_m"] == pytest.approx(0.10, abs=0.005)
    assert m["map_completeness_mean_m"] == pytest.approx(0.10, abs=0.005)
    assert m["map_frac_near_wall"] == 1.0  # 0.10 m is within the "near" bound
    m2 = metrics.map_error(est, np.array([0.20, 0.0, 0.0]), occ, (0.0, 0.0), RES)
    assert m2["map_err_mean_m"] == pytest.approx(0.20, abs=0.005)
    assert m2["map_frac_near_wall"] == 0.0


def test_rotated_frame_is_undone_by_its_pose():
    occ = _room()
    est = _perfect_map(occ)
    # Express the map in a frame rotated by 90 deg about the world origin; the pose undoes it.
    pose = np.array([0.0, 5.0, -np.pi / 2])
    lo_rot = np.rot90(est.log_odds, k=1)  # map frame: world rotated by +90 deg
    est_rot = OccupancyMap(lo_rot.copy(), RES, (0.0, 0.0))
    m = metrics.map_error(est_rot, pose, occ, (0.0, 0.0), RES)
    assert m["map_err_mean_m"] < 0.01


def test_ate_of_exact_trajectory_is_zero_and_offset_is_measured():
    t = np.linspace(0, 2 * np.pi, 50)
    true = np.stack([np.cos(t), np.sin(t), metrics.wrap_angle(t + np.pi / 2)], axis=1)
    start = true[0]
    est = metrics.compose(np.broadcast_to(metrics.inverse(start), true.shape), true)
    assert metrics.ate_rmse(est, true, start)["ate_rmse_m"] == pytest.approx(0.0, abs=1e-12)
    # Start-pose alignment from the first estimate absorbs nothing of a later drift:
    drift = est.copy()
    drift[25:, 1] += 0.2
    assert metrics.ate_rmse(drift, true, start)["ate_rmse_m"] == pytest.approx(np.sqrt(25 / 50) * 0.2, rel=1e-6)
    r = metrics.rpe(est, true)
    assert r["rpe_trans_rmse_m"] == pytest.approx(0.0, abs=1e-12)


def test_loop_closed_rule():
    assert metrics.loop_closed(0.05, 2.0, 0.97)
    assert not metrics.loop_closed(0.11, 2.0, 0.97)
    assert not metrics.loop_closed(0.05, 3.5, 0.97)
    assert not metrics.loop_closed(0.05, 1.0, 0.90)
    assert not metrics.loop_closed(float("nan"), 1.0, 0.99)


def test_transform_error():
    e = metrics.transform_error(np.array([1.0, 2.0, 0.1]), np.array([1.03, 2.04, 0.1 + np.deg2rad(2)]))
    assert e["trans_err_m"] == pytest.approx(0.05, abs=1e-3)
    assert e["rot_err_deg"] == pytest.approx(2.0, abs=1e-9)


def test_merge_errors_counts_accepted_robots_off_the_truth():
    # robot_1 starts 2 m east of robot_0, turned 90 deg; robot_2 1 m north
    starts = {"robot_0": np.array([1.0, 1.0, 0.0]), "robot_1": np.array([3.0, 1.0, np.pi / 2]),
              "robot_2": np.array([1.0, 2.0, 0.0]), "robot_3": np.array([5.0, 5.0, 0.0])}
    places = [("robot_0", 0.0, 0.0, 0.0, True),
              ("robot_1", 2.02, 0.0, np.pi / 2 + np.deg2rad(0.5), True),  # 2 cm, 0.5 deg off: a true merge
              ("robot_2", 0.0, 1.0, np.pi, True),  # the half-turn alias: false
              ("robot_3", 9.0, 9.0, 0.0, False)]  # not accepted: not counted
    e = metrics.merge_errors(places, starts)
    assert e["n_accepted"] == 2 and e["n_false"] == 1
    assert e["max_rot_err_deg"] == pytest.approx(180.0)
    assert metrics.merge_errors(places[:2], starts)["n_false"] == 0
    assert metrics.merge_errors(places[:2], starts)["max_trans_err_m"] == pytest.approx(0.02, abs=1e-9)
    # the rule's bounds: 0.24 m is a true merge, 0.26 m a false one
    for dx, false in ((2.24, 0), (2.26, 1)):
        assert metrics.merge_errors([places[0], ("robot_1", dx, 0.0, np.pi / 2, True)], starts)["n_false"] == false
    none = metrics.merge_errors([places[0], places[3]], starts)
    assert none["n_accepted"] == 0 and none["n_false"] == 0 and none["max_trans_err_m"] is None


def _wall_face_at(x_face: float):
    """Signed distance to the face of a solid wall filling x >= x_face (negative inside)."""
    return lambda xy: x_face - np.asarray(xy)[:, 0]


def _column_map(ix: int) -> OccupancyMap:
    lo = np.full((40, 40), -2.0, np.float32)
    lo[:, ix] = 2.0
    return OccupancyMap(lo, RES, (0.0, 0.0))


def test_surface_error_measures_cells_against_the_exact_face():
    # the face lies on the border x = 1.00 m between cells 19 and 20: the cell
    # before it (centre 0.975 m) and the one behind it (1.025 m) are both 0.025 m
    # off, and the signed offset says which side the wall was drawn on
    face = _wall_face_at(1.0)
    before = metrics.surface_error(_column_map(19), np.zeros(3), face)
    behind = metrics.surface_error(_column_map(20), np.zeros(3), face)
    assert before["map_surf_err_mean_m"] == pytest.approx(0.025)
    assert behind["map_surf_err_mean_m"] == pytest.approx(0.025)
    assert before["map_wall_offset_m"] == pytest.approx(-0.025)  # drawn short
    assert behind["map_wall_offset_m"] == pytest.approx(0.025)  # drawn long
    assert before["map_surf_frac_near"] == behind["map_surf_frac_near"] == 1.0


def test_surface_error_of_a_map_shifted_by_10cm_is_about_10cm():
    face = _wall_face_at(0.975)  # through cell 19's centre: that map scores 0
    assert metrics.surface_error(_column_map(19), np.zeros(3), face)["map_surf_err_mean_m"] == pytest.approx(0.0, abs=1e-12)
    shifted = metrics.surface_error(_column_map(19), np.array([0.10, 0.0, 0.0]), face)
    assert shifted["map_surf_err_mean_m"] == pytest.approx(0.10)
    assert shifted["map_surf_err_p95_m"] == pytest.approx(0.10)
    # 0.20 m off every cell is beyond near_m (0.10 m): none is a wall drawn off, so no offset
    far = metrics.surface_error(_column_map(19), np.array([0.2, 0.0, 0.0]), face)
    assert np.isnan(far["map_wall_offset_m"]) and far["map_surf_frac_near"] == 0.0


def test_surface_error_of_an_empty_map_is_nan():
    empty = OccupancyMap(np.full((10, 10), -2.0, np.float32), RES, (0.0, 0.0))
    out = metrics.surface_error(empty, np.zeros(3), _wall_face_at(0.0))
    assert all(np.isnan(v) for v in out.values())


def test_trajectory_scale_recovers_a_scaled_turned_shifted_path():
    rng = np.random.default_rng(0)
    true_xy = np.cumsum(rng.normal(0.0, 0.1, (200, 2)), axis=0)
    yaw = 2.3
    rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    for s in (0.97, 1.0, 1.02):
        est_xy = s * true_xy @ rot.T + np.array([4.0, -1.5])
        assert metrics.trajectory_scale(est_xy, true_xy) == pytest.approx(s, rel=1e-9)
    # small noise on the estimate barely moves it
    noisy = 1.01 * true_xy + rng.normal(0.0, 0.01, true_xy.shape)
    assert metrics.trajectory_scale(noisy, true_xy) == pytest.approx(1.01, abs=2e-3)
    # a mirrored estimate is not a motion of the truth: its scale is not that of the mirror
    mirrored = true_xy * np.array([1.0, -1.0])
    assert metrics.trajectory_scale(mirrored, true_xy) < 0.99


def test_trajectory_scale_of_too_short_or_still_paths_is_nan_and_bad_shapes_raise():
    assert np.isnan(metrics.trajectory_scale(np.zeros((2, 2)), np.zeros((2, 2))))
    assert np.isnan(metrics.trajectory_scale(np.ones((5, 2)), np.ones((5, 2))))
    with pytest.raises(ValueError, match="trajectory_scale"):
        metrics.trajectory_scale(np.zeros((5, 2)), np.zeros((4, 2)))
