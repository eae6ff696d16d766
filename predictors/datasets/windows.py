"""Sliding windows over a ``CurrentDataset`` that never span a segment or a train/test boundary."""

from __future__ import annotations

from typing import Literal

import numpy as np

from predictors.datasets.container import CurrentDataset, _check_split, run_ids

#: The default gap rule: a time step longer than this many median steps starts a new segment.
DEFAULT_GAP_FACTOR: float = 3.0


def _check_positive_int(name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def segments_from_gaps(t: np.ndarray, gap_factor: float = DEFAULT_GAP_FACTOR) -> np.ndarray:
    """Segment ids (0, 1, ...) that start a new segment wherever ``dt > gap_factor * median(dt)``.

    ``t`` is a (T,) strictly increasing time [s]. A factor of 3 keeps a single missed sample
    (dt = 2 median steps) inside a segment and splits at any longer pause.
    """
    if not (isinstance(gap_factor, (int, float)) and np.isfinite(gap_factor) and gap_factor > 1):
        raise ValueError(f"gap_factor must be a finite number > 1, got {gap_factor!r}")
    t = np.asarray(t, dtype=np.float64)
    if t.ndim != 1:
        raise ValueError(f"t must have shape (T,), got {t.shape}")
    if t.size < 2:
        return np.zeros(t.size, dtype=np.int64)
    dt = np.diff(t)
    if np.any(dt <= 0):
        row = int(np.argmax(dt <= 0)) + 1
        raise ValueError(
            f"t must be strictly increasing; row {row} is not later than row {row - 1}"
        )
    gap = dt > gap_factor * float(np.median(dt))
    return np.concatenate([[0], np.cumsum(gap)]).astype(np.int64)


def window_ends(segment: np.ndarray, length: int, horizon: int = 0) -> np.ndarray:
    """Indices ``e`` with window ``[e - length + 1, e]`` and target ``e + horizon`` in one segment.

    A segment is a run of equal consecutive ids, so the same id appearing twice apart gives
    two runs, and no window joins them.
    """
    length = _check_positive_int("length", length, 1)
    horizon = _check_positive_int("horizon", horizon, 0)
    segment = np.asarray(segment)
    if segment.ndim != 1:
        raise ValueError(f"segment must have shape (T,), got {segment.shape}")
    if segment.size == 0:
        return np.zeros(0, dtype=np.int64)
    runs = run_ids(segment)
    idx = np.arange(segment.size, dtype=np.int64)
    starts = np.flatnonzero(np.concatenate([[True], runs[1:] != runs[:-1]]))
    ends = np.concatenate([starts[1:], [segment.size]]) - 1
    run_start = starts[runs]
    run_end = ends[runs]
    ok = (idx - length + 1 >= run_start) & (idx + horizon <= run_end)
    return idx[ok]


def longest_segment(ds: CurrentDataset) -> int:
    """Rows in the longest segment of ``ds`` (a run of equal consecutive segment ids): no
    window longer than this fits anywhere in it."""
    if ds.segment.size == 0:
        return 0
    return int(np.bincount(run_ids(ds.segment)).max())


def split_window_ends(
    ds: CurrentDataset, length: int, horizon: int = 0, split: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The run id of every row of ``ds`` (a run: equal segment and split) and the
    :func:`window_ends` of its windows within one run, of one ``split`` (both when None)."""
    runs = run_ids(ds.segment, ds.split)
    ends = window_ends(runs, length, horizon)
    if split is not None:
        ends = ends[ds.split[ends] == _check_split(split)]
    return runs, ends


def make_windows(
    ds: CurrentDataset,
    length: int,
    target: Literal["label", "next"] = "label",
    split: int | None = None,
    *,
    stride: int = 1,
) -> tuple[np.ndarray, np.ndarray]:
    """Windows X (N, length, C) float32 and their targets, within one segment and one split.

    ``target="label"`` gives ``y[e]`` (N,) int64, the state at the window's last sample;
    ``target="next"`` gives ``x[e + 1]`` (N, C) float32, the next-step currents. ``split``
    selects train (0) or test (1) windows, or both when None. ``stride`` keeps every
    stride-th window of each run. A ``length`` longer than every segment
    (:func:`longest_segment`) raises ValueError: no window could ever come out.
    """
    length = _check_positive_int("length", length, 1)
    longest = longest_segment(ds)
    if length > longest:
        raise ValueError(
            f"length must be at most the longest segment of the data set ({longest} rows), "
            f"got {length}"
        )
    stride = _check_positive_int("stride", stride, 1)
    if target == "label":
        if ds.y is None:
            raise ValueError("target='label' needs a labelled data set (ds.y is None)")
        horizon = 0
    elif target == "next":
        horizon = 1
    else:
        raise ValueError(f"target must be 'label' or 'next', got {target!r}")
    runs, ends = split_window_ends(ds, length, horizon, split)
    if stride > 1 and ends.size:
        first = np.concatenate([[True], runs[ends[1:]] != runs[ends[:-1]]])
        pos = np.arange(ends.size)
        rank = pos - np.maximum.accumulate(np.where(first, pos, 0))
        ends = ends[rank % stride == 0]
    n_ch = ds.n_channels
    if ends.size == 0:
        X = np.zeros((0, length, n_ch), dtype=np.float32)
        Y = np.zeros(0, np.int64) if target == "label" else np.zeros((0, n_ch), np.float32)
        return X, Y
    view = np.lib.stride_tricks.sliding_window_view(ds.x, length, axis=0)  # (T-L+1, C, L)
    X = np.ascontiguousarray(view[ends - length + 1].transpose(0, 2, 1), dtype=np.float32)
    if target == "label":
        Y = ds.y[ends].astype(np.int64)
    else:
        Y = np.ascontiguousarray(ds.x[ends + 1], dtype=np.float32)
    return X, Y
