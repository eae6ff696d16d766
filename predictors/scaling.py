"""Per-channel scaling of the currents, fitted on the training rows of one or several data sets
(which must agree on channel and label names), applied to a network's inputs and inverted on a
regressor's outputs; and the optional normalisation per recording that comes before it.

Normalisation per recording (:class:`RecordingNorm`) takes out what differs from one robot or
sensor to the next (a sensor's offset and gain, a drive's current level) with statistics of
the recording itself. To be available at inference it is *causal*: sample ``t`` of a recording
is normalised by the running mean (and standard deviation) of that recording's samples
``0..t``, shrunk towards the training population's statistics with a weight of
``prior_samples`` samples, so that the first samples of a stream are not divided by a
standard deviation of nearly zero. Its limit: a recording that holds one class throughout
loses, with its own mean, the level that tells that class; mode ``"center"`` keeps the
spread, ``"standardize"`` removes both (choose on validation data).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from predictors.datasets import CurrentDataset
from predictors.datasets.container import run_ids

#: Normalisation per recording: none (the study's), subtract the recording's running mean,
#: or subtract it and divide by the recording's running standard deviation.
RECORDING_NORMS: tuple[str, ...] = ("none", "center", "standardize")
#: Weight of the population's statistics in a recording's running statistics [samples].
DEFAULT_PRIOR_SAMPLES = 200
#: Smallest running standard deviation, relative to the population's (guards a flat channel).
MIN_RELATIVE_STD = 1e-3


def validate_recording_norm(mode: object) -> str:
    """Return ``mode`` if it is one of :data:`RECORDING_NORMS`, else raise ValueError."""
    if mode not in RECORDING_NORMS:
        raise ValueError(f"recording_norm must be one of {RECORDING_NORMS}, got {mode!r}")
    return str(mode)


@dataclass(frozen=True)
class Scaling:
    """Per-channel affine scaling ``(x - mean) / std`` in the currents' unit (A)."""

    mean: tuple[float, ...]
    std: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.mean) != len(self.std) or not self.mean:
            raise ValueError("scaling mean and std must have the same length >= 1")
        if not all(math.isfinite(v) for v in (*self.mean, *self.std)) or min(self.std) <= 0:
            raise ValueError("scaling mean must be finite and std finite and > 0")

    @classmethod
    def fit(cls, x: np.ndarray) -> Scaling:
        """Mean and standard deviation per channel of ``x`` (T, C); a constant channel gets 1."""
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[0] < 1:
            raise ValueError(f"x must have shape (T, C) with T >= 1, got {x.shape}")
        std = x.std(axis=0)
        std = np.where(std > 1e-9 * np.maximum(1.0, np.abs(x.mean(axis=0))), std, 1.0)
        return cls(tuple(float(v) for v in x.mean(axis=0)), tuple(float(v) for v in std))

    def apply(self, x: np.ndarray) -> np.ndarray:
        """Scaled copy of ``x`` (..., C) as float32."""
        mean = np.asarray(self.mean, dtype=np.float32)
        std = np.asarray(self.std, dtype=np.float32)
        return ((np.asarray(x, dtype=np.float32) - mean) / std).astype(np.float32)

    def invert(self, z: np.ndarray) -> np.ndarray:
        """Back to the currents' unit."""
        mean = np.asarray(self.mean, dtype=np.float32)
        std = np.asarray(self.std, dtype=np.float32)
        return (np.asarray(z, dtype=np.float32) * std + mean).astype(np.float32)


def as_dataset_list(datasets: CurrentDataset | Sequence[CurrentDataset]) -> list[CurrentDataset]:
    items = [datasets] if isinstance(datasets, CurrentDataset) else list(datasets)
    if not items:
        raise ValueError("datasets must hold at least one CurrentDataset")
    first = items[0]
    for ds in items[1:]:
        if tuple(ds.channel_names) != tuple(first.channel_names):
            raise ValueError(
                f"datasets disagree on channel names: {ds.channel_names} vs {first.channel_names}"
            )
        if tuple(ds.label_names) != tuple(first.label_names):
            raise ValueError(
                f"datasets disagree on label names: {ds.label_names} vs {first.label_names}"
            )
    return items


def fit_scaling(datasets: CurrentDataset | Sequence[CurrentDataset]) -> Scaling:
    """Per-channel scaling from the training rows (split 0) of the data sets."""
    rows = [ds.x[ds.split == 0] for ds in as_dataset_list(datasets)]
    x = np.concatenate(rows)
    if x.shape[0] < 2:
        raise ValueError("the data sets have fewer than 2 training rows to fit a scaling on")
    return Scaling.fit(x)


@dataclass(frozen=True)
class RecordingState:
    """Running sums of one recording, per channel, in population-scaled units: the weight
    (samples, prior included), the sum and the sum of squares."""

    count: float
    total: np.ndarray
    squares: np.ndarray


@dataclass(frozen=True)
class RecordingNorm:
    """Causal normalisation per recording (see the module docstring).

    ``mode`` is one of :data:`RECORDING_NORMS`; ``population`` the training rows' per-channel
    statistics [A], the prior; ``prior_samples`` its weight [samples]. The output is in the
    currents' unit again: ``population.mean + population.std * z`` of the normalised ``z``,
    so that the estimator's own :class:`Scaling` follows it unchanged.
    """

    mode: str
    population: Scaling
    prior_samples: int = DEFAULT_PRIOR_SAMPLES

    def __post_init__(self) -> None:
        validate_recording_norm(self.mode)
        p = self.prior_samples
        if isinstance(p, bool) or not isinstance(p, int) or not 1 <= p <= 10**9:
            raise ValueError(f"prior_samples must be an integer in 1..1000000000, got {p!r}")

    def init_state(self) -> RecordingState:
        """The running sums before a recording's first sample: the prior alone (mean 0,
        variance 1 in population-scaled units)."""
        c = len(self.population.mean)
        n0 = float(self.prior_samples)
        return RecordingState(n0, np.zeros(c), np.full(c, n0))

    def step(self, x: np.ndarray, state: RecordingState) -> tuple[np.ndarray, RecordingState]:
        """Normalised copy of the next samples ``x`` (n, C) [A] of one recording, and the
        running sums after them (``state`` is not modified)."""
        x = np.asarray(x, dtype=np.float64)
        c = len(self.population.mean)
        if x.ndim != 2 or x.shape[1] != c:
            raise ValueError(f"x must have shape (n, {c}), got {x.shape}")
        if self.mode == "none" or x.shape[0] == 0:
            return x.astype(np.float32), state
        mean = np.asarray(self.population.mean)
        std = np.asarray(self.population.std)
        z = (x - mean) / std
        count = state.count + np.arange(1, z.shape[0] + 1, dtype=np.float64)[:, None]
        total = state.total + np.cumsum(z, axis=0)
        squares = state.squares + np.cumsum(z * z, axis=0)
        m = total / count
        out = z - m
        if self.mode == "standardize":
            var = np.maximum(squares / count - m * m, MIN_RELATIVE_STD**2)
            out = out / np.sqrt(var)
        after = RecordingState(float(count[-1, 0]), total[-1].copy(), squares[-1].copy())
        return (mean + std * out).astype(np.float32), after

    def apply(self, x: np.ndarray) -> np.ndarray:
        """Normalised copy of one whole recording ``x`` (T, C) [A], in time order."""
        return self.step(x, self.init_state())[0]

    def apply_dataset(self, ds: CurrentDataset) -> CurrentDataset:
        """A copy of ``ds`` with every contiguous recording (run of one segment id)
        normalised on its own, rows in recording order, whatever their split."""
        if self.mode == "none":
            return ds
        runs = run_ids(ds.segment)
        x = np.empty_like(ds.x)
        for r in range(int(runs[-1]) + 1):
            rows = np.flatnonzero(runs == r)
            x[rows] = self.apply(ds.x[rows])
        return dataclasses.replace(ds, x=x)

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return {
            "mode": self.mode,
            "prior_samples": self.prior_samples,
            "mean": list(self.population.mean),
            "std": list(self.population.std),
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> RecordingNorm:
        """Inverse of :meth:`to_dict`; malformed data raise ValueError."""
        try:
            population = Scaling(
                tuple(float(v) for v in data["mean"]), tuple(float(v) for v in data["std"])
            )
            return cls(str(data["mode"]), population, int(data["prior_samples"]))
        except (KeyError, TypeError) as err:
            raise ValueError(f"recording_norm is incomplete or malformed: {err!r}") from err
