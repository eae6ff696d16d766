"""The study's recurrent state estimator (Eq. 4): ``y = Linear(Dropout(PReLU(Layer(f(x)))))``.

``f(x)`` is the anti-pulse-filtered, per-channel scaled current sequence; ``Layer`` is a
recurrent layer (RNN, LSTM or bidirectional LSTM). A classification head gives one logit per
motion state, a regression head the next filtered sample of every channel.

The study reads the layer's output at the window's end (``readout="last"``). A causal cell's
last output is dominated by the last samples, so it hardly compares the window's start with
its end (which is where the speed of a move shows); ``readout="last_mean"`` joins the mean of
the outputs over the window to it. That readout needs the whole window, so such a model runs
on a sliding window instead of streaming. ``input_diff`` feeds the cell each scaled sample
together with its change from the previous one (times :data:`DIFF_GAIN`), a causal part of
``f(x)`` that puts the slope of the current, which the speed sets, in front of the cell.

``front_channels > 0`` puts a learned front-end (:mod:`predictors.front_end`: strided causal
convolutions) between ``f(x)``'s samples and the cell, so that a window of a fast log spans
several electrical periods in few cell steps. It is off by default (the study's models); a
model with it runs on a sliding window rather than streaming.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from predictors.front_end import FRONT_END_OFF, ConvFrontEnd, FrontEndConfig

#: Recurrent layers of Eq. 4.
LAYER_TYPES: tuple[str, ...] = ("rnn", "lstm", "bilstm")
#: Heads: state classification (cross-entropy) or next-step regression (MSE).
TASKS: tuple[str, ...] = ("classification", "regression")
#: Display names used in reports and results (``BO-`` is prefixed for tuned models).
LAYER_DISPLAY: dict[str, str] = {"rnn": "RNN", "lstm": "LSTM", "bilstm": "BiLSTM"}
#: What the head reads: the window's last output (Eq. 4), or that joined with the window mean.
READOUTS: tuple[str, ...] = ("last", "last_mean")
#: Gain on the sample-to-sample change of the scaled inputs: filtered currents change little
#: from one sample to the next, the gain brings those changes to the order of the samples.
DIFF_GAIN = 5.0


def validate_layer(layer: object) -> str:
    """Return the lower-case layer name if it is one of :data:`LAYER_TYPES`, else raise."""
    name = str(layer).lower() if isinstance(layer, str) else layer
    if name not in LAYER_TYPES:
        raise ValueError(f"layer must be one of {LAYER_TYPES}, got {layer!r}")
    return name


def validate_task(task: object) -> str:
    """Return ``task`` if it is one of :data:`TASKS`, else raise ValueError."""
    if task not in TASKS:
        raise ValueError(f"task must be one of {TASKS}, got {task!r}")
    return str(task)


def validate_readout(readout: object) -> str:
    """Return ``readout`` if it is one of :data:`READOUTS`, else raise ValueError."""
    if readout not in READOUTS:
        raise ValueError(f"readout must be one of {READOUTS}, got {readout!r}")
    return str(readout)


def _check_int(name: str, value: object, lo: int, hi: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ValueError(f"{name} must be an integer in {lo}..{hi}, got {value!r}")


@dataclass(frozen=True)
class ModelConfig:
    """Architecture of one estimator (sizes are counts; no physical units).

    ``n_inputs`` is the number of current channels, ``n_outputs`` the number of states
    (classification) or channels (regression). ``residual`` makes a regressor predict the
    change from the last input sample instead of the sample itself (same Eq. 4 network, the
    last scaled input is added to its output). ``readout`` is one of :data:`READOUTS`;
    ``input_diff`` adds each input's change from the previous sample as inputs.
    ``front_channels``, ``front_kernel``, ``front_stride`` and ``front_layers`` are the
    :class:`~predictors.front_end.FrontEndConfig` (``front_channels=0``: no front-end).
    """

    layer: str = "lstm"
    task: str = "classification"
    n_inputs: int = 4
    n_outputs: int = 6
    hidden_size: int = 256
    num_layers: int = 1
    dropout: float = 0.2
    residual: bool = False
    readout: str = "last"
    input_diff: bool = False
    front_channels: int = FRONT_END_OFF
    front_kernel: int = 4
    front_stride: int = 2
    front_layers: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "layer", validate_layer(self.layer))
        _ = self.front_end  # validates the front-end's sizes
        validate_task(self.task)
        validate_readout(self.readout)
        if not isinstance(self.input_diff, bool):
            raise ValueError(f"input_diff must be True or False, got {self.input_diff!r}")
        _check_int("n_inputs", self.n_inputs, 1, 4096)
        _check_int("n_outputs", self.n_outputs, 1, 4096)
        _check_int("hidden_size", self.hidden_size, 1, 8192)
        _check_int("num_layers", self.num_layers, 1, 16)
        if not isinstance(self.dropout, int | float) or not 0.0 <= float(self.dropout) < 1.0:
            raise ValueError(f"dropout must be a number in [0, 1), got {self.dropout!r}")
        object.__setattr__(self, "dropout", float(self.dropout))
        if not isinstance(self.residual, bool):
            raise ValueError(f"residual must be True or False, got {self.residual!r}")
        if self.residual and self.task != "regression":
            raise ValueError("residual=True needs task='regression'")
        if self.residual and self.n_outputs != self.n_inputs:
            raise ValueError(
                f"residual=True needs n_outputs == n_inputs, got {self.n_outputs} "
                f"and {self.n_inputs}"
            )

    @property
    def front_end(self) -> FrontEndConfig:
        """The front-end's sizes (``enabled`` is False for the study's plain models)."""
        return FrontEndConfig(
            self.front_channels, self.front_kernel, self.front_stride, self.front_layers
        )

    @property
    def causal(self) -> bool:
        """True for models that can run streaming with carried state: an RNN or LSTM read at
        the last step, without a front-end."""
        return self.layer != "bilstm" and self.readout == "last" and not self.front_end.enabled

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ModelConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise ValueError."""
        if not isinstance(data, dict):
            raise ValueError(f"model config must be a dict, got {type(data).__name__}")
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown model config keys {unknown}; known: {sorted(known)}")
        return cls(**data)


class RecurrentEstimator(nn.Module):
    """Eq. 4 on a batch of windows ``(B, T, C)``: one output per window from its last step.

    For the bidirectional LSTM the window's summary is the forward direction's last output
    joined with the backward direction's output at the first step (each has then seen the
    whole window). ``readout="last_mean"`` joins the mean output over the window to that.
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        inter_dropout = config.dropout if config.num_layers > 1 else 0.0
        width_in = config.n_inputs * (2 if config.input_diff else 1)
        front = config.front_end
        self.front: ConvFrontEnd | None = None
        if front.enabled:
            self.front = ConvFrontEnd(width_in, front)
            width_in = front.channels
        kwargs = dict(
            input_size=width_in,
            hidden_size=config.hidden_size,
            num_layers=config.num_layers,
            batch_first=True,
            dropout=inter_dropout,
        )
        if config.layer == "rnn":
            self.layer: nn.Module = nn.RNN(nonlinearity="tanh", **kwargs)
        else:
            self.layer = nn.LSTM(bidirectional=config.layer == "bilstm", **kwargs)
        width = config.hidden_size * (2 if config.layer == "bilstm" else 1)
        if config.readout == "last_mean":
            width *= 2
        self.act = nn.PReLU()
        self.drop = nn.Dropout(config.dropout)
        self.head = nn.Linear(width, config.n_outputs)

    def _check_input(self, x: torch.Tensor) -> None:
        if x.ndim != 3 or x.shape[-1] != self.config.n_inputs or x.shape[1] < 1:
            raise ValueError(
                f"x must have shape (batch, time >= 1, {self.config.n_inputs}), "
                f"got {tuple(x.shape)}"
            )

    def _readout(self, features: torch.Tensor) -> torch.Tensor:
        return self.head(self.drop(self.act(features)))

    def layer_inputs(self, x: torch.Tensor) -> torch.Tensor:
        """What the recurrent layer reads: ``x``, with ``input_diff`` joined by its change from
        the sample before (none at the first), through the front-end when there is one."""
        if self.config.input_diff:
            change = torch.diff(x, dim=1, prepend=x[:, :1])
            x = torch.cat([x, DIFF_GAIN * change], dim=-1)
        return x if self.front is None else self.front(x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Logits (classification) or next scaled sample (regression), shape (B, n_outputs)."""
        self._check_input(x)
        out, _ = self.layer(self.layer_inputs(x))
        if self.config.layer == "bilstm":
            h = self.config.hidden_size
            features = torch.cat([out[:, -1, :h], out[:, 0, h:]], dim=-1)
        else:
            features = out[:, -1]
        if self.config.readout == "last_mean":
            features = torch.cat([features, out.mean(dim=1)], dim=-1)
        y = self._readout(features)
        if self.config.residual:
            y = y + x[:, -1]
        return y


def build_model(config: ModelConfig) -> RecurrentEstimator:
    """The Eq. 4 network for ``config`` (weights from torch's current random state)."""
    return RecurrentEstimator(config)


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
