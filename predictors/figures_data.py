"""Figures of the data side: raw currents against their anti-pulse averages (the study's Fig. 4)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from predictors.datasets.atomic import atomic_write
from predictors.filters import anti_pulse_average, validate_filter_n

#: At most this many channels are drawn (one column of panels each).
_MAX_CHANNELS = 8


def plot_raw_vs_filtered(
    raw: np.ndarray,
    sample_rate_hz: float,
    ns: Sequence[int] = (4, 8, 12),
    path: str | os.PathLike = "raw_vs_filtered.png",
    *,
    channel_names: Sequence[str] | None = None,
    title: str | None = None,
) -> Path:
    """Draw a raw current trace, EMI spikes and all, above its anti-pulse average for each N in ns.

    ``raw`` is (T,) or (T, C) raw ADC samples at ``sample_rate_hz``; each channel gets a
    column of panels: the raw trace, then one panel per N with the filtered samples (at the
    end of their block) over the raw trace in grey. Writes a PNG atomically; returns its path.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    arr = np.asarray(raw, dtype=np.float64)
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2 or not 1 <= arr.shape[1] <= _MAX_CHANNELS:
        raise ValueError(
            f"raw must have shape (T,) or (T, C) with 1 <= C <= {_MAX_CHANNELS}, "
            f"got {np.shape(raw)}"
        )
    if not (
        isinstance(sample_rate_hz, (int, float))
        and np.isfinite(sample_rate_hz)
        and sample_rate_hz > 0
    ):
        raise ValueError(f"sample_rate_hz must be a positive number [Hz], got {sample_rate_hz!r}")
    ns = [validate_filter_n(n) for n in ns]
    if not ns:
        raise ValueError("ns must hold at least one filter length in 3..14")
    if arr.shape[0] < max(ns):
        raise ValueError(f"raw must have at least max(ns) = {max(ns)} samples, got {arr.shape[0]}")
    n_ch = arr.shape[1]
    if channel_names is None:
        channel_names = [f"channel {i}" for i in range(n_ch)] if n_ch > 1 else ["current"]
    channel_names = [str(c) for c in channel_names]
    if len(channel_names) != n_ch:
        raise ValueError(f"channel_names must have {n_ch} names, got {len(channel_names)}")

    t = np.arange(arr.shape[0]) / float(sample_rate_hz)
    filtered = {n: anti_pulse_average(arr, n) for n in ns}
    fig, axes = plt.subplots(
        len(ns) + 1,
        n_ch,
        sharex=True,
        squeeze=False,
        figsize=(4.5 * n_ch + 1.5, 1.7 * (len(ns) + 1) + 0.8),
    )
    for c in range(n_ch):
        ax = axes[0, c]
        ax.plot(t, arr[:, c], lw=0.7, color="tab:red")
        ax.set_title(channel_names[c], fontsize=9)
        ax.set_ylabel("raw", fontsize=8)
        for row, n in enumerate(ns, start=1):
            ax = axes[row, c]
            out = filtered[n][:, c]
            t_out = (np.arange(out.shape[0]) + 1) * n / float(sample_rate_hz) - 1 / sample_rate_hz
            ax.plot(t, arr[:, c], lw=0.5, color="0.8")
            ax.plot(t_out, out, lw=1.0, marker=".", ms=2, color="tab:blue")
            # Spikes would flatten the filtered curve: scale to the filtered samples.
            lo, hi = float(out.min()), float(out.max())
            pad = 0.15 * (hi - lo) if hi > lo else max(abs(hi), 1.0) * 0.05
            ax.set_ylim(lo - pad, hi + pad)
            ax.set_ylabel(f"N = {n}\n{sample_rate_hz / n:g} Hz", fontsize=8)
        axes[-1, c].set_xlabel("time [s]")
    fig.suptitle(title or "Raw currents vs. anti-pulse interference average (Eq. 8)", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    try:
        with atomic_write(path) as handle:
            fig.savefig(handle, format="png", dpi=120)
    finally:
        plt.close(fig)
    return path
