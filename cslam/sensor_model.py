"""Sensor models that correct raw laser ranges before SLAM (pure numpy at run time).

`SensorModel.correct(ranges_m, intensities)` takes one scan ``(n,)`` or one scan
per robot ``(R, n)`` and returns corrected ranges of the same shape (float32).

No-return rule: a reading that is 0.0 (the LDS-01 driver's no-return), negative,
NaN or inf is a no-return and comes back as 0.0; NaN and inf are *mapped* to
0.0, not raised on, because real drivers emit them for missing returns. Only
returns are corrected, and a corrected return stays a return (> 0).

The ANN model sees only what the robot itself measures: the raw range, the
intensity, the beam bearing and the incidence angle estimated from neighbouring
beams (`cslam.ann.features`); never ground truth.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from cslam.ann.features import _incidence_kernel, is_full_turn
from cslam.errors import InputError

DEFAULT_MODEL_DIR = Path(__file__).resolve().parent / "models" / "lds01_default"
# A corrected return never drops to a no-return.
_MIN_CORRECTED_M = 1e-3


def _as_scans(ranges_m: Any, intensities: Any) -> tuple[np.ndarray, np.ndarray, bool]:
    r = np.asarray(ranges_m, dtype=np.float64)
    single = r.ndim == 1
    if r.ndim not in (1, 2):
        raise ValueError(f"ranges must be (n,) or (R, n), got shape {r.shape}")
    r2 = r[None, :] if single else r
    if intensities is None:
        i2 = np.zeros_like(r2)
    else:
        i = np.asarray(intensities, dtype=np.float64)
        i2 = i[None, :] if i.ndim == 1 and single else i
        if i2.shape != r2.shape:
            raise ValueError(f"intensities have shape {i.shape}, ranges {r.shape}")
        i2 = np.nan_to_num(i2, nan=0.0, posinf=0.0, neginf=0.0)
    return r2, i2, single


def returns_mask(ranges_m: np.ndarray) -> np.ndarray:
    """True where a reading is a return: finite and > 0."""
    with np.errstate(invalid="ignore"):
        return np.isfinite(ranges_m) & (ranges_m > 0.0)


class SensorModel:
    """Interface: correct raw ranges (no ground truth involved)."""

    name: str = "sensor-model"

    def correct(self, ranges_m: Any, intensities: Any = None) -> np.ndarray:
        """Corrected ranges, same shape as `ranges_m`, float32; no-returns are 0.0.

        Args:
            ranges_m: (n,) or (R, n) raw ranges in metres.
            intensities: same shape, or None (treated as 0).

        Returns:
            float32 array shaped like `ranges_m`.
        """
        raise NotImplementedError


class IdentitySensorModel(SensorModel):
    """No correction; only the no-return rule (NaN/inf/<=0 -> 0.0) is applied."""

    name = "identity"

    def correct(self, ranges_m: Any, intensities: Any = None) -> np.ndarray:
        r2, _, single = _as_scans(ranges_m, intensities)
        out = np.where(returns_mask(r2), r2, 0.0).astype(np.float32)
        return out[0] if single else out


class AnnSensorModel(SensorModel):
    """The trained MLP, evaluated in numpy with weights extracted once.

    The input normalisation is folded into the first layer at load time, so a
    call costs the feature build plus a few small matrix products.

    Args:
        config: the model's config dict (see `cslam.ann.io`).
        state: the state_dict as numpy arrays.
        angles_rad: beam bearings of the scans it will correct (default: LDS-01, 360 at 1 degree).
        source: where it came from (for messages).
    """

    def __init__(
        self,
        config: dict[str, Any],
        state: Mapping[str, np.ndarray],
        angles_rad: np.ndarray | None = None,
        source: str = "<memory>",
    ) -> None:
        from cslam.ann.model import linear_weights

        self.config = dict(config)
        self.source = source
        self.name = f"ann:{source}"
        self.profile = str(config["profile"])
        self.features = tuple(config["features"])
        hidden = tuple(int(h) for h in config["hidden"])
        mean = np.asarray(config["input_mean"], dtype=np.float64)
        std = np.asarray(config["input_std"], dtype=np.float64)
        layers = linear_weights(dict(state), hidden)
        w0, b0 = layers[0]
        # Fold (x - mean) / std into layer 0: x @ (W / std) + (b - (mean / std) @ W).
        w0f = w0 / std[:, None]
        b0f = b0 - (mean / std) @ w0
        scale = float(config["target_scale_m"])
        wl, bl = layers[-1]
        self._layers = [(w0f, b0f)] + layers[1:-1] + [(wl[:, 0] * scale, float(bl[0]) * scale)]
        self._col = {f: i for i, f in enumerate(self.features)}
        self.angles_rad = np.deg2rad(np.arange(360.0)) if angles_rad is None else np.asarray(angles_rad, dtype=np.float64)
        self._wrap = is_full_turn(self.angles_rad)
        self._precompute_angle_terms()

    @classmethod
    def from_dir(cls, model_dir: str | Path, *, profile: str | None = None, angles_rad: np.ndarray | None = None) -> "AnnSensorModel":
        """Load a model folder (`model.pt` + `config.json`); see `cslam.ann.io.load_model_files`."""
        from cslam.ann.io import load_model_files

        config, _, state = load_model_files(Path(model_dir), profile=profile)
        return cls(config, state, angles_rad=angles_rad, source=str(model_dir))

    def with_angles(self, angles_rad: np.ndarray) -> "AnnSensorModel":
        """The same model for scans with other beam bearings."""
        clone = object.__new__(AnnSensorModel)
        clone.__dict__.update(self.__dict__)
        clone.angles_rad = np.asarray(angles_rad, dtype=np.float64)
        clone._wrap = is_full_turn(clone.angles_rad)
        clone._precompute_angle_terms()
        return clone

    def _precompute_angle_terms(self) -> None:
        # The bearing part of layer 0 is the same for every scan: precompute it per beam.
        self._cos, self._sin = np.cos(self.angles_rad), np.sin(self.angles_rad)
        w0, b0 = self._layers[0]
        bias_beam = np.broadcast_to(b0, (self.angles_rad.size, b0.size)).copy()
        if "angle" in self._col:
            k = self._angle_col()
            bias_beam += np.cos(self.angles_rad)[:, None] * w0[k] + np.sin(self.angles_rad)[:, None] * w0[k + 1]
        self._bias_beam = bias_beam
        keep = [f for f in self.features if f != "angle"]
        rows = [self._col_index(f) for f in keep]
        self._w0_rows = {f: w0[i] for f, i in zip(keep, rows)}
        f32 = {k: v.astype(np.float32) for k, v in self._w0_rows.items()}
        f32["bias_beam"] = bias_beam.astype(np.float32)[None, :, :]
        f32["cols"] = tuple(keep)
        f32["w0"] = np.stack([self._w0_rows[k] for k in keep]).astype(np.float32)
        f32["hidden"] = [(w.astype(np.float32), b.astype(np.float32)) for w, b in self._layers[1:-1]]
        f32["w_last"] = self._layers[-1][0].astype(np.float32)
        f32["b_last"] = np.float32(self._layers[-1][1])
        self._f32 = f32

    def _angle_col(self) -> int:
        return self._col_index("angle")

    def _col_index(self, name: str) -> int:
        col = 0
        for f in self.features:
            if f == name:
                return col
            col += 2 if f == "angle" else 1
        raise KeyError(name)

    def correction_from_features(
        self,
        raw_m: np.ndarray,
        intensity: np.ndarray,
        angle_rad: np.ndarray,
        incidence_est_rad: np.ndarray,
    ) -> np.ndarray:
        """Predicted correction (true - raw) in metres for per-beam feature rows (any equal shapes)."""
        from cslam.ann.features import feature_matrix

        x = feature_matrix(self.features, raw_m, intensity, angle_rad, incidence_est_rad)
        w0, b0 = self._layers[0]
        h = np.tanh(x @ w0 + b0)
        return self._tail(h).reshape(np.shape(raw_m))

    def _tail(self, h: np.ndarray) -> np.ndarray:
        for w, b in self._layers[1:-1]:
            h = np.tanh(h @ w + b)
        wl, bl = self._layers[-1]
        return h @ wl + bl

    def correct(self, ranges_m: Any, intensities: Any = None) -> np.ndarray:
        r2, i2, single = _as_scans(ranges_m, intensities)
        if r2.shape[1] != self.angles_rad.size:
            raise ValueError(f"scan has {r2.shape[1]} beams, the model is set up for {self.angles_rad.size} (use with_angles)")
        valid = returns_mask(r2)
        r0 = np.where(valid, r2, 0.0)
        # float32 from here: tanh and the small products are several times faster.
        f = self._f32
        n_rows, n = r0.shape
        x = np.empty((n_rows, n, len(f["cols"])), np.float32)
        for j, name in enumerate(f["cols"]):
            if name == "raw_m":
                x[:, :, j] = r0
            elif name == "intensity":
                x[:, :, j] = i2
            else:  # incidence_est_rad
                inc = np.empty_like(r0)
                _incidence_kernel(np.ascontiguousarray(r0), self._cos, self._sin, self._wrap, inc)
                x[:, :, j] = inc
        h = np.tanh((x @ f["w0"] + f["bias_beam"]).reshape(n_rows * n, -1))
        for w, b in f["hidden"]:
            h = np.tanh(h @ w + b)
        corr = (h @ f["w_last"] + f["b_last"]).reshape(n_rows, n)
        out = np.where(valid, np.maximum(r0 + corr, _MIN_CORRECTED_M), 0.0).astype(np.float32)
        return out[0] if single else out


class PerRobotSensorModel(SensorModel):
    """One sensor model per robot: row r of an (R, n) batch goes to model r.

    Args:
        models: a sequence (robot index order) or a mapping from robot index
            or agent name ("robot_0") to model.
    """

    name = "per-robot"

    def __init__(self, models: Sequence[SensorModel] | Mapping[int | str, SensorModel]) -> None:
        if isinstance(models, Mapping):
            by_index: dict[int, SensorModel] = {}
            for key, m in models.items():
                idx = int(str(key).rsplit("_", 1)[-1]) if isinstance(key, str) else int(key)
                by_index[idx] = m
            if sorted(by_index) != list(range(len(by_index))):
                raise ValueError(f"per-robot models need robots 0..R-1, got {sorted(by_index)}")
            self.models = [by_index[i] for i in range(len(by_index))]
        else:
            self.models = list(models)
        if not self.models:
            raise ValueError("per-robot models: need at least one model")

    def for_robot(self, index: int) -> SensorModel:
        return self.models[index]

    def correct(self, ranges_m: Any, intensities: Any = None) -> np.ndarray:
        r = np.asarray(ranges_m)
        if r.ndim != 2 or r.shape[0] != len(self.models):
            raise ValueError(f"per-robot model for {len(self.models)} robots needs (R={len(self.models)}, n) scans, got {r.shape}")
        inten = None if intensities is None else np.asarray(intensities)
        return np.stack([m.correct(r[k], None if inten is None else inten[k]) for k, m in enumerate(self.models)])


def load_sensor_model(
    name_or_dir: str | Path | Sequence[str | Path] | None,
    *,
    profile: str | None = None,
    angles_rad: np.ndarray | None = None,
) -> SensorModel:
    """Resolve a sensor model by name.

    Args:
        name_or_dir: "default" (the shipped LDS-01 model), "none"/"identity"/None
            (no correction), a model folder, or a list of those (one per robot),
            also given as one comma-separated string.
        profile: refuse models trained for another sensor profile.
        angles_rad: beam bearings (default LDS-01).

    Raises:
        InputError: unknown name, missing or bad model files.
    """
    if isinstance(name_or_dir, (list, tuple)):
        return PerRobotSensorModel([load_sensor_model(n, profile=profile, angles_rad=angles_rad) for n in name_or_dir])
    if name_or_dir is None:
        return IdentitySensorModel()
    text = str(name_or_dir)
    if "," in text and not Path(text).exists():
        return load_sensor_model([p.strip() for p in text.split(",") if p.strip()], profile=profile, angles_rad=angles_rad)
    if text in ("none", "identity", "off"):
        return IdentitySensorModel()
    path = DEFAULT_MODEL_DIR if text == "default" else Path(text)
    if not path.exists():
        raise InputError(f"{text}: no such sensor model (use 'default', 'none' or a model folder)")
    return AnnSensorModel.from_dir(path, profile=profile, angles_rad=angles_rad)
