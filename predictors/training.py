"""Training of the Eq. 4 networks: seeded, with a chronological validation split and early
stopping on the validation loss, CPU by default and CUDA when present.

Inputs are windows that are already scaled (``X`` of shape (N, T, C)); targets are state
indices (classification, cross-entropy) or the next scaled sample (regression, MSE). The
validation windows are the last ones of each segment of the training part (time order), with
a gap of ``T - 1`` windows in between so that no sample is shared with a training window.
"""

from __future__ import annotations

import copy
import math
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from predictors.models import ModelConfig, RecurrentEstimator, build_model

#: Optimisers of the search space (the study tunes the optimiser too).
OPTIMIZERS: tuple[str, ...] = ("adam", "adamw", "rmsprop", "sgd")
DEVICES: tuple[str, ...] = ("auto", "cpu", "cuda")


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings (learning rate per step, counts otherwise).

    ``epochs`` is the most epochs run; training stops earlier once the validation loss has not
    improved by ``min_delta`` (relative) for ``patience`` epochs (``patience=0``: never early).
    ``grad_clip`` bounds the gradient norm (0 disables). ``balanced_classes`` weights the
    cross-entropy by inverse class frequency (for rare fault labels).
    """

    learning_rate: float = 1e-3
    batch_size: int = 64
    epochs: int = 40
    optimizer: str = "adam"
    weight_decay: float = 0.0
    patience: int = 8
    min_delta: float = 1e-3
    val_fraction: float = 0.2
    grad_clip: float = 1.0
    balanced_classes: bool = False
    seed: int = 0
    device: str = "auto"

    def __post_init__(self) -> None:
        lr = self.learning_rate
        if not isinstance(lr, int | float) or not 0.0 < float(lr) <= 10.0:
            raise ValueError(f"learning_rate must be in (0, 10], got {lr!r}")
        for name, lo, hi in (
            ("batch_size", 1, 1 << 20),
            ("epochs", 1, 100_000),
            ("patience", 0, 100_000),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise ValueError(f"{name} must be an integer in {lo}..{hi}, got {value!r}")
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(f"optimizer must be one of {OPTIMIZERS}, got {self.optimizer!r}")
        if not isinstance(self.weight_decay, int | float) or not 0.0 <= self.weight_decay <= 1.0:
            raise ValueError(f"weight_decay must be in [0, 1], got {self.weight_decay!r}")
        if not isinstance(self.min_delta, int | float) or not 0.0 <= self.min_delta < 1.0:
            raise ValueError(f"min_delta must be in [0, 1), got {self.min_delta!r}")
        if not isinstance(self.val_fraction, int | float) or not 0.0 < self.val_fraction < 1.0:
            raise ValueError(f"val_fraction must be in (0, 1), got {self.val_fraction!r}")
        if not isinstance(self.grad_clip, int | float) or self.grad_clip < 0:
            raise ValueError(f"grad_clip must be >= 0, got {self.grad_clip!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be an integer >= 0, got {self.seed!r}")
        if self.device not in DEVICES:
            raise ValueError(f"device must be one of {DEVICES}, got {self.device!r}")

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return asdict(self)


@dataclass(frozen=True)
class EpochRecord:
    """One epoch's losses (scaled units) and, for classification, validation accuracy."""

    epoch: int
    train_loss: float
    val_loss: float
    val_accuracy: float | None
    wall_s: float


#: Called after every epoch; may raise (e.g. ``optuna.TrialPruned``) to stop training.
EpochCallback = Callable[[EpochRecord], None]


@dataclass
class TrainResult:
    """The trained network (best validation epoch restored) and its history."""

    model: RecurrentEstimator
    history: list[EpochRecord] = field(default_factory=list)
    best_epoch: int = 0
    best_val_loss: float = math.inf
    epochs_trained: int = 0
    stopped_early: bool = False
    wall_s: float = 0.0
    device: str = "cpu"


def resolve_device(device: str = "auto") -> torch.device:
    """``"auto"`` gives CUDA when available, else the CPU."""
    if device not in DEVICES:
        raise ValueError(f"device must be one of {DEVICES}, got {device!r}")
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device == "cuda" and not torch.cuda.is_available():
        raise ValueError("device='cuda' was asked for but torch sees no CUDA device")
    return torch.device(device)


def default_threads() -> int:
    """The CPUs this process may use, less those other processes keep busy (1-minute load
    average), at least 1 and at most 8: torch's threads slow down badly when they have to
    share cores with other busy processes."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cpus = os.cpu_count() or 1
    try:
        busy = os.getloadavg()[0]
    except (AttributeError, OSError):
        busy = 0.0
    return max(1, min(8, cpus - int(busy + 0.5)))


def set_threads(n: int | None = None) -> int:
    """Set torch's intra-op threads (default :func:`default_threads`); returns the number."""
    if n is None:
        n = default_threads()
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"threads must be an integer >= 1, got {n!r}")
    torch.set_num_threads(n)
    return n


def seed_everything(seed: int) -> None:
    """Seed torch's generators (CPU and CUDA): weights' initialisation and dropout."""
    torch.manual_seed(seed)


def chronological_split(
    groups: np.ndarray, val_fraction: float, gap: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Indices of training and validation windows: per group (segment), in time order, the
    last ``val_fraction`` go to validation, with ``gap`` windows dropped in between.

    Groups too short to give both parts stay whole in training. Raises ValueError when no
    validation window results.
    """
    g = np.asarray(groups)
    if g.ndim != 1 or g.size < 2:
        raise ValueError(f"groups must be 1-D with at least 2 windows, got shape {g.shape}")
    if not 0.0 < val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in (0, 1), got {val_fraction!r}")
    if gap < 0:
        raise ValueError(f"gap must be >= 0, got {gap}")
    train_parts: list[np.ndarray] = []
    val_parts: list[np.ndarray] = []
    for value in np.unique(g):
        idx = np.flatnonzero(g == value)
        n_val = int(round(idx.size * val_fraction))
        n_train = idx.size - n_val - gap
        if n_val < 1 or n_train < 1:
            train_parts.append(idx)
            continue
        train_parts.append(idx[:n_train])
        val_parts.append(idx[idx.size - n_val :])
    if not val_parts:
        raise ValueError(
            f"no validation windows: every segment is too short for val_fraction={val_fraction} "
            f"with a gap of {gap} windows"
        )
    return np.sort(np.concatenate(train_parts)), np.sort(np.concatenate(val_parts))


def _make_optimizer(model: nn.Module, cfg: TrainConfig) -> torch.optim.Optimizer:
    params = model.parameters()
    if cfg.optimizer == "adam":
        return torch.optim.Adam(params, lr=cfg.learning_rate, weight_decay=cfg.weight_decay)
    if cfg.optimizer == "adamw":
        return torch.optim.AdamW(params, lr=cfg.learning_rate, weight_decay=cfg.weight_decay)
    if cfg.optimizer == "rmsprop":
        return torch.optim.RMSprop(params, lr=cfg.learning_rate, weight_decay=cfg.weight_decay)
    return torch.optim.SGD(
        params, lr=cfg.learning_rate, momentum=0.9, nesterov=True, weight_decay=cfg.weight_decay
    )


def _check_data(model_config: ModelConfig, X: np.ndarray, y: np.ndarray) -> None:
    if X.ndim != 3 or X.shape[2] != model_config.n_inputs or X.shape[0] < 2:
        raise ValueError(f"X must have shape (N >= 2, T, {model_config.n_inputs}), got {X.shape}")
    if not np.all(np.isfinite(X)):
        raise ValueError("X must be finite (no NaN or inf)")
    if model_config.task == "classification":
        if y.shape != (X.shape[0],) or not np.issubdtype(y.dtype, np.integer):
            raise ValueError(f"y must be integer labels of shape ({X.shape[0]},), got {y.shape}")
        if y.min() < 0 or y.max() >= model_config.n_outputs:
            raise ValueError(f"labels must be in 0..{model_config.n_outputs - 1}")
    else:
        if y.shape != (X.shape[0], model_config.n_outputs):
            raise ValueError(
                f"y must have shape ({X.shape[0]}, {model_config.n_outputs}), got {y.shape}"
            )
        if not np.all(np.isfinite(y)):
            raise ValueError("y must be finite (no NaN or inf)")


@torch.no_grad()
def predict_batches(
    model: RecurrentEstimator, X: np.ndarray | torch.Tensor, batch_size: int = 2048
) -> np.ndarray:
    """Raw outputs (logits or scaled samples) for windows ``X`` (N, T, C), in eval mode."""
    device = next(model.parameters()).device
    was_training = model.training
    model.eval()
    xs = torch.as_tensor(X, dtype=torch.float32)
    outs = [
        model(xs[i : i + batch_size].to(device)).cpu() for i in range(0, xs.shape[0], batch_size)
    ]
    model.train(was_training)
    if not outs:
        return np.zeros((0, model.config.n_outputs), dtype=np.float32)
    return torch.cat(outs).numpy()


def _evaluate(
    model: RecurrentEstimator, X: torch.Tensor, y: torch.Tensor, loss_fn: nn.Module, bs: int
) -> tuple[float, float | None]:
    out = torch.as_tensor(predict_batches(model, X, max(bs, 1024)), device=y.device)
    loss = float(loss_fn(out, y))
    if model.config.task == "classification":
        return loss, float((out.argmax(dim=1) == y).float().mean())
    return loss, None


def train_model(
    model_config: ModelConfig,
    X: np.ndarray,
    y: np.ndarray,
    config: TrainConfig | None = None,
    *,
    groups: np.ndarray | None = None,
    gap: int | None = None,
    callback: EpochCallback | None = None,
    progress: bool = False,
    desc: str = "train",
    augment: Callable[[torch.Tensor], torch.Tensor] | None = None,
) -> TrainResult:
    """Train an Eq. 4 network on windows ``X`` and targets ``y``.

    ``groups`` (segment id per window, default one segment) and ``gap`` (default ``T - 1``)
    define the chronological validation split. The same seed on the same device gives the same
    weights. ``callback`` sees every epoch's record and may raise to stop (pruning).
    ``augment`` maps each training batch's inputs to the inputs the network is trained on
    (e.g. :class:`~predictors.augment.Augmenter`); validation windows are never passed to it.
    """
    cfg = config or TrainConfig()
    X = np.asarray(X, dtype=np.float32)
    y = np.asarray(y)
    _check_data(model_config, X, y)
    groups = np.zeros(X.shape[0], dtype=np.int64) if groups is None else np.asarray(groups)
    if groups.shape != (X.shape[0],):
        raise ValueError(f"groups must have shape ({X.shape[0]},), got {groups.shape}")
    gap = X.shape[1] - 1 if gap is None else gap
    tr_idx, va_idx = chronological_split(groups, cfg.val_fraction, gap)

    device = resolve_device(cfg.device)
    seed_everything(cfg.seed)
    model = build_model(model_config).to(device)
    optimizer = _make_optimizer(model, cfg)
    classification = model_config.task == "classification"
    y_dtype = torch.int64 if classification else torch.float32
    x_tr = torch.as_tensor(X[tr_idx], device=device)
    y_tr = torch.as_tensor(y[tr_idx], dtype=y_dtype, device=device)
    x_va = torch.as_tensor(X[va_idx], device=device)
    y_va = torch.as_tensor(y[va_idx], dtype=y_dtype, device=device)
    if classification:
        weight = None
        if cfg.balanced_classes:
            counts = np.bincount(y[tr_idx], minlength=model_config.n_outputs).astype(np.float64)
            w = np.where(counts > 0, counts.sum() / np.maximum(counts, 1) / counts.size, 0.0)
            weight = torch.as_tensor(w, dtype=torch.float32, device=device)
        loss_fn: nn.Module = nn.CrossEntropyLoss(weight=weight)
    else:
        loss_fn = nn.MSELoss()
    gen = torch.Generator().manual_seed(cfg.seed)

    result = TrainResult(model=model, device=str(device))
    best_state = copy.deepcopy(model.state_dict())
    since_best = 0
    start = time.perf_counter()
    bar = tqdm(range(1, cfg.epochs + 1), desc=desc, disable=not progress, leave=False)
    try:
        for epoch in bar:
            model.train()
            perm = torch.randperm(x_tr.shape[0], generator=gen).to(device)
            total, count = 0.0, 0
            for i in range(0, perm.numel(), cfg.batch_size):
                b = perm[i : i + cfg.batch_size]
                optimizer.zero_grad(set_to_none=True)
                xb = x_tr[b] if augment is None else augment(x_tr[b])
                loss = loss_fn(model(xb), y_tr[b])
                loss.backward()
                if cfg.grad_clip > 0:
                    nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
                optimizer.step()
                total += float(loss.detach()) * b.numel()
                count += b.numel()
            train_loss = total / max(count, 1)
            val_loss, val_acc = _evaluate(model, x_va, y_va, loss_fn, cfg.batch_size)
            if not math.isfinite(train_loss) or not math.isfinite(val_loss):
                val_loss = math.inf
            record = EpochRecord(epoch, train_loss, val_loss, val_acc, time.perf_counter() - start)
            result.history.append(record)
            result.epochs_trained = epoch
            if val_loss < result.best_val_loss * (1.0 - cfg.min_delta) or (
                result.best_val_loss == math.inf and math.isfinite(val_loss)
            ):
                result.best_val_loss = val_loss
                result.best_epoch = epoch
                best_state = copy.deepcopy(model.state_dict())
                since_best = 0
            else:
                since_best += 1
            bar.set_postfix(val_loss=f"{val_loss:.4g}", best=result.best_epoch)
            if callback is not None:
                callback(record)
            if not math.isfinite(train_loss):
                result.stopped_early = True
                break
            if cfg.patience and since_best >= cfg.patience and epoch < cfg.epochs:
                result.stopped_early = True
                break
    finally:
        bar.close()
    model.load_state_dict(best_state)
    model.eval()
    result.wall_s = time.perf_counter() - start
    return result
