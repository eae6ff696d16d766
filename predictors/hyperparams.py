"""The study's hyper-parameters: one point of the search space, the network's and the
training's tuned quantities together, validated when made and stored as plain JSON.

The front-end's sizes and the normalisation per recording default to off, so that a file
written before they existed reads back as the same plain model."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from predictors.front_end import FRONT_END_OFF
from predictors.models import ModelConfig
from predictors.scaling import validate_recording_norm
from predictors.training import TrainConfig


@dataclass(frozen=True)
class HyperParams:
    """The study's tuned quantities: learning rate [1/step], sizes and counts, window [samples],
    the network's readout (:data:`predictors.models.READOUTS`) and input changes, its
    front-end (:class:`~predictors.front_end.FrontEndConfig`'s sizes as ``front_*``;
    ``front_channels=0``: none) and the normalisation per recording
    (:data:`predictors.scaling.RECORDING_NORMS`)."""

    learning_rate: float = 1e-3
    hidden_size: int = 256
    num_layers: int = 1
    dropout: float = 0.2
    batch_size: int = 64
    epochs: int = 40
    optimizer: str = "adam"
    window: int = 20
    readout: str = "last"
    input_diff: bool = False
    front_channels: int = FRONT_END_OFF
    front_kernel: int = 4
    front_stride: int = 2
    front_layers: int = 1
    recording_norm: str = "none"

    def __post_init__(self) -> None:
        if (
            isinstance(self.window, bool)
            or not isinstance(self.window, int)
            or not (1 <= self.window <= 100_000)
        ):
            raise ValueError(f"window must be an integer in 1..100000, got {self.window!r}")
        self.train_config()  # validates learning rate, batch size, epochs, optimiser
        ModelConfig(
            hidden_size=self.hidden_size,
            num_layers=self.num_layers,
            dropout=self.dropout,
            readout=self.readout,
            input_diff=self.input_diff,
            **self.front_end_kwargs(),
        )
        validate_recording_norm(self.recording_norm)

    def front_end_kwargs(self) -> dict[str, int]:
        """The front-end's sizes as :class:`~predictors.models.ModelConfig` takes them."""
        return {
            "front_channels": self.front_channels,
            "front_kernel": self.front_kernel,
            "front_stride": self.front_stride,
            "front_layers": self.front_layers,
        }

    def train_config(self, **overrides: Any) -> TrainConfig:
        """The :class:`TrainConfig` of these values (``overrides`` for the rest)."""
        return TrainConfig(
            learning_rate=float(self.learning_rate),
            batch_size=self.batch_size,
            epochs=self.epochs,
            optimizer=self.optimizer,
            **overrides,
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> HyperParams:
        """Inverse of :meth:`to_dict`; unknown keys raise ValueError."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown hyper-parameter keys {unknown}; known: {sorted(known)}")
        return cls(**data)
