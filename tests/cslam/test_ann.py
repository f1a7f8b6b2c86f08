"""ANN life cycle: training (LM and Adam), damping, model files, data sets, CSV import."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
import torch

from cslam.ann.dataset import (
    AnnDataset,
    concat_datasets,
    import_csv,
    load_dataset,
    save_dataset,
    split_by_unit_and_world,
    unit_id_of,
)
from cslam.ann.features import estimate_incidence
from cslam.ann.io import load_model_files, save_model
from cslam.ann.model import MlpConfig, build_model
from cslam.ann.train import fit, train_lm
from cslam.errors import InputError
from cslam.sensor_model import AnnSensorModel


def known_bias_m(true_m: np.ndarray, intensity: np.ndarray) -> np.ndarray:
    """Stand-in for the LDS-01 bias: nonlinear in range, with an intensity term."""
    return 0.01 + 0.02 * true_m**2 + 0.01 * np.sin(3.0 * true_m) + 0.01 * (intensity - 0.5) * true_m


def synthetic(n: int, seed: int, units: tuple[int, ...] = (0,), worlds: tuple[str, ...] = ("w0",), noise_m: float = 0.002) -> AnnDataset:
    rng = np.random.default_rng(seed)
    true_m = rng.uniform(0.12, 3.5, n)
    inten = rng.uniform(0.0, 1.0, n)
    eps = rng.normal(0.0, noise_m, n)
    raw = true_m + known_bias_m(true_m, inten) + eps
    cols = {
        "raw_m": raw,
        "intensity": inten,
        "angle_rad": rng.uniform(-np.pi, np.pi, n),
        "incidence_est_rad": np.zeros(n),
        "true_m": true_m,
        "debiased_m": true_m + eps,
        "unit_id": np.asarray(units)[rng.integers(0, len(units), n)],
        "world_id": rng.integers(0, len(worlds), n),
    }
    return AnnDataset(cols, list(worlds), profile="lds01", seed=seed, mode="rig")


def raw_mse(ds: AnnDataset) -> float:
    return float(np.mean((ds["raw_m"].astype(np.float64) - ds["true_m"]) ** 2))


def model_mse(model, cfg, ds: AnnDataset) -> float:
    config = {"profile": "lds01", "features": list(cfg.features), "hidden": list(cfg.hidden),
              "input_mean": cfg.input_mean, "input_std": cfg.input_std, "target_scale_m": cfg.target_scale_m}
    ann = AnnSensorModel(config, {k: v.detach().numpy() for k, v in model.state_dict().items()})
    corr = ds["raw_m"] + ann.correction_from_features(ds["raw_m"], ds["intensity"], ds["angle_rad"], ds["incidence_est_rad"])
    return float(np.mean((corr - ds["true_m"].astype(np.float64)) ** 2))


@pytest.fixture(scope="module")
def data() -> tuple[AnnDataset, AnnDataset]:
    return synthetic(3000, 1), synthetic(1000, 2)


@pytest.mark.parametrize("algo,kw", [("lm", {"max_epochs": 40}), ("adam", {"max_epochs": 60, "lr": 1e-2})])
def test_training_reduces_validation_error_20x(data, algo, kw) -> None:
    train, val = data
    model, cfg, res = fit(train, val, features=("raw_m", "intensity"), hidden=(8, 8), algo=algo, seed=0, **kw)
    before, after = raw_mse(val), model_mse(model, cfg, val)
    # The bias is about 0.1 m RMS; noise 2 mm: a fitted net must cut the MSE 20-fold.
    assert after < before / 20.0, (algo, before, after)
    assert res.val_mse[res.best_epoch] == min(res.val_mse)
    assert res.epochs >= 1 and res.seconds > 0


def test_training_is_seeded_and_leaves_global_rng_alone(data) -> None:
    train, val = data
    torch.manual_seed(123)
    state_before = torch.random.get_rng_state()
    m1, _, _ = fit(train, val, features=("raw_m",), hidden=(4,), algo="lm", seed=5, max_epochs=3)
    assert torch.equal(torch.random.get_rng_state(), state_before)
    m2, _, _ = fit(train, val, features=("raw_m",), hidden=(4,), algo="lm", seed=5, max_epochs=3)
    for (k, a), (_, b) in zip(m1.state_dict().items(), m2.state_dict().items()):
        assert torch.equal(a, b), k


def test_lm_damping_decreases_on_success_and_increases_on_failure(data) -> None:
    train, val = data
    cfg = MlpConfig(features=("raw_m", "intensity"), hidden=(6,))
    from cslam.ann.model import fit_normalisation
    from cslam.ann.train import dataset_tensors

    x, c = dataset_tensors(train, cfg.features)
    xv, cv = dataset_tensors(val, cfg.features)
    fit_normalisation(cfg, x, c)
    model = build_model(cfg, seed=0)
    s = cfg.target_scale_m
    # A tiny mu0 makes early steps too bold for some iterations, so failures happen too.
    res = train_lm(model, *(torch.from_numpy(a) for a in (x, c / s, xv, cv / s)), max_epochs=25, mu0=1e-6, patience=50)
    acc = np.asarray(res.accepted)
    mu = np.asarray(res.trial_mu)
    assert acc.any() and (~acc).any(), "expected both accepted and rejected steps"
    for i in range(len(acc) - 1):
        if acc[i]:
            assert mu[i + 1] == pytest.approx(mu[i] * 0.1), i
        else:
            assert mu[i + 1] == pytest.approx(mu[i] * 10.0), i
    assert res.train_mse[-1] < res.train_mse[0] / 10


def _trained(tmp_path, data, profile="lds01"):
    train, val = data
    model, cfg, _ = fit(train, val, features=("raw_m", "intensity"), hidden=(5,), algo="adam", seed=0, max_epochs=2)
    d = tmp_path / "model"
    save_model(d, model, cfg, profile=profile)
    return d, model, cfg


def test_save_load_round_trip_gives_identical_outputs(tmp_path, data) -> None:
    d, model, cfg = _trained(tmp_path, data)
    m1 = AnnSensorModel.from_dir(d, profile="lds01")
    m2 = AnnSensorModel.from_dir(d)
    rng = np.random.default_rng(0)
    scans = rng.uniform(0.12, 3.5, (4, 360)).astype(np.float32)
    inten = rng.uniform(0, 1, (4, 360)).astype(np.float32)
    np.testing.assert_array_equal(m1.correct(scans, inten), m2.correct(scans, inten))
    # numpy inference matches the torch network (float32 weights) to 1e-5 m.
    x = torch.from_numpy(np.stack([scans.ravel(), inten.ravel()], 1).astype(np.float64))
    with torch.no_grad():
        ref = scans.ravel() + model.float().double()(x).numpy() * cfg.target_scale_m
    got = m1.correct(scans, inten).ravel()
    assert np.max(np.abs(got - ref)) < 1e-5


def test_wrong_profile_refused(tmp_path, data) -> None:
    d, _, _ = _trained(tmp_path, data, profile="sick_lms")
    with pytest.raises(InputError, match=r"config\.json.*profile.*sick_lms"):
        load_model_files(d, profile="lds01")


def test_corrupt_weights_refused_with_file_named(tmp_path, data) -> None:
    d, _, _ = _trained(tmp_path, data)
    (d / "model.pt").write_bytes(b"\x00garbage" * 10)
    with pytest.raises(InputError, match=r"model\.pt: corrupt"):
        load_model_files(d)


def test_corrupt_config_refused(tmp_path, data) -> None:
    d, _, _ = _trained(tmp_path, data)
    (d / "config.json").write_text("{not json")
    with pytest.raises(InputError, match=r"config\.json: not valid JSON"):
        load_model_files(d)


class _Evil:
    def __reduce__(self):
        return (print, ("pwned",))


def test_pickle_payload_refused_not_executed(tmp_path, data, capsys) -> None:
    d, model, _ = _trained(tmp_path, data)
    state = dict(model.state_dict())
    state["evil"] = _Evil()
    torch.save(state, d / "model.pt")
    with pytest.raises(InputError, match=r"model\.pt: refused"):
        load_model_files(d)
    assert "pwned" not in capsys.readouterr().out
    # A raw pickle file (not a torch zip) is refused as well.
    (d / "model.pt").write_bytes(pickle.dumps(_Evil()))
    with pytest.raises(InputError, match=r"model\.pt"):
        load_model_files(d)
    assert "pwned" not in capsys.readouterr().out


def test_weights_not_matching_config_refused(tmp_path, data) -> None:
    d, model, _ = _trained(tmp_path, data)
    state = dict(model.state_dict())
    state["net.0.weight"] = torch.zeros(7, 2)
    torch.save(state, d / "model.pt")
    with pytest.raises(InputError, match=r"net\.0\.weight.*shape"):
        load_model_files(d)


def test_split_has_no_unit_or_world_overlap() -> None:
    ds = synthetic(5000, 3, units=tuple(unit_id_of(7, k) for k in range(8)), worlds=("lab", "loop", "rig"))
    train, val, test = split_by_unit_and_world(ds, test_units=[70003, 70006], test_worlds=["loop"], seed=1)
    assert len(train) > 0 and len(val) > 0 and len(test) > 0
    assert set(test.unit_ids) == {70003, 70006}
    assert test.world_names == ["loop"]
    for part in (train, val):
        assert not set(part.unit_ids) & set(test.unit_ids)
        assert "loop" not in part.world_names
    assert not set(train.unit_ids) & set(val.unit_ids)  # 6 training units: validation takes whole units
    # Rows mixing one held-out factor with one seen factor belong to no split.
    assert len(train) + len(val) + len(test) < len(ds)


def test_dataset_round_trip_and_concat(tmp_path) -> None:
    a = synthetic(200, 1, worlds=("lab", "rig"))
    b = synthetic(100, 2, worlds=("rig",))
    save_dataset(tmp_path / "a", a)
    back = load_dataset(tmp_path / "a")
    for c in a.columns:
        np.testing.assert_array_equal(a[c], back[c])
    both = concat_datasets([back, b])
    assert len(both) == 300 and both.worlds == ["lab", "rig"]
    assert np.all(both.row_world_names()[200:] == "rig")


def test_csv_import_and_errors_name_the_line(tmp_path) -> None:
    good = tmp_path / "calib.csv"
    good.write_text("true_m,raw_m,intensity,angle_deg\n# board at 1 m\n1.0,1.02,800,0\n2.0,0,0,90\n0.5,0.51,1500,180\n")
    ds = import_csv(good, unit_id=42)
    assert len(ds) == 2  # the raw 0.0 (no return) row is dropped
    np.testing.assert_allclose(ds["angle_rad"], [0.0, np.pi], atol=1e-6)
    assert ds.unit_ids == [42] and np.all(np.isnan(ds["debiased_m"]))
    bad = tmp_path / "bad.csv"
    bad.write_text("true_m,raw_m,intensity,angle_deg\n1.0,1.02,800,0\n1.0,abc,800,0\n")
    with pytest.raises(InputError, match=r"bad\.csv:3: field 'raw_m' is not a number"):
        import_csv(bad)
    bad.write_text("1.0,1.02,800\n")
    with pytest.raises(InputError, match=r"bad\.csv:1: expected 4 fields"):
        import_csv(bad)
    bad.write_text("1.0,1.0,1,1\n-1.0,1.02,800,0\n")
    with pytest.raises(InputError, match=r"bad\.csv:2: field 'true_m' must be > 0"):
        import_csv(bad)
    bad.write_text("1.0,nan,800,0\n")
    with pytest.raises(InputError, match=r"bad\.csv:1: field 'raw_m' is not finite"):
        import_csv(bad)


def test_incidence_estimate_of_a_flat_wall() -> None:
    # A wall x = 2 m seen from the origin: beam at bearing a has incidence |a|.
    angles = np.deg2rad(np.arange(360.0))
    with np.errstate(divide="ignore"):
        r = 2.0 / np.cos(angles)
    r = np.where((np.cos(angles) > np.cos(np.deg2rad(60))), r, 0.0)
    inc = estimate_incidence(r, angles)
    for deg in (0, 10, 30, 50):
        assert inc[deg] == pytest.approx(np.deg2rad(deg), abs=np.deg2rad(0.6)), deg
        assert inc[360 - deg if deg else 0] == pytest.approx(np.deg2rad(deg), abs=np.deg2rad(0.6))
    assert inc[180] == 0.0  # no return, no neighbours: head-on default


def test_rig_scene_geometry() -> None:
    from cslam.ann.gendata import rig_scene

    angles = np.deg2rad(np.arange(360.0))
    true_m, inc, hit = rig_scene(angles, np.array([1.0, 2.0]), np.array([0.0, np.pi / 2]), np.array([0.0, np.deg2rad(45)]))
    assert true_m[0, 0] == pytest.approx(1.0, abs=1e-9) and inc[0, 0] == pytest.approx(0.0, abs=1e-9)
    assert true_m[1, 90] == pytest.approx(2.0, abs=1e-9) and inc[1, 90] == pytest.approx(np.deg2rad(45), abs=1e-9)
    # A 0.6 m board at 1 m head-on spans atan(0.3) = 16.7 degrees each side.
    assert hit[0].sum() == 2 * 16 + 1
    assert not hit[0, 180] and true_m[0, 180] == 0.0


def test_generate_rig_is_deterministic_and_sessions_share_units() -> None:
    from cslam.ann.gendata import generate_rig

    a = generate_rig(units=2, samples=400, seed=5, progress=False)
    b = generate_rig(units=2, samples=400, seed=5, progress=False)
    c = generate_rig(units=2, samples=400, seed=5, session=1, progress=False)
    assert len(a) == 800 and a.unit_ids == [50000, 50001] and a.world_names == ["rig"]
    for col in a.columns:
        np.testing.assert_array_equal(a[col], b[col])
    assert c.unit_ids == a.unit_ids and not np.array_equal(a["true_m"], c["true_m"])
    assert np.all((a["true_m"] >= 0.12) & (a["true_m"] <= 3.5) & (a["raw_m"] > 0))
    # The systematic part (raw - debiased) grows with range, as the LDS-01's does.
    sys_err = a["raw_m"] - a["debiased_m"]
    far, near = a["true_m"] > 2.5, a["true_m"] < 0.5
    assert np.mean(sys_err[far]) > 0.03 and np.mean(np.abs(sys_err[near])) < 0.015


def test_cli_life_cycle_and_csv_error_exit(tmp_path, capsys) -> None:
    import json

    from cslam.cli import main

    assert main(["gen-data", "--mode", "rig", "--units", "3", "--samples", "600", "--seed", "4", "--no-progress", "--out", str(tmp_path / "d")]) == 0
    assert main(["train-ann", str(tmp_path / "d"), "--algo", "adam", "--hidden", "4", "--max-epochs", "2", "--no-progress",
                 "--out", str(tmp_path / "m")]) == 0
    assert (tmp_path / "m" / "learning_curve.png").is_file()
    assert main(["eval-ann", str(tmp_path / "m"), str(tmp_path / "d"), "--out", str(tmp_path / "e")]) == 0
    m = json.loads((tmp_path / "e" / "metrics.json").read_text())
    assert m["rows"] == 1800 and {"rmse_raw_m", "rmse_corrected_m", "rmse_floor_m"} <= set(m["bands"]["2-3.5m"])
    bad = tmp_path / "real.csv"
    bad.write_text("true_m,raw_m,intensity,angle_deg\n1,1.01,500,0\n1,1.01,500\n")
    assert main(["gen-data", "--import-csv", str(bad), "--out", str(tmp_path / "c")]) == 2
    assert "real.csv:3: expected 4 fields" in capsys.readouterr().err


@pytest.mark.slow
def test_route_mode_collects_rows_with_truth_and_floor() -> None:
    pytest.importorskip("pybullet")
    from cslam.ann.gendata import generate_route

    ds = generate_route(["lab"], units=2, samples=1500, seed=9, progress=False)
    assert len(ds) == 3000 and ds.world_names == ["lab"] and len(ds.unit_ids) == 2
    assert np.all(ds["raw_m"] > 0) and np.all(ds["true_m"] > 0)
    err = np.abs(ds["raw_m"] - ds["true_m"])
    assert np.median(err) < 0.05  # the sensor reads near the truth
    assert np.all(np.isfinite(ds["debiased_m"]))
