"""Windows for a task over one or several data sets: unscaled inputs, the targets the task
trains on (the label, or the next sample), a group id per run for the chronological validation
split, and keys naming each target sample so that models with different windows are scored on
the same targets."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from predictors.datasets import CurrentDataset, make_windows
from predictors.datasets.windows import longest_segment, split_window_ends
from predictors.models import validate_task
from predictors.scaling import as_dataset_list

#: The golden ratio's 64-bit fraction: multiplying keys by it scatters them (Knuth).
_FIBONACCI_HASH = np.uint64(0x9E3779B97F4A7C15)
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

    ``max_windows`` keeps a subset of that many when there are more (time order preserved): the
    targets of the lowest :func:`target_rank`, the same for any window length.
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
        keep = np.sort(np.argsort(target_rank(k), kind="stable")[:max_windows])
        X, y, g, k = X[keep], y[keep], g[keep], k[keep]
    return (X, y, g, k) if return_keys else (X, y, g)


def target_rank(keys: np.ndarray) -> np.ndarray:
    """A pseudo-random rank per target key, fixed by the key alone (Fibonacci hashing).

    A subsample keeps the lowest ranks: the same target rows for every window length (so
    trials with different windows are trained and validated on the same targets), and no
    fixed stride that could lock onto the phase of a periodic current.
    """
    with np.errstate(over="ignore"):
        return keys.astype(np.uint64) * _FIBONACCI_HASH


def overlap_gap(groups: np.ndarray, keys: np.ndarray, window: int, val_fraction: float) -> int:
    """Windows to drop between training and validation so that no two overlap in time.

    Windows ``window`` rows long overlap when their targets lie less than ``window`` rows
    apart. Per group (in time order, the last ``val_fraction`` validating, as
    :func:`predictors.training.chronological_split` takes them), the training windows whose
    target lies that close before the first validation target; the most over the groups.
    """
    gap = 0
    for value in np.unique(groups):
        k = np.sort(keys[groups == value])
        n_val = int(round(k.size * val_fraction))
        if n_val < 1 or n_val >= k.size:
            continue
        first = k[k.size - n_val]
        gap = max(gap, int(np.count_nonzero(k[: k.size - n_val] > first - window)))
    return gap
