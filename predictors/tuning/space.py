"""The search space of a study: the ranges of the tuned hyper-parameters, and how a trial
draws one point from them.

The front-end (:mod:`predictors.front_end`) and the normalisation per recording are
dimensions too; by default each has one value (off), so that no trial samples them and the
study's spaces are what they were. The front-end's stride, kernel and depth are sampled only
in trials whose ``front_channels`` is not 0 (a conditional dimension). The augmentation's
spreads (:mod:`predictors.augment`) are training-time dimensions outside
:class:`HyperParams`: :meth:`SearchSpace.suggest_augment` draws them, by default 0 (off)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from predictors.augment import MAX_GAIN, MAX_OFFSET, MAX_STRETCH, AugmentConfig
from predictors.estimator import HyperParams
from predictors.front_end import FRONT_END_OFF, FrontEndConfig
from predictors.models import READOUTS
from predictors.scaling import RECORDING_NORMS
from predictors.training import OPTIMIZERS

#: The front-end's ranges when BO searches it (``--front-end search``): off, or 16 or 32
#: channels of 1-2 strided convolutions, so that a window can span several electrical periods.
FRONT_END_SEARCH = {
    "front_channels": (FRONT_END_OFF, 16, 32),
    "front_stride": (2, 8),
    "front_kernel": (4, 16),
    "front_layers": (1, 2),
}
#: The augmentation's ranges when BO searches it (``--augment search``): per-channel log-gain
#: sd 0-1 (robots whose currents differ twofold and more in amplitude) and offset sd 0-0.5
#: training sds; no time stretch.
AUGMENT_SEARCH = {"augment_gain": (0.0, 1.0), "augment_offset": (0.0, 0.5)}
#: The dimensions that :meth:`SearchSpace.suggest_augment` draws (not HyperParams fields).
AUGMENT_DIMENSIONS: tuple[str, ...] = ("augment_gain", "augment_offset", "augment_stretch")


@dataclass(frozen=True)
class SearchSpace:
    """Ranges of the study's tuned quantities (bounds inclusive).

    ``learning_rate`` [1/step] and ``hidden_size`` are sampled on a log scale; ``window`` is
    the input length in filtered samples. ``front_channels`` are the front-end widths to
    choose from (``0``: off), ``front_stride``, ``front_kernel`` and ``front_layers`` the
    ranges of its sizes; ``recording_norms`` the normalisations per recording to choose from;
    ``augment_gain``, ``augment_offset`` and ``augment_stretch`` the ranges of
    :class:`~predictors.augment.AugmentConfig`'s spreads (``(0, 0)``: off).
    """

    learning_rate: tuple[float, float] = (1e-4, 1e-2)
    hidden_size: tuple[int, int] = (16, 256)
    num_layers: tuple[int, int] = (1, 2)
    dropout: tuple[float, float] = (0.0, 0.5)
    batch_size: tuple[int, ...] = (32, 64, 128, 256)
    epochs: tuple[int, int] = (10, 40)
    optimizers: tuple[str, ...] = ("adam", "adamw", "rmsprop", "sgd")
    window: tuple[int, int] = (10, 60)
    readouts: tuple[str, ...] = ("last",)
    input_diffs: tuple[bool, ...] = (False,)
    front_channels: tuple[int, ...] = (FRONT_END_OFF,)
    front_stride: tuple[int, int] = (2, 2)
    front_kernel: tuple[int, int] = (4, 4)
    front_layers: tuple[int, int] = (1, 1)
    recording_norms: tuple[str, ...] = ("none",)
    augment_gain: tuple[float, float] = (0.0, 0.0)
    augment_offset: tuple[float, float] = (0.0, 0.0)
    augment_stretch: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        lo, hi = self.learning_rate
        if not 0 < lo <= hi <= 10:
            raise ValueError(f"learning_rate range must satisfy 0 < lo <= hi <= 10, got {lo, hi}")
        for name, minimum in (
            ("hidden_size", 1),
            ("num_layers", 1),
            ("epochs", 1),
            ("window", 1),
        ):
            a, b = getattr(self, name)
            if not (isinstance(a, int) and isinstance(b, int) and minimum <= a <= b):
                raise ValueError(f"{name} range must be integers {minimum} <= lo <= hi, got {a, b}")
        d0, d1 = self.dropout
        if not 0.0 <= d0 <= d1 < 1.0:
            raise ValueError(f"dropout range must satisfy 0 <= lo <= hi < 1, got {d0, d1}")
        if not self.batch_size or any(not isinstance(b, int) or b < 1 for b in self.batch_size):
            raise ValueError(
                f"batch_size must be a non-empty tuple of integers >= 1, got {self.batch_size}"
            )
        if not self.optimizers or any(o not in OPTIMIZERS for o in self.optimizers):
            raise ValueError(
                f"optimizers must be a non-empty subset of {OPTIMIZERS}, got {self.optimizers}"
            )
        if not self.readouts or any(r not in READOUTS for r in self.readouts):
            raise ValueError(
                f"readouts must be a non-empty subset of {READOUTS}, got {self.readouts}"
            )
        if not self.input_diffs or any(not isinstance(d, bool) for d in self.input_diffs):
            raise ValueError(
                f"input_diffs must be a non-empty tuple of True/False, got {self.input_diffs}"
            )
        self._check_front_end()
        if not self.recording_norms or any(r not in RECORDING_NORMS for r in self.recording_norms):
            raise ValueError(
                f"recording_norms must be a non-empty subset of {RECORDING_NORMS}, got "
                f"{self.recording_norms}"
            )
        for name, top in zip(AUGMENT_DIMENSIONS, (MAX_GAIN, MAX_OFFSET, MAX_STRETCH), strict=True):
            bounds = getattr(self, name)
            numbers = all(isinstance(v, int | float) and not isinstance(v, bool) for v in bounds)
            if len(bounds) != 2 or not numbers or not 0.0 <= bounds[0] <= bounds[1] <= top:
                raise ValueError(f"{name} range must satisfy 0 <= lo <= hi <= {top}, got {bounds}")

    def _check_front_end(self) -> None:
        channels = self.front_channels
        if not channels or any(isinstance(c, bool) or not isinstance(c, int) for c in channels):
            raise ValueError(
                f"front_channels must be a non-empty tuple of integers (0: off), got {channels}"
            )
        for name in ("front_stride", "front_kernel", "front_layers"):
            a, b = getattr(self, name)
            if not (isinstance(a, int) and isinstance(b, int) and 1 <= a <= b):
                raise ValueError(f"{name} range must be integers 1 <= lo <= hi, got {a, b}")
        for c in channels:  # the extremes of every range must make a valid front-end
            for corner in (0, 1):
                FrontEndConfig(
                    c,
                    self.front_kernel[corner],
                    self.front_stride[corner],
                    self.front_layers[corner],
                )

    def suggest(self, trial: Any) -> HyperParams:
        """Draw one point from an Optuna trial (names equal :class:`HyperParams` fields)."""

        def choose(name: str, values: tuple) -> Any:
            if len(values) == 1:
                return values[0]
            return trial.suggest_categorical(name, list(values))

        def integer(name: str, bounds: tuple[int, int], log: bool = False) -> int:
            if bounds[0] == bounds[1]:
                return bounds[0]
            return trial.suggest_int(name, bounds[0], bounds[1], log=log)

        def real(name: str, bounds: tuple[float, float], log: bool = False) -> float:
            if bounds[0] == bounds[1]:
                return float(bounds[0])
            return trial.suggest_float(name, bounds[0], bounds[1], log=log)

        front_channels = int(choose("front_channels", self.front_channels))
        on = front_channels != FRONT_END_OFF

        def front(name: str, bounds: tuple[int, int]) -> int:
            return integer(name, bounds) if on else bounds[0]

        return HyperParams(
            learning_rate=real("learning_rate", self.learning_rate, log=True),
            hidden_size=integer("hidden_size", self.hidden_size, log=True),
            num_layers=integer("num_layers", self.num_layers),
            dropout=real("dropout", self.dropout),
            batch_size=int(choose("batch_size", self.batch_size)),
            epochs=integer("epochs", self.epochs),
            optimizer=str(choose("optimizer", self.optimizers)),
            window=integer("window", self.window),
            readout=str(choose("readout", self.readouts)),
            input_diff=bool(choose("input_diff", self.input_diffs)),
            front_channels=front_channels,
            front_kernel=front("front_kernel", self.front_kernel),
            front_stride=front("front_stride", self.front_stride),
            front_layers=front("front_layers", self.front_layers),
            recording_norm=str(choose("recording_norm", self.recording_norms)),
        )

    def suggest_augment(self, trial: Any) -> AugmentConfig:
        """The augmentation's spreads of an Optuna trial (a fixed range is not sampled)."""
        values = {}
        for name in AUGMENT_DIMENSIONS:
            lo, hi = getattr(self, name)
            values[name.removeprefix("augment_")] = (
                float(lo) if lo == hi else trial.suggest_float(name, lo, hi)
            )
        return AugmentConfig(**values)

    @property
    def augments(self) -> bool:
        """Whether a trial may draw a spread above zero (the augmentation is not off)."""
        return any(getattr(self, name)[1] > 0 for name in AUGMENT_DIMENSIONS)

    def with_augment(self, augment: str) -> SearchSpace:
        """This space with the augmentation ``"off"`` or searched (``"search"``:
        :data:`AUGMENT_SEARCH`)."""
        if augment not in ("off", "search"):
            raise ValueError(f"augment must be 'off' or 'search', got {augment!r}")
        if augment == "search":
            return dataclasses.replace(self, **AUGMENT_SEARCH)
        return dataclasses.replace(self, **{name: (0.0, 0.0) for name in AUGMENT_DIMENSIONS})

    def with_model_options(self, front_end: str, recording_norm: str) -> SearchSpace:
        """This space with the front-end ``"off"`` or searched (``"search"``:
        :data:`FRONT_END_SEARCH`) and the normalisation per recording fixed to one mode or
        searched over all (``"search"``)."""
        if front_end not in ("off", "search"):
            raise ValueError(f"front_end must be 'off' or 'search', got {front_end!r}")
        if recording_norm != "search" and recording_norm not in RECORDING_NORMS:
            raise ValueError(
                f"recording_norm must be one of {(*RECORDING_NORMS, 'search')}, got "
                f"{recording_norm!r}"
            )
        front = FRONT_END_SEARCH if front_end == "search" else {"front_channels": (FRONT_END_OFF,)}
        norms = RECORDING_NORMS if recording_norm == "search" else (recording_norm,)
        return dataclasses.replace(self, **front, recording_norms=tuple(norms))

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {k: list(v) for k, v in dataclasses.asdict(self).items()}

    def dimensions(self) -> dict[str, tuple]:
        """The values or bounds of every dimension, keyed by its :class:`HyperParams` name
        (the augmentation's by its trial parameter's, :data:`AUGMENT_DIMENSIONS`; a dimension
        with one distinct value is fixed: no trial samples it)."""
        plural = {
            "optimizers": "optimizer",
            "readouts": "readout",
            "input_diffs": "input_diff",
            "recording_norms": "recording_norm",
        }
        return {plural.get(k, k): tuple(v) for k, v in dataclasses.asdict(self).items()}
