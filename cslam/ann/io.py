"""ANN model files: a torch state_dict (`model.pt`) and its `config.json`.

`config.json` holds ``format`` ("cslam-ann/1"), ``profile`` (the sensor
profile it was trained for, e.g. "lds01"), ``features``, ``hidden``,
``activation`` ("tanh"), ``input_mean``, ``input_std``, ``target_scale_m``,
``metrics`` and ``train`` (how it was made). Weights are read with
``torch.load(weights_only=True)``: a pickle payload with objects other than
tensors is refused, never executed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cslam.ann.model import MlpConfig
from cslam.errors import InputError
from cslam.io.jsonfile import read_json

FORMAT = "cslam-ann/1"
WEIGHTS_FILE = "model.pt"
CONFIG_FILE = "config.json"


def save_model(out_dir: Path, model: Any, cfg: MlpConfig, *, profile: str, extra: dict[str, Any] | None = None) -> Path:
    """Write `model.pt` (float32 state_dict) and `config.json` into `out_dir`.

    Args:
        out_dir: model folder (created).
        model: a `CorrectionMlp`.
        cfg: its `MlpConfig`.
        profile: the sensor profile name the data came from.
        extra: more config keys (``metrics``, ``train``).

    Returns:
        The folder.
    """
    import torch

    from cslam.commands.common import write_json

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().to(torch.float32).clone().contiguous() for k, v in model.state_dict().items()}
    torch.save(state, out_dir / WEIGHTS_FILE)
    config = {
        "format": FORMAT,
        "profile": profile,
        "features": list(cfg.features),
        "hidden": list(cfg.hidden),
        "activation": "tanh",
        "input_mean": list(cfg.input_mean),
        "input_std": list(cfg.input_std),
        "target_scale_m": float(cfg.target_scale_m),
    }
    config.update(extra or {})
    write_json(out_dir / CONFIG_FILE, config)
    return out_dir


def load_config(model_dir: Path) -> tuple[dict[str, Any], MlpConfig]:
    """Read and check `config.json`.

    Raises:
        InputError: missing file, bad JSON, wrong format or bad field (named).
    """
    path = Path(model_dir) / CONFIG_FILE
    if not path.is_file():
        raise InputError(f"{path}: no such model config (a model folder holds {WEIGHTS_FILE} and {CONFIG_FILE})")
    config = read_json(path)
    if not isinstance(config, dict):
        raise InputError(f"{path}: expected a JSON object")
    if config.get("format") != FORMAT:
        raise InputError(f"{path}: field 'format' is {config.get('format')!r}, expected {FORMAT!r}")
    if config.get("activation", "tanh") != "tanh":
        raise InputError(f"{path}: field 'activation' {config.get('activation')!r} is not supported (tanh only)")
    for key in ("profile", "features", "hidden", "input_mean", "input_std", "target_scale_m"):
        if key not in config:
            raise InputError(f"{path}: missing field {key!r}")
    try:
        cfg = MlpConfig(
            features=tuple(config["features"]),
            hidden=tuple(config["hidden"]),
            input_mean=[float(v) for v in config["input_mean"]],
            input_std=[float(v) for v in config["input_std"]],
            target_scale_m=float(config["target_scale_m"]),
        )
    except (TypeError, ValueError) as exc:
        raise InputError(f"{path}: bad model config: {exc}") from None
    if len(cfg.input_mean) != cfg.n_inputs or len(cfg.input_std) != cfg.n_inputs:
        raise InputError(f"{path}: field 'input_mean'/'input_std' needs {cfg.n_inputs} values for features {list(cfg.features)}")
    if not np.all(np.isfinite(cfg.input_mean + cfg.input_std)) or min(cfg.input_std) <= 0:
        raise InputError(f"{path}: field 'input_std' must be finite and > 0")
    return config, cfg


def load_model_files(model_dir: Path, *, profile: str | None = None) -> tuple[dict[str, Any], MlpConfig, dict[str, np.ndarray]]:
    """Load a model folder as (config dict, MlpConfig, state as float64 numpy arrays).

    Args:
        model_dir: folder with `model.pt` and `config.json`.
        profile: if given, the sensor profile the model must have been trained for.

    Raises:
        InputError: a missing or corrupt file, a pickle payload, a model for
            another profile, weights that do not fit the config (file named).
    """
    import pickle
    import zipfile

    import torch

    model_dir = Path(model_dir)
    if not model_dir.is_dir():
        raise InputError(f"{model_dir}: not a model folder")
    config, cfg = load_config(model_dir)
    if profile is not None and config["profile"] != profile:
        raise InputError(
            f"{model_dir / CONFIG_FILE}: field 'profile' is {config['profile']!r}: this model was trained "
            f"for another sensor profile than {profile!r}"
        )
    wpath = model_dir / WEIGHTS_FILE
    if not wpath.is_file():
        raise InputError(f"{wpath}: no such weights file")
    if not zipfile.is_zipfile(wpath):
        # torch.save writes a zip archive; anything else is damaged, or a bare
        # pickle, which is never unpickled here.
        raise InputError(f"{wpath}: corrupt or not a torch state_dict file (not a torch zip archive; bare pickles are refused)")
    try:
        state = torch.load(wpath, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        lines = [ln.strip() for ln in str(exc).splitlines() if "Unsupported" in ln or "global" in ln.lower()]
        why = lines[0] if lines else type(exc).__name__
        raise InputError(f"{wpath}: refused: holds objects other than tensors (weights_only load: {why})") from None
    except Exception as exc:  # torch raises RuntimeError, EOFError, zipfile errors... on corrupt files
        raise InputError(f"{wpath}: corrupt or unreadable weights file ({type(exc).__name__}: {exc})") from None
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise InputError(f"{wpath}: expected a state_dict of tensors")
    sizes = [cfg.n_inputs, *cfg.hidden, 1]
    expected = {}
    for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
        expected[f"net.{2 * i}.weight"] = (b, a)
        expected[f"net.{2 * i}.bias"] = (b,)
    for key, shape in expected.items():
        if key not in state:
            raise InputError(f"{wpath}: missing tensor {key!r} for hidden sizes {list(cfg.hidden)}")
        if tuple(state[key].shape) != shape:
            raise InputError(f"{wpath}: tensor {key!r} has shape {tuple(state[key].shape)}, config needs {shape}")
    arrays = {k: v.detach().to(torch.float64).numpy().copy() for k, v in state.items()}
    if not all(np.all(np.isfinite(v)) for v in arrays.values()):
        raise InputError(f"{wpath}: weights contain NaN or inf")
    return config, cfg, arrays
