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

With the default profile the bias of every drawable unit stays inside the
datasheet accuracy band and 2 sigma inside the precision band for every
surface that returns (see ``envelope``); the nominal unit reads about
+7 cm at 3 m on a mid-grey wall at normal incidence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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
        d, rho, theta, hit = _prepare(true_m, reflectivity, incidence_rad, hit)
        prof = self.profile
        shape = d.shape
        # Draw a fixed set of variates whatever the data, so one seed gives one sequence.
        u_mix, w_mix, u_side = rng.random(shape), rng.random(shape), rng.random(shape)
        n_range, u_drop, n_int = rng.standard_normal(shape), rng.random(shape), rng.standard_normal(shape)

        d_eff, mixed = _mixed_pixels(d, hit, prof, u_mix, w_mix, u_side)
        d_safe = np.where(hit, d_eff, 1.0)
        eps = self.std_m(d_safe, rho, theta) * n_range
        raw = d_safe + self.bias_m(d_safe, rho, theta) + eps
        debiased = d_safe + eps
        q = prof.quantum_m
        if q > 0.0:
            raw = np.round(raw / q) * q
            debiased = np.round(debiased / q) * q

        lo, hi = prof.min_range_m, prof.max_range_m
        keep = hit & (d >= lo) & (d <= hi) & (raw >= lo) & (raw <= hi)
        keep &= u_drop < self.return_prob(d_safe, rho, theta)
        inten = self.intensity_mean(d_safe, rho, theta) * (1.0 + prof.intensity.noise_frac * n_int)
        inten = np.round(np.clip(inten, 0.0, prof.intensity.max_value))
        return Measurement(
            ranges_m=np.where(keep, raw, 0.0).astype(np.float32),
            intensity=np.where(keep, inten, 0.0).astype(np.float32),
            debiased_m=np.where(keep, np.clip(debiased, lo, hi), 0.0).astype(np.float32),
            mixed=mixed & keep,
        )


def _prepare(true_m: Any, reflectivity: Any, incidence_rad: Any, hit: Any
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Broadcast and validate measure()'s inputs; no-surface beams get safe values."""
    d = np.array(true_m, dtype=np.float64, ndmin=1)
    try:
        rho = np.broadcast_to(np.asarray(reflectivity, dtype=np.float64), d.shape)
        theta = np.broadcast_to(np.asarray(incidence_rad, dtype=np.float64), d.shape)
        h = np.ones(d.shape, bool) if hit is None else np.broadcast_to(np.asarray(hit, dtype=bool), d.shape)
    except ValueError as exc:
        raise SimInputError(f"measure: reflectivity, incidence_rad and hit must broadcast to true_m {d.shape}") from exc
    with np.errstate(invalid="ignore"):
        h = h & np.isfinite(d) & (d > 0.0)
    bad_rho = h & ~((rho >= 0.0) & (rho <= 1.0))  # also catches NaN
    if bad_rho.any():
        i = tuple(int(v) for v in np.argwhere(bad_rho)[0])
        raise SimInputError(f"measure: reflectivity at beam {i} is {rho[i]!r}; expected a value in [0, 1]")
    bad_theta = h & ~((theta >= -1e-9) & (theta <= math.pi / 2 + 1e-9))
    if bad_theta.any():
        i = tuple(int(v) for v in np.argwhere(bad_theta)[0])
        raise SimInputError(f"measure: incidence_rad at beam {i} is {theta[i]!r}; expected a value in [0, pi/2]")
    rho = np.where(h, rho, 0.0)
    theta = np.where(h, np.clip(theta, 0.0, math.pi / 2), 0.0)
    return np.where(h, d, 0.0), rho, theta, h


def _mixed_pixels(d: np.ndarray, hit: np.ndarray, prof: NoiseProfile, u_mix: np.ndarray,
                  w_mix: np.ndarray, u_side: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Replace some ranges next to depth edges by a value between the two surfaces."""
    mp = prof.mixed_pixel
    if mp.prob <= 0.0 or d.shape[-1] < 2:
        return d, np.zeros(d.shape, bool)
    wrap = prof.full_turn and d.shape[-1] == prof.n_beams
    if wrap:
        prev_d, next_d = np.roll(d, 1, axis=-1), np.roll(d, -1, axis=-1)
        prev_h, next_h = np.roll(hit, 1, axis=-1), np.roll(hit, -1, axis=-1)
    else:
        pad_d = np.zeros(d.shape[:-1] + (1,))
        pad_h = np.zeros(d.shape[:-1] + (1,), bool)
        prev_d = np.concatenate([pad_d, d[..., :-1]], axis=-1)
        next_d = np.concatenate([d[..., 1:], pad_d], axis=-1)
        prev_h = np.concatenate([pad_h, hit[..., :-1]], axis=-1)
        next_h = np.concatenate([hit[..., 1:], pad_h], axis=-1)
    prev_edge = hit & prev_h & (np.abs(prev_d - d) >= mp.min_jump_m)
    next_edge = hit & next_h & (np.abs(next_d - d) >= mp.min_jump_m)
    # With edges on both sides, pick one at random.
    use_prev = prev_edge & (~next_edge | (u_side < 0.5))
    other = np.where(use_prev, prev_d, next_d)
    mixed = (prev_edge | next_edge) & (u_mix < mp.prob)
    return np.where(mixed, d + w_mix * (other - d), d), mixed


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
           "noise_free_measure", "envelope"]
