"""The health estimator's network: the study's Eq. 4 over two time scales.

Within a decision period an inner encoder turns the period's scaled filtered samples into one
period summary: a recurrent layer (``inner="recurrent"``, its last output joined with its mean
output) or a pooled one (``inner="pool"``: ``PReLU(Linear(.))`` of every sample, its mean
and maximum over the period, a fraction of the cost, which still sees how the channels of
one sample relate, such as a current and the commanded velocity); across
the periods since the last maintenance an outer recurrent layer reads the summaries with the
speed setting, and its hidden state is carried from period to period and reset at a
maintenance. The head is Eq. 4's, ``Linear(Dropout(PReLU(h)))``, with per joint:

* wear in [0, 1] (a sigmoid);
* the remaining useful life as three quantiles (:data:`QUANTILES`) of ``log(RUL / 1 s)``,
  ordered by construction (the median plus and minus softplus widths);
* an obstruction logit.

Layers ``"rnn"``, ``"lstm"`` or ``"gru"``; every part is causal, so the estimator streams.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn
from torch.nn import functional as F

#: Recurrent layers of the health estimator.
HEALTH_LAYERS: tuple[str, ...] = ("rnn", "lstm", "gru")
#: Inner encoders of a period's samples.
INNER_KINDS: tuple[str, ...] = ("pool", "recurrent")
#: Quantile levels of the remaining useful life, in output order.
QUANTILES: tuple[float, float, float] = (0.05, 0.5, 0.95)
N_JOINTS = 4
#: Outputs per joint: wear, three RUL quantiles, obstruction logit.
OUTPUTS_PER_JOINT = 5
#: Features each period adds to its summary for the outer layer: the speed setting.
N_PERIOD_FEATURES = 1


def _check_int(name: str, value: object, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ValueError(f"{name} must be an integer in {lo}..{hi}, got {value!r}")
    return value


@dataclass(frozen=True)
class HealthConfig:
    """Sizes of the network (counts, no units): ``n_inputs`` channels per sample,
    ``inner_hidden`` and ``outer_hidden`` the two layers' widths, ``dropout`` before the head."""

    layer: str = "lstm"
    inner: str = "pool"
    n_inputs: int = 8
    inner_hidden: int = 24
    outer_hidden: int = 48
    dropout: float = 0.1

    def __post_init__(self) -> None:
        if self.layer not in HEALTH_LAYERS:
            raise ValueError(f"layer must be one of {HEALTH_LAYERS}, got {self.layer!r}")
        if self.inner not in INNER_KINDS:
            raise ValueError(f"inner must be one of {INNER_KINDS}, got {self.inner!r}")
        _check_int("n_inputs", self.n_inputs, 1, 4096)
        _check_int("inner_hidden", self.inner_hidden, 1, 4096)
        _check_int("outer_hidden", self.outer_hidden, 1, 4096)
        if not isinstance(self.dropout, int | float) or not 0.0 <= float(self.dropout) < 1.0:
            raise ValueError(f"dropout must be a number in [0, 1), got {self.dropout!r}")
        object.__setattr__(self, "dropout", float(self.dropout))

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> HealthConfig:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown health config keys {unknown}; known: {sorted(known)}")
        return cls(**data)


def _cell(layer: str, n_in: int, hidden: int) -> nn.Module:
    kinds = {"rnn": nn.RNN, "lstm": nn.LSTM, "gru": nn.GRU}
    return kinds[layer](input_size=n_in, hidden_size=hidden, batch_first=True)


@dataclass
class HealthOutputs:
    """The network's outputs per period: ``wear`` (..., 4) in [0, 1]; ``log_rul`` (..., 4, 3)
    quantiles of log(RUL / 1 s); ``obstruction_logit`` (..., 4)."""

    wear: torch.Tensor
    log_rul: torch.Tensor
    obstruction_logit: torch.Tensor


class HealthNet(nn.Module):
    """The two-scale network (module docstring)."""

    def __init__(self, config: HealthConfig) -> None:
        super().__init__()
        self.config = config
        if config.inner == "pool":
            self.inner: nn.Module = nn.Linear(config.n_inputs, config.inner_hidden)
            self.inner_act = nn.PReLU()
        else:
            self.inner = _cell(config.layer, config.n_inputs, config.inner_hidden)
        width = 2 * config.inner_hidden
        self.outer = _cell(config.layer, width + N_PERIOD_FEATURES, config.outer_hidden)
        self.act = nn.PReLU()
        self.drop = nn.Dropout(config.dropout)
        self.head = nn.Linear(config.outer_hidden, N_JOINTS * OUTPUTS_PER_JOINT)

    def summarise(self, x: torch.Tensor, speed: torch.Tensor) -> torch.Tensor:
        """Period summaries (N, width + 1) of periods ``x`` (N, samples, channels) and their
        speed settings (N,): the inner encoder (a recurrent one from a zero state in every
        period), joined by the speed."""
        if self.config.inner == "pool":
            h = self.inner_act(self.inner(x))
            return torch.cat([h.mean(dim=1), h.amax(dim=1), speed[:, None]], dim=-1)
        out, _ = self.inner(x)
        return torch.cat([out[:, -1], out.mean(dim=1), speed[:, None]], dim=-1)

    def head_outputs(self, h: torch.Tensor) -> HealthOutputs:
        """Eq. 4's head on outer states ``h`` (..., outer_hidden)."""
        y = self.head(self.drop(self.act(h)))
        y = y.reshape(*y.shape[:-1], N_JOINTS, OUTPUTS_PER_JOINT)
        median = y[..., 1]
        low = median - F.softplus(y[..., 2])
        high = median + F.softplus(y[..., 3])
        return HealthOutputs(
            wear=torch.sigmoid(y[..., 0]),
            log_rul=torch.stack([low, median, high], dim=-1),
            obstruction_logit=y[..., 4],
        )

    def forward(
        self, x: torch.Tensor, speed: torch.Tensor, state: Any = None
    ) -> tuple[HealthOutputs, Any]:
        """Sequences of periods: ``x`` (B, P, samples, channels), ``speed`` (B, P); every
        sequence is one life from its first period on (``state`` None) or goes on from
        ``state``. Returns the outputs (B, P, ...) and the outer state after the last period."""
        if x.ndim != 4 or x.shape[-1] != self.config.n_inputs:
            raise ValueError(
                f"x must have shape (batch, periods, samples, {self.config.n_inputs}), got "
                f"{tuple(x.shape)}"
            )
        b, p, s, c = x.shape
        summary = self.summarise(x.reshape(b * p, s, c), speed.reshape(b * p))
        h, state = self.outer(summary.reshape(b, p, -1), state)
        return self.head_outputs(h), state


def pinball(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Quantile (pinball) loss of ``pred`` (..., 3) at :data:`QUANTILES` for ``target`` (...)."""
    q = torch.tensor(QUANTILES, dtype=pred.dtype, device=pred.device)
    err = target[..., None] - pred
    return torch.maximum(q * err, (q - 1.0) * err).sum(dim=-1)


#: Weight of the wear's squared error in the loss: an RMSE of 0.04 then costs about what a
#: fair quantile fit of the log-RUL does.
WEAR_WEIGHT = 100.0


def health_loss(
    out: HealthOutputs,
    wear: torch.Tensor,
    log_rul: torch.Tensor,
    obstruction: torch.Tensor,
    mask: torch.Tensor,
    rul_weight: torch.Tensor | None = None,
) -> torch.Tensor:
    """The training loss, a mean over the periods ``mask`` keeps (..., bool): weighted wear
    MSE, the log-RUL quantiles' pinball loss (each joint's weighted by ``rul_weight`` (..., 4)
    where given) and the obstructions' binary cross-entropy, each a mean over joints."""
    m = mask.to(out.wear.dtype)
    rul_terms = pinball(out.log_rul, log_rul)
    if rul_weight is not None:
        rul_terms = rul_terms * rul_weight
    per_period = (
        WEAR_WEIGHT * ((out.wear - wear) ** 2).mean(-1)
        + rul_terms.mean(-1)
        + F.binary_cross_entropy_with_logits(
            out.obstruction_logit, obstruction, reduction="none"
        ).mean(-1)
    )
    return (per_period * m).sum() / m.sum().clamp_min(1.0)


__all__ = [
    "HEALTH_LAYERS",
    "INNER_KINDS",
    "QUANTILES",
    "HealthConfig",
    "HealthNet",
    "HealthOutputs",
    "health_loss",
    "pinball",
]
