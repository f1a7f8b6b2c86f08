"""SensorModel: no-return rule, NaN mapping, batching, per-robot models, loading by name."""

from __future__ import annotations

import numpy as np
import pytest

from cslam.errors import InputError
from cslam.sensor_model import (
    DEFAULT_MODEL_DIR,
    AnnSensorModel,
    IdentitySensorModel,
    PerRobotSensorModel,
    load_sensor_model,
)


def constant_offset_model(offset_m: float) -> AnnSensorModel:
    """An ANN whose output is the constant `offset_m` (zero hidden weights)."""
    hidden = 3
    config = {"profile": "lds01", "features": ["raw_m", "intensity", "incidence_est_rad"], "hidden": [hidden],
              "input_mean": [1.0, 500.0, 0.3], "input_std": [0.5, 300.0, 0.2], "target_scale_m": 0.05}
    state = {
        "net.0.weight": np.zeros((hidden, 3)),
        "net.0.bias": np.zeros(hidden),
        "net.2.weight": np.zeros((1, hidden)),
        "net.2.bias": np.array([offset_m / 0.05]),
    }
    return AnnSensorModel(config, state)


def test_constant_model_shifts_returns_only() -> None:
    m = constant_offset_model(-0.02)
    scan = np.full(360, 2.0, dtype=np.float32)
    scan[[0, 10, 11]] = 0.0
    out = m.correct(scan, np.full(360, 800.0))
    assert out.dtype == np.float32 and out.shape == (360,)
    np.testing.assert_array_equal(out[[0, 10, 11]], 0.0)
    np.testing.assert_allclose(np.delete(out, [0, 10, 11]), 1.98, atol=1e-6)


def test_nan_inf_negative_map_to_no_return() -> None:
    for m in (IdentitySensorModel(), constant_offset_model(0.01)):
        scan = np.full(360, 1.5)
        scan[[3, 4, 5, 6]] = [np.nan, np.inf, -1.0, 0.0]
        inten = np.full(360, 700.0)
        inten[7] = np.nan  # a NaN intensity counts as 0, the range is still corrected
        out = m.correct(scan, inten)
        np.testing.assert_array_equal(out[[3, 4, 5, 6]], 0.0)
        assert np.all(np.isfinite(out))
        assert out[7] > 0


def test_corrected_return_never_becomes_no_return() -> None:
    out = constant_offset_model(-1.0).correct(np.full(360, 0.2), None)
    assert np.all(out > 0)


def test_batched_rows_match_single_scans() -> None:
    m = constant_offset_model(0.03)
    rng = np.random.default_rng(1)
    scans = rng.uniform(0.12, 3.5, (4, 360))
    scans[rng.random(scans.shape) < 0.2] = 0.0
    inten = rng.uniform(0, 3000, (4, 360))
    batch = m.correct(scans, inten)
    assert batch.shape == (4, 360)
    for k in range(4):
        np.testing.assert_array_equal(batch[k], m.correct(scans[k], inten[k]))


def test_per_robot_models_by_list_and_mapping() -> None:
    scans = np.full((3, 360), 1.0)
    models = [constant_offset_model(0.01), IdentitySensorModel(), constant_offset_model(-0.01)]
    for per in (PerRobotSensorModel(models), PerRobotSensorModel({"robot_2": models[2], "robot_0": models[0], "robot_1": models[1]})):
        out = per.correct(scans, np.zeros((3, 360)))
        np.testing.assert_allclose(out[:, 0], [1.01, 1.0, 0.99], atol=1e-6)
    with pytest.raises(ValueError, match="3 robots"):
        PerRobotSensorModel(models).correct(np.ones((2, 360)))


def test_wrong_beam_count_and_shape_rejected() -> None:
    m = constant_offset_model(0.0)
    with pytest.raises(ValueError, match="180 beams"):
        m.correct(np.ones(180))
    with pytest.raises(ValueError, match="shape"):
        m.correct(np.ones((2, 2, 360)))
    # with_angles serves another scan geometry.
    m180 = m.with_angles(np.deg2rad(np.arange(180.0)) - np.pi / 2)
    assert m180.correct(np.ones(180)).shape == (180,)


def test_load_by_name() -> None:
    assert isinstance(load_sensor_model("none"), IdentitySensorModel)
    assert isinstance(load_sensor_model(None), IdentitySensorModel)
    with pytest.raises(InputError, match="no such sensor model"):
        load_sensor_model("/nonexistent/model")
    per = load_sensor_model(["none", "identity"])
    assert isinstance(per, PerRobotSensorModel) and len(per.models) == 2


@pytest.mark.skipif(not (DEFAULT_MODEL_DIR / "model.pt").is_file(), reason="default model not built yet")
def test_default_model_removes_most_of_the_nominal_bias_on_a_wall() -> None:
    from sim.noise import SensorUnit, load_profile  # pure numpy: the noise model, no pybullet

    m = load_sensor_model("default", profile="lds01")
    assert isinstance(m, AnnSensorModel) and m.profile == "lds01"
    unit = SensorUnit.nominal(load_profile("lds01"))
    angles = np.deg2rad(np.arange(360.0))
    cos = np.cos(angles)
    for wall_m in (1.0, 2.0, 3.0):
        # A mid-grey wall x = wall_m in front; beams within +/-8 degrees hit it.
        hit = cos > np.cos(np.deg2rad(8.0))
        true_m = np.where(hit, wall_m / np.where(hit, cos, 1.0), 0.0)
        inc = np.where(hit, np.abs(np.arctan2(np.sin(angles), cos)), 0.0)
        bias = unit.bias_m(true_m, 0.5, inc)
        raw = np.where(hit, true_m + bias, 0.0)
        inten = np.where(hit, unit.intensity_mean(np.where(hit, true_m, 1.0), 0.5, inc), 0.0)
        out = m.correct(raw, inten)
        # The nominal unit reads about +7 cm at 3 m: at least 3/4 of the bias must go.
        err = np.abs(out[hit] - true_m[hit])
        assert np.max(err) < 0.25 * np.max(np.abs(bias[hit])) + 0.002, (wall_m, np.max(err), np.max(bias[hit]))
        np.testing.assert_array_equal(out[~hit], 0.0)


@pytest.mark.parametrize("features", [["raw_m"], ["raw_m", "intensity", "incidence_est_rad"], ["raw_m", "angle", "intensity", "incidence_est_rad"]])
def test_scan_path_matches_per_row_features(features) -> None:
    """correct() on a scan equals the per-row path on the data set's features (run-time = training features)."""
    from cslam.ann.features import estimate_incidence, n_columns

    rng = np.random.default_rng(3)
    k, h = n_columns(features), 6
    config = {"profile": "lds01", "features": features, "hidden": [h, 4],
              "input_mean": list(rng.normal(0, 1, k)), "input_std": list(rng.uniform(0.5, 2, k)), "target_scale_m": 0.03}
    state = {"net.0.weight": rng.normal(0, 1, (h, k)), "net.0.bias": rng.normal(0, 1, h),
             "net.2.weight": rng.normal(0, 1, (4, h)), "net.2.bias": rng.normal(0, 1, 4),
             "net.4.weight": rng.normal(0, 1, (1, 4)), "net.4.bias": rng.normal(0, 1, 1)}
    m = AnnSensorModel(config, state)
    angles = np.deg2rad(np.arange(360.0))
    scans = rng.uniform(0.12, 3.5, (2, 360))
    scans[rng.random(scans.shape) < 0.15] = 0.0
    inten = rng.uniform(0.0, 3.0, (2, 360))
    out = m.correct(scans, inten)
    inc = estimate_incidence(scans, angles)
    ref = scans + m.correction_from_features(scans, inten, np.broadcast_to(angles, scans.shape), inc)
    ok = scans > 0
    np.testing.assert_allclose(out[ok], ref[ok], atol=2e-5)
    np.testing.assert_array_equal(out[~ok], 0.0)
