"""The LDS-01 error model: datasheet bands, shape of the bias, units, dropouts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.errors import SimInputError
from sim.noise import SensorUnit, envelope, load_profile, measure_many, noise_free_measure

PROFILE = load_profile("lds01")
N_SAMPLES = 20_000


def _unit(seed: int) -> SensorUnit:
    return SensorUnit.draw(PROFILE, np.random.default_rng(seed))


def test_profile_has_the_datasheet_geometry():
    assert PROFILE.n_beams == 360
    assert PROFILE.angle_min_rad == 0.0
    assert PROFILE.angle_increment_rad == pytest.approx(math.radians(1.0))
    assert (PROFILE.min_range_m, PROFILE.max_range_m) == (0.12, 3.5)
    assert PROFILE.turn_period_s == 0.2
    assert PROFILE.quantum_m == 0.001
    assert PROFILE.full_turn
    assert PROFILE.accuracy_band_m(0.3) == pytest.approx(0.015)
    assert PROFILE.accuracy_band_m(3.0) == pytest.approx(0.15)
    assert PROFILE.precision_band_m(2.0) == pytest.approx(0.07)


@pytest.mark.parametrize(
    "edit, field",
    [
        (("n_beams: 360", "n_beams: many"), "n_beams"),
        (("  std_floor_m: 0.0015", "  std_floor_m: -1"), "noise.std_floor_m"),
        (("  prob: 0.3", "  prob: 0.3\n  colour: red"), "mixed_pixel.colour"),
        (("  offset_m: {mean: 0.002, std: 0.001}", "  offset_m: 0.002"), "bias.offset_m"),
        (("turn_period_s: 0.2", "# gone"), "turn_period_s"),
    ],
)
def test_bad_profile_error_names_file_and_field(tmp_path, edit, field):
    text = PROFILE.source.read_text()
    assert edit[0] in text
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace(edit[0], edit[1]))
    with pytest.raises(SimInputError) as err:
        load_profile(bad)
    assert str(bad) in str(err.value) and field in str(err.value)


def test_missing_profile_is_a_clear_error():
    with pytest.raises(SimInputError, match="no_such_sensor.yaml"):
        load_profile("no_such_sensor")


# Distances inside each datasheet band; reflectivities that return there.
@pytest.mark.parametrize("unit_seed", [0, 1])
@pytest.mark.parametrize("d, rho", [(0.15, 0.2), (0.3, 0.9), (0.45, 0.5), (0.7, 0.5), (1.5, 0.2),
                                    (2.5, 0.9), (3.2, 0.5)])
def test_sampled_bias_and_std_match_the_model_and_the_datasheet(unit_seed, d, rho):
    unit = _unit(unit_seed)
    theta = math.radians(20.0)
    m = unit.measure(np.full(N_SAMPLES, d), rho, theta, rng=np.random.default_rng(100 + unit_seed))
    r = m.ranges_m[m.ranges_m > 0].astype(np.float64)
    assert r.size > 0.9 * N_SAMPLES
    err = r - d
    bias_model, std_model = float(unit.bias_m(d, rho, theta)), float(unit.std_m(d, rho, theta))
    tol = 4.0 * std_model / math.sqrt(r.size) + 0.0003  # sampling error + quantisation
    assert abs(err.mean() - bias_model) < tol
    assert err.std() == pytest.approx(math.hypot(std_model, 0.001 / math.sqrt(12)), rel=0.04)
    assert abs(err.mean()) <= float(PROFILE.accuracy_band_m(d))
    assert 2.0 * err.std() <= float(PROFILE.precision_band_m(d))


def test_every_drawable_unit_stays_inside_the_datasheet_bands():
    d = np.linspace(PROFILE.min_range_m, PROFILE.max_range_m, 120)
    rng = np.random.default_rng(7)
    worst_bias, worst_std = 0.0, 0.0
    for _ in range(300):
        max_bias, max_std = envelope(SensorUnit.draw(PROFILE, rng), d)
        worst_bias = max(worst_bias, np.nanmax(max_bias / PROFILE.accuracy_band_m(d)))
        worst_std = max(worst_std, np.nanmax(2.0 * max_std / PROFILE.precision_band_m(d)))
    assert 0.5 < worst_bias < 1.0  # uses most of the band, never leaves it
    assert 0.5 < worst_std < 1.0


def test_default_bias_is_several_cm_at_3m_and_within_5_percent():
    nominal = SensorUnit.nominal(PROFILE)
    b3 = float(nominal.bias_m(3.0, 0.5, 0.0))
    assert 0.03 < b3 < 0.05 * 3.0
    for seed in range(20):
        assert 0.03 < float(_unit(seed).bias_m(3.0, 0.5, 0.0)) < 0.15


@pytest.mark.parametrize("seed", [None, 0, 1, 2])
def test_bias_is_nonlinear_in_distance(seed):
    unit = SensorUnit.nominal(PROFILE) if seed is None else _unit(seed)
    d = np.linspace(0.12, 3.5, 200)
    b = unit.bias_m(d, 0.5, 0.0)
    design = np.stack([d, np.ones_like(d)], axis=1)
    coef, *_ = np.linalg.lstsq(design, b, rcond=None)
    assert np.abs(design @ coef - b).max() > 0.008  # no line within 8 mm
    # not a pure scale factor either: b/d varies by more than a factor 2
    ratio = b[d > 0.5] / d[d > 0.5]
    assert ratio.max() > 2.0 * ratio.min()


def test_bias_grows_with_incidence_and_depends_on_reflectivity():
    unit = _unit(3)
    theta = np.radians(np.linspace(0.0, 75.0, 16))
    for d in (0.5, 1.0, 2.0, 3.0):
        b = unit.bias_m(d, 0.5, theta)
        assert np.all(np.diff(b) > 0.0)
    assert float(unit.bias_m(3.0, 0.5, math.radians(60)) - unit.bias_m(3.0, 0.5, 0.0)) > 0.01
    dark, bright = float(unit.bias_m(2.0, 0.1, 0.0)), float(unit.bias_m(2.0, 0.9, 0.0))
    assert dark - bright > 0.005


def test_noise_is_heteroscedastic():
    unit = SensorUnit.nominal(PROFILE)
    assert float(unit.std_m(3.0, 0.5, 0.0)) > 5.0 * float(unit.std_m(0.5, 0.5, 0.0))
    assert float(unit.std_m(2.0, 0.1, 0.0)) > float(unit.std_m(2.0, 0.9, 0.0))
    assert float(unit.std_m(2.0, 0.5, 1.0)) > float(unit.std_m(2.0, 0.5, 0.0))


def test_two_units_differ_and_one_seed_gives_one_unit():
    a, b, a_again = _unit(11), _unit(12), _unit(11)
    assert a == a_again
    d = np.linspace(0.5, 3.5, 50)
    assert np.abs(a.bias_m(d, 0.5, 0.0) - b.bias_m(d, 0.5, 0.0)).max() > 0.005
    scan = np.linspace(0.3, 3.0, 360)
    m1 = a.measure(scan, 0.5, 0.2, rng=np.random.default_rng(5))
    m2 = a_again.measure(scan, 0.5, 0.2, rng=np.random.default_rng(5))
    np.testing.assert_array_equal(m1.ranges_m, m2.ranges_m)
    np.testing.assert_array_equal(m1.intensity, m2.intensity)


def test_ranges_are_quantised_to_1mm_and_debiased_removes_exactly_the_bias():
    unit = _unit(4)
    d = np.random.default_rng(0).uniform(0.2, 3.3, 5000)
    m = unit.measure(d, 0.6, 0.3, rng=np.random.default_rng(1))
    ok = m.ranges_m > 0
    assert ok.mean() > 0.95
    mm = m.ranges_m[ok].astype(np.float64) * 1000.0
    assert np.abs(mm - np.round(mm)).max() < 2e-3
    assert m.ranges_m.dtype == np.float32 and m.debiased_m.dtype == np.float32
    diff = (m.ranges_m - m.debiased_m)[ok & ~m.mixed]
    expect = unit.bias_m(d, 0.6, 0.3)[ok & ~m.mixed]
    assert np.abs(diff - expect).max() < 0.0011
    np.testing.assert_array_equal(m.debiased_m[~ok], 0.0)


def test_dropouts_read_zero():
    unit = _unit(5)
    rng = np.random.default_rng(2)
    n = 20_000
    beyond = unit.measure(np.full(n, 3.8), 1.0, 0.0, rng=rng)
    too_near = unit.measure(np.full(n, 0.08), 1.0, 0.0, rng=rng)
    dark_far = unit.measure(np.full(n, 3.0), 0.02, 0.0, rng=rng)
    grazing = unit.measure(np.full(n, 1.0), 1.0, math.radians(86.0), rng=rng)
    white = unit.measure(np.full(n, 1.0), 1.0, 0.0, rng=rng)
    for m in (beyond, too_near):
        np.testing.assert_array_equal(m.ranges_m, 0.0)
        np.testing.assert_array_equal(m.intensity, 0.0)
    assert (dark_far.ranges_m == 0).mean() > 0.99
    assert (grazing.ranges_m == 0).mean() > 0.9
    random_rate = (white.ranges_m == 0).mean()
    assert 0.5 * PROFILE.dropout.random_prob < random_rate < 2.0 * PROFILE.dropout.random_prob
    assert np.all(white.intensity[white.ranges_m == 0] == 0)


def test_non_finite_and_zero_inputs_are_no_returns():
    unit = _unit(6)
    d = np.array([np.nan, np.inf, -np.inf, 0.0, -1.0, 1.0])
    rho = np.array([np.nan, -1.0, 0.5, 0.5, 0.5, 0.5])  # ignored where there is no surface
    m = unit.measure(d, rho, 0.0, rng=np.random.default_rng(0))
    np.testing.assert_array_equal(m.ranges_m[:5], 0.0)
    assert np.isfinite(m.ranges_m).all() and np.isfinite(m.intensity).all()
    with pytest.raises(SimInputError, match="reflectivity"):
        unit.measure(np.array([1.0, 2.0]), np.array([0.5, np.nan]), 0.0, rng=np.random.default_rng(0))
    with pytest.raises(SimInputError, match="incidence"):
        unit.measure(np.array([1.0]), 0.5, np.inf, rng=np.random.default_rng(0))
    with pytest.raises(SimInputError, match="rng"):
        unit.measure(np.array([1.0]), 0.5, 0.0)
    free = noise_free_measure(PROFILE, d, 0.5, 0.0)
    np.testing.assert_array_equal(free.ranges_m, [0, 0, 0, 0, 0, 1.0])


def test_mixed_pixels_at_depth_edges():
    unit = _unit(8)
    scan = np.where(np.arange(360) < 180, 1.0, 3.0)  # edges at beams 179|180 and 359|0
    rng = np.random.default_rng(3)
    n = 2000
    m = unit.measure(np.tile(scan, (n, 1)), 0.9, 0.0, rng=rng)
    between = (m.ranges_m > 1.15) & (m.ranges_m < 2.85)
    # w ~ U(0, 1): the share of mixed values inside (1.15, 2.85) is 1.7 / 2.0
    expected = PROFILE.mixed_pixel.prob * 1.7 / 2.0
    for beam in (179, 180, 0, 359):
        assert between[:, beam].mean() == pytest.approx(expected, abs=0.04)
    interior = np.r_[2:178, 182:358]
    assert not between[:, interior].any()
    assert m.mixed[between].all()


def test_intensity_depends_on_distance_reflectivity_incidence():
    unit = _unit(9)
    def mean_intensity(d, rho, theta):
        m = unit.measure(np.full(4000, d), rho, theta, rng=np.random.default_rng(4))
        return m.intensity[m.ranges_m > 0].mean()
    assert mean_intensity(1.0, 0.5, 0.0) > 3.0 * mean_intensity(2.0, 0.5, 0.0)
    assert mean_intensity(1.5, 0.9, 0.0) > 2.0 * mean_intensity(1.5, 0.3, 0.0)
    assert mean_intensity(1.5, 0.9, 0.0) > 1.5 * mean_intensity(1.5, 0.9, math.radians(60))


def test_noise_free_measure_gives_true_ranges():
    d = np.array([0.05, 0.12, 1.234567, 3.5, 3.6])
    m = noise_free_measure(PROFILE, d)
    np.testing.assert_allclose(m.ranges_m, [0.0, 0.12, 1.234567, 3.5, 0.0], atol=1e-6)
    np.testing.assert_array_equal(m.debiased_m, m.ranges_m)


def test_plot_noise_command_writes_png_and_band_metrics(tmp_path):
    import json

    from cslam.cli import main

    rc = main(["plot-noise", "--out", str(tmp_path), "--units", "2", "--check-units", "5", "--samples", "500"])
    assert rc == 0
    png = tmp_path / "noise_model.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["within_datasheet"] is True
    near, far = metrics["bands"][0], metrics["bands"][1]
    assert near["band_m"] == [0.12, 0.5] and far["band_m"] == [0.5, 3.5]
    assert 0.0 < near["sampled_abs_bias_max_m"] <= 0.015
    assert 0.0 < far["nominal_bias_max_frac_of_range"] <= 0.05
    assert 0.03 < metrics["nominal_bias_at_3m_m"] < 0.15


def test_plot_noise_command_reports_a_bad_profile(tmp_path, capsys):
    from cslam.cli import main

    bad = tmp_path / "bad.yaml"
    bad.write_text("n_beams: [1, 2]\n")
    assert main(["plot-noise", "--out", str(tmp_path / "o"), "--profile", str(bad)]) == 2
    assert "bad.yaml" in capsys.readouterr().err


# ---------------------------------------------------------------- batched measure

def _scene(shape, seed=0):
    """True ranges with NaN / zero / out-of-range beams and depth edges, plus surfaces."""
    g = np.random.default_rng(seed)
    d = g.uniform(0.05, 4.0, shape)
    d[..., 100:140] += 1.0  # a depth edge on each side
    d[..., ::37] = np.nan
    d[..., 5::53] = 0.0
    return d, g.uniform(0.05, 1.0, shape), g.uniform(0.0, math.pi / 2, shape), g.random(shape) < 0.95


@pytest.mark.parametrize("row_shape", [(360,), (3, 360), (50,)])
def test_measure_many_rows_equal_measure_per_unit(row_shape):
    units = [_unit(s) for s in (20, 21, 22)]
    d, rho, theta, hit = _scene((3,) + row_shape)
    many = measure_many(units, d, rho, theta, hit, [np.random.default_rng(s) for s in (7, 8, 9)])
    assert many.ranges_m.shape == d.shape and many.ranges_m.dtype == np.float32
    assert (many.ranges_m > 0).mean() > 0.5 and many.mixed.any()
    for i, (unit, seed) in enumerate(zip(units, (7, 8, 9))):
        one = unit.measure(d[i], rho[i], theta[i], hit[i], np.random.default_rng(seed))
        for field in ("ranges_m", "intensity", "debiased_m", "mixed"):
            np.testing.assert_array_equal(getattr(many, field)[i], getattr(one, field))


def test_measure_many_one_units_stream_does_not_depend_on_the_others():
    d, rho, theta, hit = _scene((2, 360), seed=1)
    a = measure_many([_unit(1), _unit(2)], d, rho, theta, hit, [np.random.default_rng(5), np.random.default_rng(6)])
    b = measure_many([_unit(1), _unit(3)], d, rho, theta, hit, [np.random.default_rng(5), np.random.default_rng(99)])
    np.testing.assert_array_equal(a.ranges_m[0], b.ranges_m[0])
    np.testing.assert_array_equal(a.intensity[0], b.intensity[0])
    assert (a.ranges_m[1] != b.ranges_m[1]).mean() > 0.5
    # Each unit consumed exactly its own scan's draws: 4 uniforms and 2 normals per beam.
    g, ref = np.random.default_rng(5), np.random.default_rng(5)
    _unit(1).measure(d[0], rho[0], theta[0], hit[0], g)
    ref.random(3 * 360), ref.standard_normal(360), ref.random(360), ref.standard_normal(360)
    assert g.random() == ref.random()


def test_compiled_measure_matches_the_documented_formulas():
    """Same draws in the documented order, model functions of the docstring: same reports."""
    unit = _unit(30)
    n = 360
    d = 0.3 + 2.9 * (0.5 + 0.5 * np.sin(np.arange(n) * 2 * math.pi / n))  # smooth: no depth edges
    rho = np.linspace(0.05, 1.0, n)
    theta = np.radians(np.linspace(0.0, 88.0, n))
    ref_rng = np.random.default_rng(11)
    m = unit.measure(d, rho, theta, rng=np.random.default_rng(11))
    ref_rng.random((3, n))
    n_range, u_drop, n_int = ref_rng.standard_normal(n), ref_rng.random(n), ref_rng.standard_normal(n)
    raw = np.round((d + unit.bias_m(d, rho, theta) + unit.std_m(d, rho, theta) * n_range) / 0.001) * 0.001
    keep = (raw >= 0.12) & (raw <= 3.5) & (u_drop < unit.return_prob(d, rho, theta))
    inten = np.round(np.clip(unit.intensity_mean(d, rho, theta) * (1 + PROFILE.intensity.noise_frac * n_int),
                             0.0, PROFILE.intensity.max_value))
    assert 0.3 < keep.mean() < 0.99  # dark and grazing beams drop, the rest return
    assert not m.mixed.any()
    np.testing.assert_array_equal(m.ranges_m > 0, keep)
    diff = np.abs(m.ranges_m.astype(np.float64) - np.where(keep, raw, 0.0))
    assert diff.max() <= 0.0011 and (diff < 1e-6).mean() > 0.99  # a rare 1 mm rounding flip at most
    assert np.abs(m.intensity - np.where(keep, inten, 0.0)).max() <= 1.0


def test_partial_scan_does_not_wrap_for_mixed_pixels():
    unit = _unit(8)
    scan = np.full(40, 1.0)
    scan[0] = 3.0  # an edge only between beam 0 and beam 1, and between 39 and 0 if it wrapped
    m = unit.measure(np.tile(scan, (3000, 1)), 0.9, 0.0, rng=np.random.default_rng(2))
    assert m.mixed[:, 39].sum() == 0 and m.mixed[:, 0].mean() == pytest.approx(0.3, abs=0.05)


def test_measure_many_bad_input_is_a_clear_error(tmp_path):
    units = [_unit(1), _unit(2)]
    rngs = [np.random.default_rng(0), np.random.default_rng(1)]
    d = np.full((2, 360), 1.0)
    with pytest.raises(SimInputError, match="rngs"):
        measure_many(units, d, 0.5, 0.0, rngs=rngs[:1])
    with pytest.raises(SimInputError, match=r"shape \(R=2"):
        measure_many(units, d[:1], 0.5, 0.0, rngs=rngs)
    with pytest.raises(SimInputError, match="empty"):
        measure_many([], d, 0.5, 0.0, rngs=[])
    rho = np.full((2, 360), 0.5)
    rho[1, 17] = np.nan
    with pytest.raises(SimInputError, match=r"reflectivity at beam \(1, 17\)"):
        measure_many(units, d, rho, 0.0, rngs=rngs)
    with pytest.raises(SimInputError, match="broadcast"):
        measure_many(units, d, np.full(7, 0.5), 0.0, rngs=rngs)
    other = load_profile(PROFILE.source)
    assert other == PROFILE  # an equal profile loaded twice is fine
    measure_many([units[0], SensorUnit.nominal(other)], d, 0.5, 0.0, rngs=rngs)
    changed = tmp_path / "other.yaml"
    changed.write_text(PROFILE.source.read_text().replace("  prob: 0.3", "  prob: 0.2"))
    with pytest.raises(SimInputError, match="one sensor profile"):
        measure_many([units[0], SensorUnit.nominal(load_profile(changed))], d, 0.5, 0.0, rngs=rngs)
