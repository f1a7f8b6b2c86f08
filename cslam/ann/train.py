"""Training the correction MLP: Levenberg-Marquardt (as the research did) and Adam.

Both minimise the MSE of the normalised correction ``(true - raw) / scale`` on
the training rows, watch the validation MSE every epoch, stop early when it
has not improved for `patience` epochs, and return the best weights seen.

Levenberg-Marquardt: per epoch, the Jacobian J of every training output with
respect to the flattened parameter vector (torch.func: vmap over rows of
jacrev of a one-row forward), then trial steps
``(J^T J / N + mu I) delta = -J^T r / N``: a step that lowers the training MSE
is taken and mu shrinks (`mu_dec`), one that does not is rejected and mu grows
(`mu_inc`), as MATLAB's trainlm does. Feasible because the net is small
(a few hundred parameters).

Randomness: weights are initialised in a forked torch RNG seeded with `seed`,
mini-batches and row subsamples come from a `torch.Generator`; no global
random state changes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from torch.func import functional_call, jacrev, vmap

from cslam.ann.model import CorrectionMlp


@dataclass
class TrainResult:
    """What a training run did.

    Attributes:
        algo: "lm" or "adam".
        train_mse, val_mse: per epoch, in normalised units (the first entry is before training).
        mu: LM damping after each epoch (empty for Adam).
        accepted: per LM trial step, whether it was taken; mu before it in `trial_mu`.
        best_epoch: epoch whose weights were kept.
        epochs: epochs run.
        seconds: wall time.
        stop_reason: why it stopped.
    """

    algo: str
    train_mse: list[float] = field(default_factory=list)
    val_mse: list[float] = field(default_factory=list)
    mu: list[float] = field(default_factory=list)
    accepted: list[bool] = field(default_factory=list)
    trial_mu: list[float] = field(default_factory=list)
    best_epoch: int = 0
    epochs: int = 0
    seconds: float = 0.0
    stop_reason: str = ""

    def summary(self, target_scale_m: float = 1.0) -> dict[str, Any]:
        s2 = target_scale_m**2
        return {
            "algo": self.algo,
            "epochs": self.epochs,
            "best_epoch": self.best_epoch,
            "train_seconds": round(self.seconds, 3),
            "stop_reason": self.stop_reason,
            "train_mse_m2": self.train_mse[self.best_epoch] * s2,
            "val_mse_m2": self.val_mse[self.best_epoch] * s2,
            "val_mse_initial_m2": self.val_mse[0] * s2,
        }


class _Flat:
    """The model's parameters as one flat vector, and back (for LM)."""

    def __init__(self, model: CorrectionMlp) -> None:
        self.model = model
        self.names = [n for n, _ in model.named_parameters()]
        self.shapes = [p.shape for _, p in model.named_parameters()]
        self.sizes = [p.numel() for _, p in model.named_parameters()]
        self.buffers = {n: b for n, b in model.named_buffers()}

    def get(self) -> torch.Tensor:
        return torch.cat([p.detach().reshape(-1) for p in self.model.parameters()])

    def params(self, flat: torch.Tensor) -> dict[str, torch.Tensor]:
        parts = torch.split(flat, self.sizes)
        out = {n: t.reshape(s) for n, t, s in zip(self.names, parts, self.shapes)}
        out.update(self.buffers)
        return out

    def forward(self, flat: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return functional_call(self.model, self.params(flat), (x,))

    def set(self, flat: torch.Tensor) -> None:
        with torch.no_grad():
            for p, t in zip(self.model.parameters(), torch.split(flat, self.sizes)):
                p.copy_(t.reshape(p.shape))


def _mse(model: CorrectionMlp, x: torch.Tensor, t: torch.Tensor, chunk: int = 65536) -> float:
    with torch.no_grad():
        tot = 0.0
        for i in range(0, x.shape[0], chunk):
            tot += float(((model(x[i : i + chunk]) - t[i : i + chunk]) ** 2).sum())
    return tot / max(1, x.shape[0])


class _EpochLog:
    """Per-epoch bookkeeping both trainers share: errors, progress, early stopping."""

    def __init__(self, res: TrainResult, model: CorrectionMlp, x_train, t_train, x_val, t_val,
                 patience: int, progress: Any) -> None:
        self.res, self.model, self.patience, self.progress = res, model, patience, progress
        self._data = (x_train, t_train, x_val, t_val)
        res.train_mse.append(_mse(model, x_train, t_train))
        res.val_mse.append(_mse(model, x_val, t_val))
        self.best_val, self.since_best = res.val_mse[0], 0

    def end_epoch(self, epoch: int) -> bool:
        """Record the epoch's errors; True when validation improved (snapshot the weights)."""
        x_train, t_train, x_val, t_val = self._data
        res = self.res
        res.train_mse.append(_mse(self.model, x_train, t_train))
        res.val_mse.append(_mse(self.model, x_val, t_val))
        res.epochs = epoch
        if self.progress is not None:
            self.progress(epoch, res.train_mse[-1], res.val_mse[-1])
        if res.val_mse[-1] < self.best_val - 1e-12:
            self.best_val, self.since_best, res.best_epoch = res.val_mse[-1], 0, epoch
            return True
        self.since_best += 1
        return False

    def patience_spent(self) -> bool:
        if self.since_best >= self.patience:
            self.res.stop_reason = f"validation error not improved for {self.patience} epochs"
            return True
        return False


def train_lm(
    model: CorrectionMlp,
    x_train: torch.Tensor,
    t_train: torch.Tensor,
    x_val: torch.Tensor,
    t_val: torch.Tensor,
    *,
    max_epochs: int = 100,
    patience: int = 6,
    mu0: float = 1e-3,
    mu_dec: float = 0.1,
    mu_inc: float = 10.0,
    mu_max: float = 1e8,
    max_trials: int = 10,
    max_rows: int = 30000,
    chunk: int = 4096,
    seed: int = 0,
    progress: Any = None,
) -> TrainResult:
    """Levenberg-Marquardt with adaptive damping; trains `model` in place (best weights kept).

    Args:
        model: the network (float64 recommended).
        x_train, t_train: (N, F) features and (N,) normalised targets.
        x_val, t_val: validation rows for early stopping.
        max_epochs: LM iterations (one Jacobian each).
        patience: stop after this many epochs without a validation improvement.
        mu0, mu_dec, mu_inc, mu_max: damping start, factor on success, on failure, give-up value.
        max_trials: rejected steps allowed per epoch before giving up.
        max_rows: rows used for the Jacobian (a seeded random subset if more).
        chunk: rows per vmap'd Jacobian block (memory bound).
        seed: subsample seed.
        progress: optional callable(epoch, train_mse, val_mse).

    Returns:
        TrainResult with the damping history.
    """
    t0 = time.perf_counter()
    gen = torch.Generator().manual_seed(int(seed))
    if x_train.shape[0] > max_rows:
        idx = torch.randperm(x_train.shape[0], generator=gen)[:max_rows]
        xj, tj = x_train[idx], t_train[idx]
    else:
        xj, tj = x_train, t_train
    flat_of = _Flat(model)
    flat = flat_of.get()
    n_par = flat.numel()
    eye = torch.eye(n_par, dtype=flat.dtype)

    def one_row(p: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        return flat_of.forward(p, x.unsqueeze(0)).squeeze(0)

    jac_rows = vmap(jacrev(one_row), in_dims=(None, 0))
    res = TrainResult("lm")

    def sse(p: torch.Tensor) -> float:
        with torch.no_grad():
            return float(((flat_of.forward(p, xj) - tj) ** 2).mean())

    loss = sse(flat)
    log = _EpochLog(res, model, x_train, t_train, x_val, t_val, patience, progress)
    best_flat = flat.clone()
    mu = float(mu0)
    for epoch in range(1, max_epochs + 1):
        jtj = torch.zeros(n_par, n_par, dtype=flat.dtype)
        jtr = torch.zeros(n_par, dtype=flat.dtype)
        with torch.no_grad():
            for i in range(0, xj.shape[0], chunk):
                xb, tb = xj[i : i + chunk], tj[i : i + chunk]
                jb = jac_rows(flat, xb)
                rb = flat_of.forward(flat, xb) - tb
                jtj += jb.T @ jb
                jtr += jb.T @ rb
        jtj /= xj.shape[0]
        jtr /= xj.shape[0]
        took = False
        for _ in range(max_trials):
            try:
                delta = torch.linalg.solve(jtj + mu * eye, -jtr)
            except RuntimeError:
                delta = None
            new_loss = sse(flat + delta) if delta is not None else float("inf")
            res.trial_mu.append(mu)
            ok = bool(np.isfinite(new_loss) and new_loss < loss)
            res.accepted.append(ok)
            if ok:
                flat, loss, took = flat + delta, new_loss, True
                mu = max(mu * mu_dec, 1e-12)
                break
            mu *= mu_inc
            if mu > mu_max:
                break
        res.mu.append(mu)
        flat_of.set(flat)
        if log.end_epoch(epoch):
            best_flat = flat.clone()
        if not took:
            res.stop_reason = f"damping mu exceeded {mu_max:g} (no step lowers the error)"
            break
        if log.patience_spent():
            break
    else:
        res.stop_reason = f"max_epochs={max_epochs}"
    flat_of.set(best_flat)
    res.seconds = time.perf_counter() - t0
    return res


def train_adam(
    model: CorrectionMlp,
    x_train: torch.Tensor,
    t_train: torch.Tensor,
    x_val: torch.Tensor,
    t_val: torch.Tensor,
    *,
    max_epochs: int = 300,
    patience: int = 20,
    lr: float = 3e-3,
    batch_size: int = 256,
    max_rows_per_epoch: int = 30000,
    seed: int = 0,
    progress: Any = None,
) -> TrainResult:
    """Adam on mini-batches with early stopping; trains `model` in place (best weights kept).

    Args:
        max_rows_per_epoch: an epoch sees at most this many (random) training rows,
            so an epoch costs about the same as one LM epoch on `max_rows` rows.
        Others as in `train_lm`.
    """
    t0 = time.perf_counter()
    gen = torch.Generator().manual_seed(int(seed))
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    res = TrainResult("adam")
    log = _EpochLog(res, model, x_train, t_train, x_val, t_val, patience, progress)
    best_state = {k: v.clone() for k, v in model.state_dict().items()}
    n = x_train.shape[0]
    for epoch in range(1, max_epochs + 1):
        perm = torch.randperm(n, generator=gen)[: min(n, max_rows_per_epoch)]
        for i in range(0, perm.numel(), batch_size):
            b = perm[i : i + batch_size]
            opt.zero_grad()
            loss = ((model(x_train[b]) - t_train[b]) ** 2).mean()
            loss.backward()
            opt.step()
        if log.end_epoch(epoch):
            best_state = {k: v.clone() for k, v in model.state_dict().items()}
        if log.patience_spent():
            break
    else:
        res.stop_reason = f"max_epochs={max_epochs}"
    model.load_state_dict(best_state)
    res.seconds = time.perf_counter() - t0
    return res


def plot_learning_curve(result: TrainResult, path: Any, target_scale_m: float = 1.0) -> None:
    """PNG of training and validation RMSE (mm) per epoch; LM damping on a second axis."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = target_scale_m * 1000.0
    fig, ax = plt.subplots(figsize=(6, 4))
    ep = np.arange(len(result.train_mse))
    ax.semilogy(ep, np.sqrt(result.train_mse) * s, label="train")
    ax.semilogy(ep, np.sqrt(result.val_mse) * s, label="validation")
    ax.axvline(result.best_epoch, color="grey", ls=":", label=f"kept (epoch {result.best_epoch})")
    ax.set_xlabel("epoch")
    ax.set_ylabel("RMSE of the correction (mm)")
    ax.set_title(f"{result.algo}: {result.epochs} epochs, {result.seconds:.1f} s")
    if result.mu:
        ax2 = ax.twinx()
        ax2.semilogy(np.arange(1, len(result.mu) + 1), result.mu, color="tab:red", alpha=0.4, lw=1)
        ax2.set_ylabel("LM damping mu", color="tab:red")
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def dataset_tensors(ds: Any, features: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """(features (N, F), correction true - raw (N,)) of a data set, float64."""
    from cslam.ann.features import feature_matrix

    x = feature_matrix(features, ds["raw_m"], ds["intensity"], ds["angle_rad"], ds["incidence_est_rad"])
    return x, ds["true_m"].astype(np.float64) - ds["raw_m"].astype(np.float64)


def fit(
    ds_train: Any,
    ds_val: Any,
    *,
    features: tuple[str, ...],
    hidden: tuple[int, ...] = (16, 16),
    algo: str = "lm",
    seed: int = 0,
    progress: Any = None,
    **kw: Any,
) -> tuple[CorrectionMlp, Any, TrainResult]:
    """Normalise, build and train a model on data sets (see `cslam.ann.dataset`).

    Returns:
        (model, MlpConfig, TrainResult).

    Raises:
        ValueError: unknown algorithm, empty training or validation rows.
    """
    from cslam.ann.model import MlpConfig, build_model, fit_normalisation

    if algo not in ("lm", "adam"):
        raise ValueError(f"--algo must be 'lm' or 'adam', got {algo!r}")
    if len(ds_train) == 0 or len(ds_val) == 0:
        raise ValueError(f"need training and validation rows, got {len(ds_train)} and {len(ds_val)}")
    cfg = MlpConfig(features=tuple(features), hidden=tuple(hidden))
    x_tr, c_tr = dataset_tensors(ds_train, cfg.features)
    x_va, c_va = dataset_tensors(ds_val, cfg.features)
    fit_normalisation(cfg, x_tr, c_tr)
    model = build_model(cfg, seed)
    s = cfg.target_scale_m
    tensors = [torch.from_numpy(a) for a in (x_tr, c_tr / s, x_va, c_va / s)]
    trainer = train_lm if algo == "lm" else train_adam
    result = trainer(model, *tensors, seed=seed, progress=progress, **kw)
    return model, cfg, result
