"""Figures of the study's model results: prediction against actual current (Fig. 5),
confusion matrices (Figs. 6-7) and the history of a Bayesian optimisation.

Every function draws with matplotlib's Agg backend and writes one PNG atomically.
"""

from __future__ import annotations

import io
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from predictors.datasets.atomic import atomic_write


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: str | os.PathLike, dpi: int = 120) -> Path:
    plt = _pyplot()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    path = Path(path)
    with atomic_write(path) as handle:
        handle.write(buf.getvalue())
    return path


def plot_prediction_vs_actual(
    actual: np.ndarray,
    predictions: Mapping[str, np.ndarray],
    channel_names: Sequence[str],
    path: str | os.PathLike,
    *,
    sample_rate_hz: float = 1.0,
    max_points: int = 400,
    unit: str = "A",
    title: str | None = None,
) -> Path:
    """One panel per channel: the actual next-step current and each model's prediction over
    the first ``max_points`` test windows (the study's Fig. 5)."""
    a = np.asarray(actual, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != len(channel_names) or a.shape[0] < 1:
        raise ValueError(f"actual must have shape (N, {len(channel_names)}), got {a.shape}")
    for name, p in predictions.items():
        if np.shape(p) != a.shape:
            raise ValueError(f"prediction {name!r} has shape {np.shape(p)}, expected {a.shape}")
    if not sample_rate_hz > 0:
        raise ValueError(f"sample_rate_hz must be > 0, got {sample_rate_hz!r}")
    if max_points < 2:
        raise ValueError(f"max_points must be >= 2, got {max_points}")
    plt = _pyplot()
    n = min(a.shape[0], max_points)
    t = np.arange(n) / sample_rate_hz
    c = a.shape[1]
    cols = 2 if c > 3 else 1
    rows = math.ceil(c / cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(6.5 * cols, 2.2 * rows + 0.6), squeeze=False, sharex=True
    )
    for i, ch in enumerate(channel_names):
        ax = axes[i // cols][i % cols]
        ax.plot(t, a[:n, i], color="black", lw=1.4, label="actual")
        for name, p in predictions.items():
            ax.plot(t, np.asarray(p)[:n, i], lw=0.9, label=name)
        ax.set_ylabel(f"{ch} [{unit}]")
        ax.grid(alpha=0.3)
    for j in range(c, rows * cols):
        axes[j // cols][j % cols].set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("test targets in order (segments joined) [s]")
    axes[0][0].legend(fontsize=7, ncol=min(4, len(predictions) + 1), loc="upper right")
    fig.suptitle(title or "Next-step current: prediction vs. actual")
    return _save(fig, path)


def plot_confusion_matrices(
    confusions: Mapping[str, np.ndarray | Sequence[Sequence[int]]],
    label_names: Sequence[str],
    path: str | os.PathLike,
    *,
    title: str | None = None,
) -> Path:
    """A grid of confusion matrices (rows: true state, columns: predicted), counts written in
    each cell and shading by the row's share (the study's Figs. 6-7)."""
    if not confusions:
        raise ValueError("confusions must hold at least one matrix")
    k = len(label_names)
    mats = {}
    for name, m in confusions.items():
        arr = np.asarray(m, dtype=np.int64)
        if arr.shape != (k, k):
            raise ValueError(f"confusion {name!r} has shape {arr.shape}, expected ({k}, {k})")
        mats[name] = arr
    plt = _pyplot()
    n = len(mats)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    size = 1.2 + 0.45 * k
    fig, axes = plt.subplots(
        rows, cols, figsize=(size * cols + 0.5, size * rows + 0.6), squeeze=False
    )
    for idx, (name, arr) in enumerate(mats.items()):
        ax = axes[idx // cols][idx % cols]
        share = arr / np.maximum(arr.sum(axis=1, keepdims=True), 1)
        ax.imshow(share, cmap="Blues", vmin=0, vmax=1)
        for i in range(k):
            for j in range(k):
                ax.text(
                    j,
                    i,
                    str(arr[i, j]),
                    ha="center",
                    va="center",
                    fontsize=7,
                    color="white" if share[i, j] > 0.5 else "black",
                )
        acc = np.trace(arr) / max(arr.sum(), 1)
        ax.set_title(f"{name} (acc {acc:.4f})", fontsize=9)
        ax.set_xticks(range(k), label_names, rotation=45, ha="right", fontsize=7)
        ax.set_yticks(range(k), label_names, fontsize=7)
        ax.set_xlabel("predicted", fontsize=8)
        ax.set_ylabel("true", fontsize=8)
    for j in range(n, rows * cols):
        axes[j // cols][j % cols].set_visible(False)
    fig.suptitle(title or "Confusion matrices on the test part")
    fig.tight_layout()
    return _save(fig, path)


def plot_bo_history(
    histories: Mapping[str, Sequence[Mapping[str, Any]]],
    path: str | os.PathLike,
    *,
    reference: Mapping[str, float] | None = None,
    ylabel: str = "best validation loss",
    title: str | None = None,
) -> Path:
    """Per study: each trial's objective (pruned trials, as crosses, at the value they were
    stopped with) and the best so far over completed trials; ``reference`` draws a horizontal
    line per study (e.g. the hand-tuned model's validation loss)."""
    if not histories:
        raise ValueError("histories must hold at least one study")
    plt = _pyplot()
    n = len(histories)
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.0 * rows + 0.4), squeeze=False)
    for idx, (name, rows_) in enumerate(histories.items()):
        ax = axes[idx // cols][idx % cols]
        done = [
            (r["number"], r["value"])
            for r in rows_
            if r.get("value") is not None and not r.get("pruned")
        ]
        pruned = [
            (r["number"], r["value"] if r.get("value") is not None else r["last_intermediate"])
            for r in rows_
            if r.get("pruned")
            and (r.get("value") is not None or r.get("last_intermediate") is not None)
        ]
        if done:
            xs, ys = zip(*sorted(done), strict=True)
            ax.scatter(xs, ys, s=14, label="trial")
            ax.step(xs, np.minimum.accumulate(ys), where="post", color="C3", label="best so far")
        if pruned:
            xs, ys = zip(*sorted(pruned), strict=True)
            ax.scatter(xs, ys, s=14, marker="x", color="grey", label="pruned")
        if reference and name in reference and reference[name] is not None:
            ax.axhline(reference[name], color="black", ls="--", lw=0.9, label="hand-tuned")
        values = [v for _, v in done] + [v for _, v in pruned]
        if values and min(values) > 0 and max(values) / min(values) > 20:
            ax.set_yscale("log")
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("trial")
        ax.set_ylabel(ylabel, fontsize=8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    for j in range(n, rows * cols):
        axes[j // cols][j % cols].set_visible(False)
    fig.suptitle(title or "Bayesian optimisation history")
    fig.tight_layout()
    return _save(fig, path)
