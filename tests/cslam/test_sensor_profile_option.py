"""`cslam run --sensor`: the lds01_worst profile and the per-profile shipped model."""

import argparse

import numpy as np
import pytest

from cslam.commands import run as run_cmd
from cslam.errors import InputError
from cslam.runner import default_model_for_sensor
from cslam.sensor_model import DEFAULT_MODEL_DIR, load_sensor_model
from sim.noise import SensorUnit, envelope, load_profile


def test_default_model_follows_the_sensor_profile():
    assert default_model_for_sensor("default", "lds01") == "default"
    worst = default_model_for_sensor("default", "lds01_worst")
    assert worst == str(DEFAULT_MODEL_DIR.parent / "lds01_worst_default")
    assert load_sensor_model(worst).profile == "lds01_worst"
    assert default_model_for_sensor("none", "lds01_worst") == "none"
    assert default_model_for_sensor("/some/dir", "lds01_worst") == "/some/dir"
    with pytest.raises(InputError, match="no_such_profile"):
        default_model_for_sensor("default", "no_such_profile")


def test_worst_profile_uses_most_of_the_band_and_never_leaves_it():
    prof = load_profile("lds01_worst")
    assert prof.name == "lds01_worst"
    d = np.linspace(prof.min_range_m, prof.max_range_m, 120)
    rng = np.random.default_rng(7)
    worst = max(float(np.nanmax(envelope(SensorUnit.draw(prof, rng), d)[0] / prof.accuracy_band_m(d)))
                for _ in range(100))
    assert 0.85 < worst < 1.0
    nominal = SensorUnit.nominal(prof)
    for dist, lo in ((1.0, 0.6), (2.0, 0.75), (3.0, 0.75)):
        share = float(nominal.bias_m(dist, 0.5, 0.0)) / float(prof.accuracy_band_m(dist))
        assert lo < share < 1.0, (dist, share)


def test_run_command_takes_a_sensor_option():
    p = argparse.ArgumentParser()
    run_cmd.add_arguments(p)
    assert p.parse_args(["--sensor", "lds01_worst"]).sensor == "lds01_worst"
    assert p.parse_args([]).sensor is None


def test_run_refuses_a_model_trained_for_another_sensor_profile():
    from cslam.runner import RunConfig, simulate

    cfg = RunConfig(world="lab", robots=1, steps=2, kinematic=True, ann=str(DEFAULT_MODEL_DIR),
                    env_cfg={"sensor": "lds01_worst"})
    with pytest.raises(InputError, match="field 'profile' is 'lds01'"):
        simulate(cfg, progress=False)
