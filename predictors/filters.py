"""The study's anti-pulse interference average (Eq. 8).

Each block of ``n`` consecutive ADC samples loses its smallest and its largest value and the
remaining ``n - 2`` are averaged: a one-sample electromagnetic-interference spike is removed
entirely while white noise is averaged down. The study filters 240 Hz samples with N = 12 to
an output rate of 20 Hz.

The average also removes what changes from sample to sample within a block: the torque ripple
of a worn bearing. :func:`block_jitter` keeps that as channels of its own, and
:func:`estimator_inputs` puts the two side by side, as an estimator with ``jitter`` reads them.
"""

from __future__ import annotations

import numbers

import numpy as np

#: The study's range of the block length N (Eq. 8 needs at least one sample left over).
ANTI_PULSE_N_RANGE: tuple[int, int] = (3, 14)

#: The study's choice of N: 240 Hz ADC samples -> 20 Hz output.
STUDY_FILTER_N: int = 12


def validate_filter_n(n: object) -> int:
    """Return ``n`` as an int if it is an integer in 3..14, else raise ValueError."""
    lo, hi = ANTI_PULSE_N_RANGE
    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or not lo <= int(n) <= hi:
        raise ValueError(f"n must be an integer in {lo}..{hi}, got {n!r}")
    return int(n)


def anti_pulse_average(x: np.ndarray, n: int) -> np.ndarray:
    """Filter axis 0 in blocks of ``n``: drop one min and one max of each block, average the rest.

    ``x`` has shape (T,) or (T, C, ...); the result has shape (T // n, C, ...) and one row
    per block of ``n`` consecutive samples (a trailing partial block is dropped). Floating
    input keeps its dtype, integer input (ADC counts) gives float64.
    """
    n = validate_filter_n(n)
    arr = np.asarray(x)
    if arr.ndim < 1:
        raise ValueError(f"x must have at least one axis (samples), got shape {arr.shape}")
    if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
        raise ValueError(f"x must hold real numbers, got dtype {arr.dtype}")
    if arr.shape[0] < n:
        raise ValueError(f"x must have at least n = {n} samples along axis 0, got {arr.shape[0]}")
    out_dtype = arr.dtype if np.issubdtype(arr.dtype, np.floating) else np.dtype(np.float64)
    n_blocks = arr.shape[0] // n
    blocks = arr[: n_blocks * n].astype(np.float64, copy=False)
    if not np.all(np.isfinite(blocks)):
        bad = int(np.argmax(~np.isfinite(blocks).reshape(blocks.shape[0], -1).all(axis=1)))
        raise ValueError(f"x must be finite (no NaN or inf); first bad sample at index {bad}")
    blocks = blocks.reshape(n_blocks, n, *arr.shape[1:])
    inner = np.sort(blocks, axis=1)[:, 1:-1]
    # Averaging deviations from the block's lowest kept value keeps a constant exact and the
    # result inside the kept range (the clip only guards the last bit of rounding).
    base = inner[:, 0]
    out = base + (inner - base[:, None]).mean(axis=1)
    out = np.clip(out, base, inner[:, -1])
    return out.astype(out_dtype, copy=False)


#: The suffix of a jitter channel's name (:func:`estimator_channel_names`).
JITTER_SUFFIX = "_jitter"


def block_jitter(x: np.ndarray, n: int) -> np.ndarray:
    """The mean absolute sample-to-sample change of each channel in blocks of ``n`` along axis 0
    (the blocks of :func:`anti_pulse_average`): ``x`` (T, C) gives (T // n, C), float64."""
    n = validate_filter_n(n)
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[0] < n:
        raise ValueError(f"x must have shape (samples >= n = {n}, channels), got {arr.shape}")
    n_blocks = arr.shape[0] // n
    blocks = arr[: n_blocks * n].reshape(n_blocks, n, arr.shape[1])
    return np.abs(np.diff(blocks, axis=1)).mean(axis=1)


def estimator_inputs(x: np.ndarray, n: int, jitter: tuple[int, ...] = ()) -> np.ndarray:
    """Raw samples ``x`` (T, C) as an estimator reads them: the anti-pulse average, then the
    :func:`block_jitter` of the channels at the indices ``jitter`` (T // n, C + len(jitter))."""
    filtered = anti_pulse_average(x, n)
    if not jitter:
        return filtered
    spread = block_jitter(np.asarray(x)[:, list(jitter)], n)
    return np.concatenate([filtered, spread.astype(filtered.dtype)], axis=1)


def estimator_channel_names(
    channels: tuple[str, ...], jitter: tuple[int, ...] = ()
) -> tuple[str, ...]:
    """The names of :func:`estimator_inputs`' columns for raw ``channels``."""
    names = tuple(channels)
    return names + tuple(f"{names[i]}{JITTER_SUFFIX}" for i in jitter)
