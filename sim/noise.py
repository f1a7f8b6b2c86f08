"""The LDS-01 range error model (pure numpy; no pybullet).

The ROBOTIS LDS-01 is a rotating laser triangulation sensor. A triangulation
range is ``d = f * B / x`` (focal length f, baseline B, spot position x on the
detector), so a small error dx in the spot position becomes a range error
``~ d^2 * dx / (f B)``: the error grows super-linearly with distance, and
anything that shifts the spot centroid (a dark surface, an oblique, smeared
spot) enters the same way. This module turns true ranges into what such a
sensor reports, with parameters from a sensor profile
(``robots/sensors/lds01.yaml``).

Symbols: d true range (m), rho reflectivity in [0, 1], theta incidence angle
(rad, 0 = beam along the surface normal), s = sin(theta)^2, L(z) = 1/(1+e^-z).

Systematic bias (deterministic per unit; the part an ANN can learn to remove)::

    b(d, rho, theta) = c0 + c1 d
                       + (c2 + k_rho (rho_ref - rho) + k_theta s) d^2
                       + a_near exp(-(d - d_min) / l_near)
                       + a_ripple d sin(2 pi d / P_ripple + phi)

c0 zero-point offset, c1 scale (calibration) error, c2 the triangulation
centroid term, k_rho / k_theta the reflectivity and incidence centroid
shifts (dark and oblique read long), a_near a close-range defocus bump,
a_ripple a lens-distortion ripple whose amplitude grows with d.

Random part (heteroscedastic, zero-mean Gaussian)::

    sigma(d, rho, theta) = u_sigma (sigma0 + k_sigma d^2)
                           (1 + g_rho (1 - rho)^2) (1 + g_theta s)

Per-unit variation: ``SensorUnit.draw`` draws c0, c1, c2, a_near, a_ripple,
k_rho, k_theta, u_sigma and the intensity gain from normals clipped to
mean +/- clip_sigma std, and phi uniformly in [0, 2 pi), from the caller's
Generator, so one seed gives one unit.

Dropouts (reported as 0.0, as the LDS-01 driver does)::

    S = rho cos(theta) (1 m / d)^2                       (returned signal)
    P(return) = (1 - p_random) L((ln S - ln S_min) / w_S)
                L((theta_graze - theta) / w_theta)

and a reading whose true range or measured range lies outside
[min_range_m, max_range_m] is 0.0 (too near, beyond max range).

Mixed pixels: a returning beam whose previous or next beam (in scan order,
wrapping round a full turn) is a return at least ``min_jump_m`` away in range
straddles the depth edge with probability ``prob`` and sees
``d_eff = d + w (d_nb - d)``, w ~ U(0, 1); bias and noise then apply to d_eff.

Reported range, after 1 mm quantisation q(.)::

    r = q(d_eff + b(d_eff, rho, theta) + sigma(d_eff, rho, theta) n),  n ~ N(0, 1)

``Measurement.debiased_m`` is ``q(d_eff + sigma n)`` with the same n and the
same dropouts: what a perfect bias correction would give (for ANN evaluation).

Intensity::

    I = min(I_max, G_u rho cos(theta) (1 m / max(d_eff, d_sat))^2) (1 + f_I n_I)

clipped to [0, I_max], rounded to whole counts, 0 for dropouts.

Evaluation and draws: `SensorUnit.measure` and `measure_many` (R units in
one call, row i from ``rngs[i]`` only) run these formulas in one compiled
(numba) pass over the beams; the methods ``bias_m``, ``std_m``,
``return_prob`` and ``intensity_mean`` are the same formulas in numpy (for
plots, fits and tests) and agree with it to floating-point rounding. Each
call draws from the unit's generator, whatever the data, for a scan of shape
S: ``random(3 S)`` (u_mix, w_mix, u_side), ``standard_normal(S)`` (n),
``random(S)`` (u_drop), ``standard_normal(S)`` (n_I), in that order.

With the default profile the bias of every drawable unit stays inside the
datasheet accuracy band and 2 sigma inside the precision band for every
surface that returns (see ``envelope``); the nominal unit reads about
+7 cm at 3 m on a mid-grey wall at normal incidence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any, Sequence

import numba
import numpy as np
import yaml

from sim.errors import SimInputError
from sim.paths import SENSORS_DIR

_D_REF_M = 1.0  # reference distance of the signal and intensity laws


@dataclass(frozen=True)
class Dist:
    """A per-unit parameter: normal(mean, std), clipped to mean +/- clip * std."""

    mean: float
    std: float


@dataclass(frozen=True)
class DatasheetBands:
    """The datasheet's accuracy (|bias|) and precision (2 sigma) bands."""

    band_split_m: float
    accuracy_near_m: float
    accuracy_far_frac: float
    precision_near_m: float
    precision_far_frac: float


@dataclass(frozen=True)
class BiasParams:
    clip_sigma: float
    offset_m: Dist
    linear: Dist
    quadratic_per_m: Dist
    near_amp_m: Dist
    near_length_m: float
    ripple_amp: Dist
    ripple_period_m: float
    reflectivity_ref: float
    reflectivity_quad_per_m: Dist
    incidence_quad_per_m: Dist


@dataclass(frozen=True)
class RandomParams:
    clip_sigma: float
    std_floor_m: float
    std_quad_per_m: float
    dark_gain: float
    incidence_gain: float
    unit_scale: Dist


@dataclass(frozen=True)
class DropoutParams:
    random_prob: float
    min_signal: float
    signal_softness: float
    grazing_deg: float
    grazing_softness_deg: float


@dataclass(frozen=True)
class MixedPixelParams:
    min_jump_m: float
    prob: float


@dataclass(frozen=True)
class IntensityParams:
    gain: Dist
    saturation_range_m: float
    max_value: float
    noise_frac: float


@dataclass(frozen=True)
class NoiseProfile:
    """A sensor profile: beam geometry, range limits and the error model.

    Attributes:
        name: profile name (``lds01``).
        source: the YAML file it came from.
        n_beams, angle_min_rad, angle_increment_rad: beam geometry (CCW).
        min_range_m, max_range_m: valid reading interval (inclusive).
        turn_period_s: time of one turn.
        quantum_m: range quantisation step.
        datasheet, bias, noise, dropout, mixed_pixel, intensity: model parameters.
    """

    name: str
    source: Path
    n_beams: int
    angle_min_rad: float
    angle_increment_rad: float
    min_range_m: float
    max_range_m: float
    turn_period_s: float
    quantum_m: float
    datasheet: DatasheetBands
    bias: BiasParams
    noise: RandomParams
    dropout: DropoutParams
    mixed_pixel: MixedPixelParams
    intensity: IntensityParams

    @property
    def angles_rad(self) -> np.ndarray:
        """Beam bearings in the laser frame, beam 0 first, CCW."""
        return self.angle_min_rad + self.angle_increment_rad * np.arange(self.n_beams)

    @cached_property
    def kernel_constants(self) -> np.ndarray:
        """The scalars the compiled measure kernel reads, computed once per profile."""
        return _profile_constants(self)

    @property
    def full_turn(self) -> bool:
        """True when the beams cover 360 degrees (first and last are neighbours)."""
        return abs(self.n_beams * self.angle_increment_rad - 2.0 * math.pi) < 1e-6

    def accuracy_band_m(self, true_m: np.ndarray) -> np.ndarray:
        """Datasheet bound on |bias| at each range (m)."""
        d = np.asarray(true_m, dtype=np.float64)
        ds = self.datasheet
        return np.where(d < ds.band_split_m, ds.accuracy_near_m, ds.accuracy_far_frac * d)

    def precision_band_m(self, true_m: np.ndarray) -> np.ndarray:
        """Datasheet bound on 2 sigma at each range (m)."""
        d = np.asarray(true_m, dtype=np.float64)
        ds = self.datasheet
        return np.where(d < ds.band_split_m, ds.precision_near_m, ds.precision_far_frac * d)


# ---------------------------------------------------------------- loading

# (field, kind, lower bound, upper bound); kind: "f" float, "i" int, "d" Dist, or a section.
_NUM = tuple[str, str, float, float]
_INF = math.inf
_SCHEMA_TOP: list[_NUM] = [
    ("n_beams", "i", 1, 100_000),
    ("angle_min_deg", "f", -360.0, 360.0),
    ("angle_increment_deg", "f", 1e-6, 360.0),
    ("min_range_m", "f", 0.0, _INF),
    ("max_range_m", "f", 1e-6, _INF),
    ("turn_period_s", "f", 1e-6, _INF),
    ("quantum_m", "f", 0.0, 1.0),
]
_SECTIONS: dict[str, tuple[type, list[_NUM]]] = {
    "datasheet": (DatasheetBands, [
        ("band_split_m", "f", 0.0, _INF),
        ("accuracy_near_m", "f", 0.0, _INF),
        ("accuracy_far_frac", "f", 0.0, 1.0),
        ("precision_near_m", "f", 0.0, _INF),
        ("precision_far_frac", "f", 0.0, 1.0),
    ]),
    "bias": (BiasParams, [
        ("clip_sigma", "f", 0.0, 10.0),
        ("offset_m", "d", -_INF, _INF),
        ("linear", "d", -_INF, _INF),
        ("quadratic_per_m", "d", -_INF, _INF),
        ("near_amp_m", "d", -_INF, _INF),
        ("near_length_m", "f", 1e-6, _INF),
        ("ripple_amp", "d", -_INF, _INF),
        ("ripple_period_m", "f", 1e-6, _INF),
        ("reflectivity_ref", "f", 0.0, 1.0),
        ("reflectivity_quad_per_m", "d", -_INF, _INF),
        ("incidence_quad_per_m", "d", -_INF, _INF),
    ]),
    "noise": (RandomParams, [
        ("clip_sigma", "f", 0.0, 10.0),
        ("std_floor_m", "f", 0.0, _INF),
        ("std_quad_per_m", "f", 0.0, _INF),
        ("dark_gain", "f", 0.0, _INF),
        ("incidence_gain", "f", 0.0, _INF),
        ("unit_scale", "d", 0.0, _INF),
    ]),
    "dropout": (DropoutParams, [
        ("random_prob", "f", 0.0, 1.0),
        ("min_signal", "f", 1e-12, _INF),
        ("signal_softness", "f", 1e-6, _INF),
        ("grazing_deg", "f", 0.0, 90.0),
        ("grazing_softness_deg", "f", 1e-6, 90.0),
    ]),
    "mixed_pixel": (MixedPixelParams, [
        ("min_jump_m", "f", 0.0, _INF),
        ("prob", "f", 0.0, 1.0),
    ]),
    "intensity": (IntensityParams, [
        ("gain", "d", 0.0, _INF),
        ("saturation_range_m", "f", 1e-6, _INF),
        ("max_value", "f", 0.0, _INF),
        ("noise_frac", "f", 0.0, _INF),
    ]),
}


def _resolve(name_or_path: str | Path) -> Path:
    text = str(name_or_path)
    if isinstance(name_or_path, Path) or "/" in text or text.endswith((".yaml", ".yml")):
        return Path(name_or_path)
    return SENSORS_DIR / f"{text}.yaml"


def _number(src: Path, where: str, value: Any, kind: str, lo: float, hi: float) -> float | int:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SimInputError(f"{src}: field {where}: expected a number, got {value!r}")
    if kind == "i" and not float(value).is_integer():
        raise SimInputError(f"{src}: field {where}: expected an integer, got {value!r}")
    v = float(value)
    if not math.isfinite(v) or not (lo <= v <= hi):
        raise SimInputError(f"{src}: field {where}: {value!r} is outside [{lo}, {hi}]")
    return int(v) if kind == "i" else v


def _field(src: Path, section: dict, prefix: str, spec: _NUM) -> Any:
    key, kind, lo, hi = spec
    where = f"{prefix}{key}"
    if key not in section:
        raise SimInputError(f"{src}: field {where} is missing")
    value = section[key]
    if kind != "d":
        return _number(src, where, value, kind, lo, hi)
    if not isinstance(value, dict) or set(value) != {"mean", "std"}:
        raise SimInputError(f"{src}: field {where}: expected {{mean: ..., std: ...}}, got {value!r}")
    return Dist(_number(src, f"{where}.mean", value["mean"], "f", lo, hi),
                _number(src, f"{where}.std", value["std"], "f", 0.0, _INF))


def _check_keys(src: Path, section: dict, allowed: set[str], prefix: str) -> None:
    unknown = sorted(set(section) - allowed)
    if unknown:
        raise SimInputError(f"{src}: unknown field {prefix}{unknown[0]}")


def load_profile(name_or_path: str | Path = "lds01") -> NoiseProfile:
    """Load a sensor profile by name (``robots/sensors/<name>.yaml``) or path.

    Args:
        name_or_path: a profile name such as ``"lds01"`` or a YAML path.

    Returns:
        The validated profile.

    Raises:
        SimInputError: the file is missing, not YAML, or a field is missing,
            unknown, not a number or out of range (the message names file and field).
    """
    src = _resolve(name_or_path)
    try:
        text = src.read_text()
    except OSError as exc:
        raise SimInputError(f"{src}: cannot read sensor profile ({exc.strerror or exc})") from exc
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f":{mark.line + 1}" if mark is not None else ""
        raise SimInputError(f"{src}{line}: not valid YAML") from exc
    if not isinstance(doc, dict):
        raise SimInputError(f"{src}: a sensor profile must be a mapping of fields")
    _check_keys(src, doc, {"name"} | {k for k, *_ in _SCHEMA_TOP} | set(_SECTIONS), "")
    top = {spec[0]: _field(src, doc, "", spec) for spec in _SCHEMA_TOP}
    sections = {}
    for sec_name, (cls, schema) in _SECTIONS.items():
        sec = doc.get(sec_name)
        if not isinstance(sec, dict):
            raise SimInputError(f"{src}: field {sec_name} is missing or not a mapping")
        _check_keys(src, sec, {k for k, *_ in schema}, f"{sec_name}.")
        sections[sec_name] = cls(**{spec[0]: _field(src, sec, f"{sec_name}.", spec) for spec in schema})
    if top["max_range_m"] <= top["min_range_m"]:
        raise SimInputError(f"{src}: field max_range_m must exceed min_range_m")
    name = doc.get("name", src.stem)
    if not isinstance(name, str):
        raise SimInputError(f"{src}: field name: expected a string, got {name!r}")
    return NoiseProfile(
        name=name, source=src, n_beams=top["n_beams"],
        angle_min_rad=math.radians(top["angle_min_deg"]),
        angle_increment_rad=math.radians(top["angle_increment_deg"]),
        min_range_m=top["min_range_m"], max_range_m=top["max_range_m"],
        turn_period_s=top["turn_period_s"], quantum_m=top["quantum_m"], **sections,
    )


# ---------------------------------------------------------------- one unit


@dataclass(frozen=True)
class Measurement:
    """What one scan (or a batch of scans) of one unit reports.

    Attributes:
        ranges_m: float32, metres, 0.0 = no return (driver convention).
        intensity: float32 counts, 0.0 where no return.
        debiased_m: float32, true (or mixed-pixel) range + the random part only,
            quantised, with the same dropouts: the target of a perfect bias correction.
        mixed: bool, True where the beam returned a mixed-pixel value.
    """

    ranges_m: np.ndarray
    intensity: np.ndarray
    debiased_m: np.ndarray
    mixed: np.ndarray


def _logistic(z: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * z))


def _draw(rng: np.random.Generator, dist: Dist, clip: float) -> float:
    z = float(np.clip(rng.standard_normal(), -clip, clip))
    return dist.mean + dist.std * z


@dataclass(frozen=True)
class SensorUnit:
    """One sensor unit's calibration: the curve parameters it was built with.

    Make one with `SensorUnit.draw(profile, rng)` (a random unit) or
    `SensorUnit.nominal(profile)` (every parameter at its mean, phase 0).
    Field names follow the symbols of the module docstring.
    """

    profile: NoiseProfile
    c0_m: float
    c1: float
    c2_per_m: float
    near_amp_m: float
    ripple_amp: float
    ripple_phase_rad: float
    k_rho_per_m: float
    k_theta_per_m: float
    noise_scale: float
    intensity_gain: float

    @classmethod
    def draw(cls, profile: NoiseProfile, rng: np.random.Generator) -> "SensorUnit":
        """Draw one unit's calibration from the profile's distribution.

        Args:
            profile: the sensor profile.
            rng: the generator to draw from (same state, same unit).

        Returns:
            The unit.
        """
        b, n, i = profile.bias, profile.noise, profile.intensity
        cb, cn = b.clip_sigma, n.clip_sigma
        return cls(
            profile=profile,
            c0_m=_draw(rng, b.offset_m, cb),
            c1=_draw(rng, b.linear, cb),
            c2_per_m=_draw(rng, b.quadratic_per_m, cb),
            near_amp_m=_draw(rng, b.near_amp_m, cb),
            ripple_amp=_draw(rng, b.ripple_amp, cb),
            ripple_phase_rad=float(rng.uniform(0.0, 2.0 * math.pi)),
            k_rho_per_m=_draw(rng, b.reflectivity_quad_per_m, cb),
            k_theta_per_m=_draw(rng, b.incidence_quad_per_m, cb),
            noise_scale=_draw(rng, n.unit_scale, cn),
            intensity_gain=_draw(rng, i.gain, cn),
        )

    @cached_property
    def kernel_params(self) -> np.ndarray:
        """This unit's curve parameters in the order the compiled measure kernel reads them (read-only)."""
        par = np.array([getattr(self, f) for f in _UNIT_FIELDS], dtype=np.float64)
        par.flags.writeable = False
        return par

    @classmethod
    def nominal(cls, profile: NoiseProfile) -> "SensorUnit":
        """The unit with every parameter at its mean (ripple phase 0)."""
        b, n, i = profile.bias, profile.noise, profile.intensity
        return cls(profile, b.offset_m.mean, b.linear.mean, b.quadratic_per_m.mean, b.near_amp_m.mean,
                   b.ripple_amp.mean, 0.0, b.reflectivity_quad_per_m.mean, b.incidence_quad_per_m.mean,
                   n.unit_scale.mean, i.gain.mean)

    # The model functions take broadcastable arrays and do no validation, so
    # they can be plotted and fitted; `measure` validates its inputs.

    def bias_m(self, true_m: Any, reflectivity: Any, incidence_rad: Any) -> np.ndarray:
        """Systematic bias b(d, rho, theta) in metres (module docstring)."""
        d = np.asarray(true_m, dtype=np.float64)
        rho = np.asarray(reflectivity, dtype=np.float64)
        s = np.sin(np.asarray(incidence_rad, dtype=np.float64)) ** 2
        b = self.profile.bias
        quad = self.c2_per_m + self.k_rho_per_m * (b.reflectivity_ref - rho) + self.k_theta_per_m * s
        near = self.near_amp_m * np.exp(-(d - self.profile.min_range_m) / b.near_length_m)
        ripple = self.ripple_amp * d * np.sin(2.0 * math.pi * d / b.ripple_period_m + self.ripple_phase_rad)
        return self.c0_m + self.c1 * d + quad * d * d + near + ripple

    def std_m(self, true_m: Any, reflectivity: Any, incidence_rad: Any) -> np.ndarray:
        """Standard deviation sigma(d, rho, theta) of the random part, metres."""
        d = np.asarray(true_m, dtype=np.float64)
        rho = np.asarray(reflectivity, dtype=np.float64)
        s = np.sin(np.asarray(incidence_rad, dtype=np.float64)) ** 2
        n = self.profile.noise
        base = n.std_floor_m + n.std_quad_per_m * d * d
        return self.noise_scale * base * (1.0 + n.dark_gain * (1.0 - rho) ** 2) * (1.0 + n.incidence_gain * s)

    def signal(self, true_m: Any, reflectivity: Any, incidence_rad: Any) -> np.ndarray:
        """Returned signal S = rho cos(theta) (1 m / d)^2 (dimensionless)."""
        d = np.asarray(true_m, dtype=np.float64)
        rho = np.asarray(reflectivity, dtype=np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            return rho * np.cos(np.asarray(incidence_rad, dtype=np.float64)) * (_D_REF_M / d) ** 2

    def return_prob(self, true_m: Any, reflectivity: Any, incidence_rad: Any) -> np.ndarray:
        """Probability of a return inside the range limits (dark, grazing, random)."""
        p = self.profile.dropout
        sig = self.signal(true_m, reflectivity, incidence_rad)
        with np.errstate(divide="ignore", invalid="ignore"):
            z_sig = (np.log(np.maximum(sig, 1e-300)) - math.log(p.min_signal)) / p.signal_softness
        theta_deg = np.degrees(np.asarray(incidence_rad, dtype=np.float64))
        z_graze = (p.grazing_deg - theta_deg) / p.grazing_softness_deg
        return (1.0 - p.random_prob) * _logistic(z_sig) * _logistic(z_graze)

    def intensity_mean(self, true_m: Any, reflectivity: Any, incidence_rad: Any) -> np.ndarray:
        """Expected intensity (counts) before its noise and rounding."""
        ip = self.profile.intensity
        d = np.maximum(np.asarray(true_m, dtype=np.float64), ip.saturation_range_m)
        raw = self.intensity_gain * self.signal(d, reflectivity, incidence_rad)
        return np.minimum(raw, ip.max_value)

    def measure(self, true_m: Any, reflectivity: Any, incidence_rad: Any,
                hit: Any = None, rng: np.random.Generator | None = None) -> Measurement:
        """Turn true ranges into what this unit reports.

        Same result as ``measure_many([self], true_m[None], ...)`` row 0.

        Args:
            true_m: true ranges (m), shape (..., n_beams) in beam order (the
                last axis is a scan: neighbours matter for mixed pixels).
                NaN, inf, zero or negative mean no surface.
            reflectivity: in [0, 1], broadcastable to ``true_m`` (ignored where no hit).
            incidence_rad: in [0, pi/2], broadcastable (ignored where no hit).
            hit: bool, broadcastable; None means "wherever true_m is finite and > 0".
            rng: the generator of the random part (required).

        Returns:
            The `Measurement` (arrays of ``true_m``'s shape).

        Raises:
            SimInputError: rng missing, or reflectivity / incidence NaN or out of
                range where a beam hits.
        """
        if rng is None:
            raise SimInputError("SensorUnit.measure: rng is required (one Generator per unit)")
        d = np.array(true_m, dtype=np.float64, ndmin=1)[None]
        m = _measure_units([self], d, reflectivity, incidence_rad, hit, [rng], one_unit=True)
        return Measurement(m.ranges_m[0], m.intensity[0], m.debiased_m[0], m.mixed[0])


def measure_many(units: Sequence[SensorUnit], true_m: Any, reflectivity: Any, incidence_rad: Any,
                 hit: Any = None, rngs: Sequence[np.random.Generator] | None = None) -> Measurement:
    """`SensorUnit.measure` for several units at once (one vectorised pass).

    Row i is what ``units[i].measure(true_m[i], ..., rngs[i])`` gives: unit i
    draws from its own generator only, in the same order as `measure`, so one
    unit's stream does not depend on the others.

    Args:
        units: R units sharing one profile.
        true_m: true ranges (m), shape (R, ..., n_beams).
        reflectivity, incidence_rad, hit: broadcastable to ``true_m`` (as in `measure`).
        rngs: R generators, one per unit (required).

    Returns:
        The `Measurement`, arrays of ``true_m``'s shape.

    Raises:
        SimInputError: no units, rngs missing or of another length, units with
            different profiles, ``true_m`` not (R, ...), or bad reflectivity /
            incidence where a beam hits.
    """
    units = list(units)
    if not units:
        raise SimInputError("measure_many: units is empty")
    if rngs is None or len(rngs) != len(units):
        raise SimInputError(f"measure_many: rngs must give one Generator per unit ({len(units)}), "
                            f"got {None if rngs is None else len(rngs)}")
    if any(u.profile is not units[0].profile and u.profile != units[0].profile for u in units[1:]):
        raise SimInputError("measure_many: all units must share one sensor profile")
    d = np.asarray(true_m, dtype=np.float64)
    if d.ndim < 2 or d.shape[0] != len(units):
        raise SimInputError(f"measure_many: true_m must have shape (R={len(units)}, ..., n_beams), got {d.shape}")
    return _measure_units(units, d, reflectivity, incidence_rad, hit, list(rngs))


_UNIT_FIELDS = ("c0_m", "c1", "c2_per_m", "near_amp_m", "ripple_amp", "ripple_phase_rad",
                "k_rho_per_m", "k_theta_per_m", "noise_scale", "intensity_gain")


def _profile_constants(prof: NoiseProfile) -> np.ndarray:
    """The profile's scalars in the order `_measure_kernel` reads them (see `NoiseProfile.kernel_constants`)."""
    b, nz, dp, mp, ip = prof.bias, prof.noise, prof.dropout, prof.mixed_pixel, prof.intensity
    return np.array([prof.min_range_m, prof.max_range_m, prof.quantum_m, b.reflectivity_ref, b.near_length_m,
                     2.0 * math.pi / b.ripple_period_m, nz.std_floor_m, nz.std_quad_per_m, nz.dark_gain,
                     nz.incidence_gain, dp.random_prob, math.log(dp.min_signal), dp.signal_softness,
                     dp.grazing_deg, dp.grazing_softness_deg, mp.min_jump_m, mp.prob, ip.saturation_range_m,
                     ip.max_value, ip.noise_frac], dtype=np.float64)


@numba.njit(cache=True)
def _check_kernel(d_in, rho_in, theta_in, hit_in, d):  # pragma: no cover - compiled
    """Copy the ranges of beams that hit a surface (hit, finite, > 0) into
    ``d``, 0.0 elsewhere (so ``d > 0`` is the hit mask); return the flat index
    of the first hit with a bad reflectivity or incidence, else -1."""
    n_rows, n = d_in.shape
    half_pi = 0.5 * math.pi
    for r in range(n_rows):
        for k in range(n):
            dk = d_in[r, k]
            if hit_in[r, k] and math.isfinite(dk) and dk > 0.0:
                rk, tk = rho_in[r, k], theta_in[r, k]
                # NaN fails both tests.
                if not (rk >= 0.0 and rk <= 1.0) or not (tk >= -1e-9 and tk <= half_pi + 1e-9):
                    return r * n + k
                d[r, k] = dk
            else:
                d[r, k] = 0.0
    return -1


@numba.njit(cache=True)
def _measure_kernel(d, rho_in, theta_in, rows_per_unit, par, cst, wrap, draws, out, mixed):  # pragma: no cover
    """Fused model over (M, n) rows; row r belongs to unit r // rows_per_unit.

    ``d`` comes from `_check_kernel`; ``draws`` is (R, 6, rows_per_unit, n):
    u_mix, w_mix, u_side, n_range, u_drop, n_int. Writes ``out`` (3, M, n):
    ranges, intensity, debiased (zeros where no return), and ``mixed``. The
    arithmetic follows `SensorUnit.bias_m`, `std_m`, `return_prob` and
    `intensity_mean` (sin^2 as 1 - cos^2, the logistic with exp instead of
    tanh: equal up to floating-point rounding).
    """
    lo, hi, q, rho_ref, l_near, k_rip = cst[0], cst[1], cst[2], cst[3], cst[4], cst[5]
    s_floor, s_quad, g_dark, g_inc = cst[6], cst[7], cst[8], cst[9]
    p_rand, ln_s_min, w_sig, graze_deg, w_graze = cst[10], cst[11], cst[12], cst[13], cst[14]
    jump, p_mix, d_sat, i_max, f_int = cst[15], cst[16], cst[17], cst[18], cst[19]
    n_rows, n = d.shape
    half_pi = 0.5 * math.pi
    rad2deg = 180.0 / math.pi
    can_mix = p_mix > 0.0 and n >= 2
    for r in range(n_rows):
        u, j = r // rows_per_unit, r % rows_per_unit
        c0, c1, c2, a_near, a_rip, phi = par[u, 0], par[u, 1], par[u, 2], par[u, 3], par[u, 4], par[u, 5]
        k_rho, k_theta, u_sig, gain = par[u, 6], par[u, 7], par[u, 8], par[u, 9]
        for k in range(n):
            out[0, r, k] = 0.0
            out[1, r, k] = 0.0
            out[2, r, k] = 0.0
            mixed[r, k] = False
            dk = d[r, k]
            if dk <= 0.0 or dk < lo or dk > hi:
                continue
            de = dk
            is_mixed = False
            if can_mix:
                kp, kn = k - 1, k + 1
                if kp < 0:
                    kp = n - 1 if wrap else -1
                if kn >= n:
                    kn = 0 if wrap else -1
                prev_edge = kp >= 0 and d[r, kp] > 0.0 and abs(d[r, kp] - dk) >= jump
                next_edge = kn >= 0 and d[r, kn] > 0.0 and abs(d[r, kn] - dk) >= jump
                if (prev_edge or next_edge) and draws[u, 0, j, k] < p_mix:
                    is_mixed = True
                    use_prev = prev_edge and (not next_edge or draws[u, 2, j, k] < 0.5)
                    other = d[r, kp] if use_prev else d[r, kn]
                    de = dk + draws[u, 1, j, k] * (other - dk)
            rho, theta = rho_in[r, k], min(max(theta_in[r, k], 0.0), half_pi)
            cos_t = math.cos(theta)
            d2 = de * de
            rho_cos = rho * cos_t
            # The return test first: a dropped beam needs no bias. L(z) as
            # 1 / (1 + e^-z) (half the cost of the tanh form; same value to
            # rounding); z -> -inf gives 1 / inf = 0.
            z_sig = (math.log(max(rho_cos / d2, 1e-300)) - ln_s_min) / w_sig
            z_graze = (graze_deg - theta * rad2deg) / w_graze
            p_ret = (1.0 - p_rand) / (1.0 + math.exp(-z_sig)) / (1.0 + math.exp(-z_graze))
            if not draws[u, 4, j, k] < p_ret:
                continue
            sin2 = 1.0 - cos_t * cos_t
            bias = c0 + c1 * de
            bias += (c2 + k_rho * (rho_ref - rho) + k_theta * sin2) * d2
            bias += a_near * math.exp((lo - de) / l_near)
            bias += a_rip * de * math.sin(de * k_rip + phi)
            dark = 1.0 - rho
            std = u_sig * (s_floor + s_quad * d2)
            std *= 1.0 + g_dark * dark * dark
            std *= 1.0 + g_inc * sin2
            eps = std * draws[u, 3, j, k]
            deb = de + eps
            raw = de + bias
            raw += eps
            if q > 0.0:
                raw = np.rint(raw / q) * q
                deb = np.rint(deb / q) * q
            if raw < lo or raw > hi:
                continue
            d_int = max(de, d_sat)
            inten = min(gain * rho_cos / (d_int * d_int), i_max)
            inten *= 1.0 + f_int * draws[u, 5, j, k]
            out[0, r, k] = raw
            out[1, r, k] = np.rint(min(max(inten, 0.0), i_max))
            out[2, r, k] = min(max(deb, lo), hi)
            mixed[r, k] = is_mixed


def _as_flat(value: Any, dtype: type, shape: tuple[int, ...], flat: tuple[int, int]) -> np.ndarray:
    """``value`` broadcast to ``shape`` as a C-contiguous (M, n) array (no copy when it already is one)."""
    # The common case (a scan row from the rig, its shape up to leading 1s), kept cheap.
    if (type(value) is np.ndarray and value.dtype == dtype and value.flags.c_contiguous and value.ndim
            and value.shape == shape[len(shape) - value.ndim:] and value.size == flat[0] * flat[1]):
        return value.reshape(flat)
    a = np.asarray(value, dtype=dtype)
    if a.shape != shape:
        a = np.broadcast_to(a, shape)
    return np.ascontiguousarray(a).reshape(flat)


def _measure_units(units: list[SensorUnit], true_m: np.ndarray, reflectivity: Any, incidence_rad: Any, hit: Any,
                   rngs: list[np.random.Generator], *, one_unit: bool = False) -> Measurement:
    """Shared body of `measure` / `measure_many`; ``true_m`` is (R, ..., n) float64.

    ``one_unit``: error messages give beam indices without the unit axis.
    """
    prof = units[0].profile
    shape = true_m.shape
    n_units, row, n = shape[0], shape[1:], shape[-1]
    rows_per_unit = math.prod(row[:-1])
    flat = (n_units * rows_per_unit, n)
    try:
        rho_f = _as_flat(reflectivity, np.float64, shape, flat)
        theta_f = _as_flat(incidence_rad, np.float64, shape, flat)
        hit_f = np.ones(flat, bool) if hit is None else _as_flat(hit, np.bool_, shape, flat)
    except ValueError as exc:
        shown = shape[1:] if one_unit else shape
        raise SimInputError(f"measure: reflectivity, incidence_rad and hit must broadcast to true_m {shown}") from exc
    d = np.empty(flat)
    bad = _check_kernel(np.ascontiguousarray(true_m).reshape(flat), rho_f, theta_f, hit_f, d)
    if bad >= 0:
        i = tuple(int(v) for v in np.unravel_index(bad, shape))
        where = i[1:] if one_unit else i
        rho_i, theta_i = rho_f.reshape(shape)[i], theta_f.reshape(shape)[i]
        if not 0.0 <= rho_i <= 1.0:
            raise SimInputError(f"measure: reflectivity at beam {where} is {rho_i!r}; expected a value in [0, 1]")
        raise SimInputError(f"measure: incidence_rad at beam {where} is {theta_i!r}; expected a value in [0, pi/2]")
    # Each unit draws a fixed set of variates whatever the data, in the order
    # u_mix, w_mix, u_side, n_range, u_drop, n_int, each of its scan shape,
    # so one seed gives one sequence; filling in place keeps that stream.
    draws = np.empty((n_units, 6, rows_per_unit, n))
    for i, g in enumerate(rngs):
        g.random(out=draws[i, :3])
        g.standard_normal(out=draws[i, 3])
        g.random(out=draws[i, 4])
        g.standard_normal(out=draws[i, 5])
    par = units[0].kernel_params[None] if n_units == 1 else np.array([u.kernel_params for u in units])
    out = np.empty((3,) + flat, np.float32)
    mixed = np.empty(flat, bool)
    _measure_kernel(d, rho_f, theta_f, rows_per_unit, par, prof.kernel_constants,
                    prof.full_turn and n == prof.n_beams, draws, out, mixed)
    return Measurement(out[0].reshape(shape), out[1].reshape(shape), out[2].reshape(shape), mixed.reshape(shape))


def noise_free_measure(profile: NoiseProfile, true_m: Any, reflectivity: Any = None,
                       incidence_rad: Any = None, hit: Any = None) -> Measurement:
    """True ranges as the driver would report them with a perfect sensor.

    Ranges outside [min_range_m, max_range_m], NaN, inf and non-hits read 0.0;
    no bias, noise, quantisation, dropouts or mixed pixels. Intensity is the
    nominal unit's expected intensity (zeros when reflectivity is None).

    Args:
        profile: the sensor profile.
        true_m: true ranges (m), any shape.
        reflectivity, incidence_rad: optional, broadcastable (for intensity).
        hit: optional bool mask, broadcastable.

    Returns:
        A `Measurement` whose ``debiased_m`` equals ``ranges_m``.
    """
    d = np.array(true_m, dtype=np.float64, ndmin=1)
    h = np.ones(d.shape, bool) if hit is None else np.broadcast_to(np.asarray(hit, dtype=bool), d.shape)
    with np.errstate(invalid="ignore"):
        keep = h & np.isfinite(d) & (d >= profile.min_range_m) & (d <= profile.max_range_m)
    ranges = np.where(keep, d, 0.0).astype(np.float32)
    if reflectivity is None:
        inten = np.zeros(d.shape, np.float32)
    else:
        rho = np.where(keep, np.broadcast_to(np.asarray(reflectivity, dtype=np.float64), d.shape), 0.0)
        th = 0.0 if incidence_rad is None else np.broadcast_to(np.asarray(incidence_rad, np.float64), d.shape)
        th = np.where(keep, np.clip(np.nan_to_num(th), 0.0, math.pi / 2), 0.0)
        unit = SensorUnit.nominal(profile)
        inten = np.where(keep, np.round(unit.intensity_mean(np.where(keep, d, 1.0), np.clip(np.nan_to_num(rho), 0, 1), th)), 0.0)
        inten = inten.astype(np.float32)
    return Measurement(ranges, inten, ranges.copy(), np.zeros(d.shape, bool))


def envelope(unit: SensorUnit, distances_m: np.ndarray, *, n_rho: int = 41, n_theta: int = 46,
             min_return_prob: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Worst |bias| and worst sigma at each distance over every surface that returns.

    A surface (rho, theta) counts at distance d when its return probability
    (without the random dropouts) is at least ``min_return_prob``.

    Args:
        unit: the sensor unit.
        distances_m: (K,) distances.
        n_rho, n_theta: grid sizes over rho in [0, 1] and theta in [0, 90 deg].
        min_return_prob: threshold for "returns".

    Returns:
        (max_abs_bias_m (K,), max_std_m (K,)); NaN where nothing returns.
    """
    d = np.asarray(distances_m, dtype=np.float64)[:, None, None]
    rho = np.linspace(0.0, 1.0, n_rho)[None, :, None]
    theta = np.radians(np.linspace(0.0, 90.0, n_theta))[None, None, :]
    p = unit.return_prob(d, rho, theta) / (1.0 - unit.profile.dropout.random_prob)
    ok = p >= min_return_prob
    bias = np.where(ok, np.abs(unit.bias_m(d, rho, theta)), -np.inf).reshape(d.shape[0], -1).max(axis=1)
    std = np.where(ok, unit.std_m(d, rho, theta), -np.inf).reshape(d.shape[0], -1).max(axis=1)
    return np.where(np.isfinite(bias), bias, np.nan), np.where(np.isfinite(std), std, np.nan)


__all__ = ["Dist", "DatasheetBands", "BiasParams", "RandomParams", "DropoutParams", "MixedPixelParams",
           "IntensityParams", "NoiseProfile", "load_profile", "SensorUnit", "Measurement",
           "measure_many", "noise_free_measure", "envelope"]
