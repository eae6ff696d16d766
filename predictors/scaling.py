"""Per-channel scaling of the currents, fitted on the training rows of one or several data sets
(which must agree on channel and label names), applied to a network's inputs and inverted on a
regressor's outputs."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from predictors.datasets import CurrentDataset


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
