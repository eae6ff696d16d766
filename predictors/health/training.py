"""Training of the health estimator: lives (the periods from an episode's start or a
maintenance to the next stop) are the sequences, batched with padding, Adam on
:func:`predictors.health.model.health_loss` with a cosine learning-rate decay, early stopping
on the validation robots' loss.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from predictors.health.dataset import RUL_CAP_S, RUL_FLOOR_S, HealthDataset
from predictors.health.estimator import HealthEstimator, HealthSpec
from predictors.health.inputs import recorded_inputs
from predictors.health.model import HEALTH_LAYERS, HealthConfig, HealthNet, health_loss


@dataclass(frozen=True)
class HealthHyperParams:
    """One point of the search: layer, inner encoder, the two widths, dropout, learning rate
    [1/step], epochs, lives per batch, early stopping's patience [epochs], the
    self-calibration's ``reference_steps`` [periods] (None: absolute currents only;
    :mod:`predictors.health.inputs`) and ``rul_balance``: weight each (period, joint)'s log-RUL
    loss so that every band of :data:`RUL_BALANCE_EDGES_S` counts alike in the training lives
    (:func:`rul_band_weights`). Pairs with a minute or less left are a few per cent of the
    data, and they are the ones a call for maintenance turns on. ``pace_augment`` adds every
    training life again at each of these paces (integers >= 2): every k-th period from a random
    first one, so that the wear grows k times as fast per period and the RUL labels are a k-th
    (a joint whose wear does not grow keeps the cap); the estimate should not lean on how fast
    the training robots happened to wear. Validation lives keep their own pace."""

    layer: str = "lstm"
    inner: str = "pool"
    inner_hidden: int = 24
    outer_hidden: int = 48
    dropout: float = 0.1
    learning_rate: float = 3e-3
    epochs: int = 30
    batch_size: int = 8
    patience: int = 15
    reference_steps: int | None = 5
    rul_balance: bool = False
    pace_augment: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if self.layer not in HEALTH_LAYERS:
            raise ValueError(f"layer must be one of {HEALTH_LAYERS}, got {self.layer!r}")
        for name in ("epochs", "batch_size", "patience"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
        if not (isinstance(self.learning_rate, float | int) and 0 < self.learning_rate <= 1):
            raise ValueError(f"learning_rate must be in (0, 1], got {self.learning_rate!r}")
        k = self.reference_steps
        if k is not None and (isinstance(k, bool) or not isinstance(k, int) or k < 1):
            raise ValueError(f"reference_steps must be None or an integer >= 1, got {k!r}")
        if not isinstance(self.rul_balance, bool):
            raise ValueError(f"rul_balance must be True or False, got {self.rul_balance!r}")
        paces = tuple(self.pace_augment)
        if any(isinstance(k, bool) or not isinstance(k, int) or k < 2 for k in paces) or len(
            set(paces)
        ) < len(paces):
            raise ValueError(
                f"pace_augment must be distinct integers >= 2, got {self.pace_augment!r}"
            )
        object.__setattr__(self, "pace_augment", paces)


@dataclass
class HealthFit:
    """A fit's estimator and per-epoch ``history`` of (train loss, validation loss)."""

    estimator: HealthEstimator
    history: list[tuple[float, float]] = field(default_factory=list)
    best_val_loss: float = math.inf
    best_epoch: int = 0
    wall_s: float = 0.0


#: Upper edges of the RUL bands that ``rul_balance`` weights alike [s]; the last band holds the
#: capped labels (a joint whose wear does not grow).
RUL_BALANCE_EDGES_S = (15.0, 30.0, 60.0, 120.0, 300.0, RUL_CAP_S)


def rul_band_weights(train: HealthDataset) -> np.ndarray:
    """Per band of :data:`RUL_BALANCE_EDGES_S` (and the capped labels beyond), the weight
    that gives every band the same total over ``train``'s running (period, joint) pairs,
    their mean weight 1; a band with no pair gets 1."""
    bands = np.digitize(train.rul_s[~train.stop], RUL_BALANCE_EDGES_S)
    counts = np.bincount(bands.ravel(), minlength=len(RUL_BALANCE_EDGES_S) + 1).astype(float)
    present = counts > 0
    weights = np.ones_like(counts)
    weights[present] = counts[present].sum() / (present.sum() * counts[present])
    return weights


def _lives(ds: HealthDataset) -> list[np.ndarray]:
    life = ds.life
    return [np.flatnonzero(life == lid) for lid in np.unique(life[life >= 0])]


class _Batches:
    """The lives of a data set as padded tensors: scaled ``x``, speed, targets and mask; with
    ``paces`` (and ``rng`` for their first periods) each life also at every pace
    (:class:`HealthHyperParams`' ``pace_augment``)."""

    def __init__(
        self,
        ds: HealthDataset,
        inputs: np.ndarray,
        mean: np.ndarray,
        std: np.ndarray,
        band_weights: np.ndarray | None = None,
        paces: tuple[int, ...] = (),
        rng: np.random.Generator | None = None,
    ):
        own = _lives(ds)
        self.lives, self.paces = list(own), [1] * len(own)
        for k in paces:
            for idx in own:
                first = int(rng.integers(k)) if rng is not None else 0
                if len(idx) > first:
                    self.lives.append(idx[first::k])
                    self.paces.append(k)
        self.z = ((inputs - mean) / std).astype(np.float32)
        self.ds = ds
        self.band_weights = band_weights

    def _rul_s(self, idx: np.ndarray, pace: int) -> np.ndarray:
        """The RUL labels of a life's periods at ``pace``: a ``pace``-th, the cap kept."""
        rul = self.ds.rul_s[idx]
        return rul if pace == 1 else np.where(rul >= RUL_CAP_S, rul, rul / pace)

    def batch(self, which: list[int]) -> tuple[torch.Tensor, ...]:
        lives = [self.lives[i] for i in which]
        paces = [self.paces[i] for i in which]
        n = max(len(idx) for idx in lives)
        b, s, c = len(lives), self.z.shape[1], self.z.shape[2]
        x = np.zeros((b, n, s, c), np.float32)
        speed = np.zeros((b, n), np.float32)
        wear = np.zeros((b, n, 4), np.float32)
        log_rul = np.zeros((b, n, 4), np.float32)
        rul_weight = np.zeros((b, n, 4), np.float32)
        ob = np.zeros((b, n, 4), np.float32)
        mask = np.zeros((b, n), bool)
        for k, (idx, pace) in enumerate(zip(lives, paces, strict=True)):
            m = len(idx)
            rul = self._rul_s(idx, pace)
            x[k, :m], speed[k, :m] = self.z[idx], self.ds.speed[idx]
            wear[k, :m], log_rul[k, :m] = self.ds.wear[idx], np.log(np.maximum(rul, RUL_FLOOR_S))
            if self.band_weights is None:
                rul_weight[k, :m] = 1.0
            else:
                rul_weight[k, :m] = self.band_weights[np.digitize(rul, RUL_BALANCE_EDGES_S)]
            ob[k, :m], mask[k, :m] = self.ds.obstruction[idx], True
        arrays = (x, speed, wear, log_rul, ob, mask, rul_weight)
        return tuple(torch.from_numpy(a) for a in arrays)


def _loss(model: HealthNet, batches: _Batches, order: list[int], size: int) -> float:
    total, weight = 0.0, 0
    with torch.no_grad():
        for start in range(0, len(order), size):
            x, speed, wear, log_rul, ob, mask, rul_w = batches.batch(order[start : start + size])
            out, _ = model(x, speed)
            n = int(mask.sum())
            total += float(health_loss(out, wear, log_rul, ob, mask, rul_w)) * n
            weight += n
    return total / max(weight, 1)


def channel_scaling(inputs: np.ndarray, stop: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-input mean and standard deviation of the samples of the running periods."""
    x = inputs[~stop].reshape(-1, inputs.shape[2]).astype(np.float64)
    return x.mean(axis=0), np.maximum(x.std(axis=0), 1e-6)


def fit_health(
    train: HealthDataset,
    validation: HealthDataset,
    hp: HealthHyperParams,
    *,
    seed: int = 0,
    callback: Callable[[int, float], None] | None = None,
    facts: dict | None = None,
) -> HealthFit:
    """Train on ``train``'s lives and keep the weights of the epoch with the lowest loss on
    ``validation``'s (other robots); ``callback(epoch, val_loss)`` after every epoch may raise
    to stop the fit (a pruner)."""
    if train.channel_names != validation.channel_names:
        raise ValueError("training and validation data sets must have the same channels")
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)

    def inputs(ds: HealthDataset) -> np.ndarray:
        return recorded_inputs(ds.x, ds.speed, ds.stop, ds.episode, hp.reference_steps)

    train_inputs, val_inputs = inputs(train), inputs(validation)
    mean, std = channel_scaling(train_inputs, train.stop)
    config = HealthConfig(
        layer=hp.layer,
        inner=hp.inner,
        n_inputs=train_inputs.shape[2],
        inner_hidden=hp.inner_hidden,
        outer_hidden=hp.outer_hidden,
        dropout=hp.dropout,
    )
    model = HealthNet(config)
    with torch.no_grad():  # the median starts at the training lives' mean log-RUL
        log_rul = np.log(np.maximum(train.rul_s[~train.stop], RUL_FLOOR_S))
        model.head.bias.view(4, -1)[:, 1] = float(log_rul.mean())
    opt = torch.optim.Adam(model.parameters(), lr=hp.learning_rate)
    # the rate falls along a cosine to a tenth over the epochs: late epochs settle
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, hp.epochs, hp.learning_rate / 10)
    band_weights = rul_band_weights(train) if hp.rul_balance else None
    tr = _Batches(train, train_inputs, mean, std, band_weights, hp.pace_augment, rng)
    va = _Batches(validation, val_inputs, mean, std, band_weights)
    if not tr.lives or not va.lives:
        raise ValueError("training and validation data sets must each hold at least one life")
    va_order = sorted(range(len(va.lives)), key=lambda i: len(va.lives[i]))
    best_state, fit = None, HealthFit(estimator=None)  # type: ignore[arg-type]
    start, since_best = time.perf_counter(), 0
    for epoch in range(1, hp.epochs + 1):
        model.train()
        # lives of similar length share a batch (less padding); batches in random order
        order = sorted(rng.permutation(len(tr.lives)), key=lambda i: len(tr.lives[i]) // 50)
        chunks = [order[i : i + hp.batch_size] for i in range(0, len(order), hp.batch_size)]
        train_total = 0.0
        for j in rng.permutation(len(chunks)):
            x, speed, wear, log_rul, ob, mask, rul_w = tr.batch(list(chunks[j]))
            out, _ = model(x, speed)
            loss = health_loss(out, wear, log_rul, ob, mask, rul_w)
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
            opt.step()
            train_total += float(loss.detach())
        sched.step()
        model.eval()
        val = _loss(model, va, va_order, 16)
        fit.history.append((train_total / len(chunks), val))
        if val < fit.best_val_loss:
            fit.best_val_loss, fit.best_epoch, since_best = val, epoch, 0
            best_state = {k: v.clone() for k, v in model.state_dict().items()}
        else:
            since_best += 1
        if callback is not None:
            callback(epoch, val)
        if since_best >= hp.patience or not math.isfinite(val):
            break
    if best_state is not None:
        model.load_state_dict(best_state)
    raw = train.meta
    spec = HealthSpec(
        config=config,
        mean=tuple(float(v) for v in mean),
        std=tuple(float(v) for v in std),
        channel_names=train.channel_names,
        filter_n=train.filter_n,
        period_s=train.period_s,
        sensor_mode=raw.get("sensor_mode"),
        jitter=tuple(raw.get("jitter", ())),
        reference_steps=hp.reference_steps,
        command=bool(raw.get("command", False)),
        hyperparams=dataclasses.asdict(hp),
        facts={
            "best_val_loss": fit.best_val_loss,
            "best_epoch": fit.best_epoch,
            "seed": seed,
            **(facts or {}),
        },
    )
    fit.estimator = HealthEstimator(model, spec)
    fit.wall_s = time.perf_counter() - start
    return fit


__all__ = [
    "RUL_BALANCE_EDGES_S",
    "HealthFit",
    "HealthHyperParams",
    "channel_scaling",
    "fit_health",
    "rul_band_weights",
]
