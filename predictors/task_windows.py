"""Windows for a task over one or several data sets: unscaled inputs, the targets the task
trains on (the label, or the next sample), a group id per run for the chronological validation
split, and keys naming each target sample so that models with different windows are scored on
the same targets."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from predictors.datasets import CurrentDataset, make_windows
from predictors.datasets.windows import longest_segment, split_window_ends
from predictors.models import validate_task
from predictors.scaling import as_dataset_list

#: Window targets per task, as :func:`predictors.datasets.make_windows` names them.
TASK_TARGET: dict[str, str] = {"classification": "label", "regression": "next"}


def build_windows(
    datasets: CurrentDataset | Sequence[CurrentDataset],
    window: int,
    task: str,
    split: int,
    *,
    max_windows: int | None = None,
    return_keys: bool = False,
) -> tuple[np.ndarray, ...]:
    """Unscaled windows ``X`` (N, window, C), targets and a group id per window (one per run
    of equal segment and split, distinct across data sets), over one split of all data sets.

    ``max_windows`` keeps an evenly spaced subset (time order preserved) when there are more.
    ``return_keys`` adds a fourth array: a key per window naming its target sample
    (data set index and row), the same for any window length, so that models with different
    windows can be scored on the same targets.
    """
    task = validate_task(task)
    target = TASK_TARGET[task]
    horizon = 1 if target == "next" else 0
    xs, ys, gs, ks = [], [], [], []
    offset = 0
    for i, ds in enumerate(as_dataset_list(datasets)):
        runs, ends = split_window_ends(ds, window, horizon, split)
        if window > longest_segment(ds):  # one data set too short for the window adds none
            X = np.zeros((0, window, ds.n_channels), dtype=np.float32)
            y = (
                np.zeros(0, np.int64)
                if target == "label"
                else np.zeros((0, ds.n_channels), np.float32)
            )
        else:
            X, y = make_windows(ds, window, target=target, split=split)
        xs.append(X)
        ys.append(y)
        gs.append(runs[ends] + offset)
        ks.append((np.int64(i) << 40) + ends.astype(np.int64))
        offset += int(runs.max()) + 1 if runs.size else 0
    X = np.concatenate(xs)
    y = np.concatenate(ys)
    g = np.concatenate(gs)
    k = np.concatenate(ks)
    if max_windows is not None and X.shape[0] > max_windows:
        if max_windows < 1:
            raise ValueError(f"max_windows must be >= 1, got {max_windows}")
        keep = np.unique(np.linspace(0, X.shape[0] - 1, max_windows).round().astype(np.int64))
        X, y, g, k = X[keep], y[keep], g[keep], k[keep]
    return (X, y, g, k) if return_keys else (X, y, g)


def overlap_gap(groups: np.ndarray, keys: np.ndarray, window: int) -> int:
    """Windows to drop between training and validation so that no two overlap in time.

    Windows ``window`` rows long overlap up to ``window - 1`` rows apart; after an even
    subsample (``max_windows``) consecutive windows of a group lie ``step`` rows apart, so
    ``ceil((window - 1) / step)`` windows cover that distance.
    """
    same = np.diff(groups) == 0
    steps = np.diff(keys)[same]
    step = max(1, int(np.min(steps))) if steps.size else 1
    return math.ceil((window - 1) / step)
