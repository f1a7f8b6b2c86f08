"""A small torch MLP that predicts the range correction (true - raw) of one beam."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
import torch
from torch import nn

from cslam.ann.features import check_features, n_columns


@dataclass
class MlpConfig:
    """Architecture and normalisation of the correction network.

    Attributes:
        features: input feature names (see `cslam.ann.features`).
        hidden: hidden layer sizes.
        input_mean, input_std: per-column normalisation, (x - mean) / std.
        target_scale_m: the network outputs correction / target_scale_m.
    """

    features: tuple[str, ...]
    hidden: tuple[int, ...] = (16, 16)
    input_mean: list[float] = field(default_factory=list)
    input_std: list[float] = field(default_factory=list)
    target_scale_m: float = 1.0

    def __post_init__(self) -> None:
        self.features = check_features(self.features)
        self.hidden = tuple(int(h) for h in self.hidden)
        if not self.hidden or any(h < 1 for h in self.hidden):
            raise ValueError(f"hidden sizes must be positive integers, got {list(self.hidden)}")

    @property
    def n_inputs(self) -> int:
        return n_columns(self.features)


def fit_normalisation(cfg: MlpConfig, x: np.ndarray, correction_m: np.ndarray) -> None:
    """Set the input normalisation and target scale of `cfg` from training data."""
    mean = x.mean(axis=0)
    std = x.std(axis=0)
    std = np.where(std > 1e-9, std, 1.0)
    cfg.input_mean = [float(v) for v in mean]
    cfg.input_std = [float(v) for v in std]
    scale = float(np.std(correction_m))
    cfg.target_scale_m = scale if scale > 1e-9 else 1.0


class CorrectionMlp(nn.Module):
    """tanh MLP: normalised features -> correction / target_scale_m.

    Normalisation lives in buffers so the state_dict carries it too.
    """

    def __init__(self, cfg: MlpConfig) -> None:
        super().__init__()
        sizes = [cfg.n_inputs, *cfg.hidden]
        layers: list[nn.Module] = []
        for a, b in zip(sizes[:-1], sizes[1:]):
            layers += [nn.Linear(a, b), nn.Tanh()]
        layers.append(nn.Linear(sizes[-1], 1))
        self.net = nn.Sequential(*layers)
        n = cfg.n_inputs
        mean = cfg.input_mean or [0.0] * n
        std = cfg.input_std or [1.0] * n
        self.register_buffer("input_mean", torch.tensor(mean, dtype=torch.float32))
        self.register_buffer("input_std", torch.tensor(std, dtype=torch.float32))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(N, F) raw features -> (N,) normalised correction."""
        z = (x - self.input_mean) / self.input_std
        return self.net(z).squeeze(-1)


def build_model(cfg: MlpConfig, seed: int, dtype: torch.dtype = torch.float64) -> CorrectionMlp:
    """A freshly initialised network; the seed is used in a forked RNG so global state never changes."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed))
        model = CorrectionMlp(cfg)
    return model.to(dtype)


def linear_weights(state: dict[str, np.ndarray], hidden: Sequence[int]) -> list[tuple[np.ndarray, np.ndarray]]:
    """(W (in, out), b (out,)) per linear layer of a CorrectionMlp state_dict, in order."""
    out = []
    for i in range(len(hidden) + 1):
        key = f"net.{2 * i}"
        out.append((np.asarray(state[f"{key}.weight"]).T, np.asarray(state[f"{key}.bias"])))
    return out
