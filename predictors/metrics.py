"""Metrics of the study (RMSE, MAE, R², accuracy, confusion matrix, incorrect predictions) and
the expected calibration error of state probabilities (the agent consumes them as inputs).

Regression metrics are per channel (axis 0 is the sample axis) and in the targets' units
(A for currents).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np


def _pair(y_true: np.ndarray, y_pred: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(y_true, dtype=np.float64)
    b = np.asarray(y_pred, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"y_true and y_pred must have the same shape, got {a.shape} and {b.shape}")
    if a.ndim not in (1, 2) or a.shape[0] < 1:
        raise ValueError(f"y_true must have shape (N,) or (N, C) with N >= 1, got {a.shape}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise ValueError("y_true and y_pred must be finite (no NaN or inf)")
    return a, b


def rmse(y_true: np.ndarray, y_pred: np.ndarray) -> np.ndarray | float:
    """Root-mean-square error per channel (a float for 1-D input)."""
    a, b = _pair(y_true, y_pred)
    out = np.sqrt(np.mean((a - b) ** 2, axis=0))
    return float(out) if out.ndim == 0 else out


def mae(y_true: np.ndarray, y_pred: np.ndarray) -> np.ndarray | float:
    """Mean absolute error per channel (a float for 1-D input)."""
    a, b = _pair(y_true, y_pred)
    out = np.mean(np.abs(a - b), axis=0)
    return float(out) if out.ndim == 0 else out


def r2(y_true: np.ndarray, y_pred: np.ndarray) -> np.ndarray | float:
    """Coefficient of determination per channel: 1 - SS_res / SS_tot.

    A channel with constant targets gets 1.0 when predicted exactly and 0.0 otherwise (the
    ratio is undefined there).
    """
    a, b = _pair(y_true, y_pred)
    ss_res = np.sum((a - b) ** 2, axis=0)
    ss_tot = np.sum((a - a.mean(axis=0)) ** 2, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(ss_tot > 0, 1.0 - ss_res / np.where(ss_tot > 0, ss_tot, 1.0), 0.0)
    out = np.where((ss_tot == 0) & (ss_res == 0), 1.0, out)
    return float(out) if out.ndim == 0 else out


def _labels(y_true: np.ndarray, y_pred: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(y_true)
    b = np.asarray(y_pred)
    if a.shape != b.shape or a.ndim != 1 or a.size < 1:
        raise ValueError(
            f"y_true and y_pred must be 1-D label arrays of equal length >= 1, got {a.shape} "
            f"and {b.shape}"
        )
    for name, arr in (("y_true", a), ("y_pred", b)):
        if not np.issubdtype(arr.dtype, np.integer) or arr.min() < 0:
            raise ValueError(f"{name} must hold non-negative integer labels")
    return a.astype(np.int64), b.astype(np.int64)


def accuracy(y_true: np.ndarray, y_pred: np.ndarray) -> float:
    """Fraction of correct labels."""
    a, b = _labels(y_true, y_pred)
    return float(np.mean(a == b))


def n_incorrect(y_true: np.ndarray, y_pred: np.ndarray) -> int:
    """Number of incorrect predictions (the study's count of misclassified samples)."""
    a, b = _labels(y_true, y_pred)
    return int(np.sum(a != b))


def confusion_matrix(y_true: np.ndarray, y_pred: np.ndarray, n_classes: int) -> np.ndarray:
    """Counts ``C[i, j]`` of samples of true class ``i`` predicted as ``j``, shape (K, K)."""
    a, b = _labels(y_true, y_pred)
    if isinstance(n_classes, bool) or not isinstance(n_classes, int | np.integer) or n_classes < 1:
        raise ValueError(f"n_classes must be an integer >= 1, got {n_classes!r}")
    if max(a.max(), b.max()) >= n_classes:
        raise ValueError(f"labels must be in 0..{n_classes - 1}, got up to {max(a.max(), b.max())}")
    out = np.zeros((n_classes, n_classes), dtype=np.int64)
    np.add.at(out, (a, b), 1)
    return out


def balanced_accuracy(y_true: np.ndarray, y_pred: np.ndarray, n_classes: int) -> float:
    """Mean per-class recall over the classes present in ``y_true`` (robust to imbalance)."""
    cm = confusion_matrix(y_true, y_pred, n_classes)
    support = cm.sum(axis=1)
    present = support > 0
    return float(np.mean(np.diag(cm)[present] / support[present]))


def macro_f1(y_true: np.ndarray, y_pred: np.ndarray, n_classes: int) -> float:
    """Unweighted mean F1 over the classes present in ``y_true`` or ``y_pred``."""
    cm = confusion_matrix(y_true, y_pred, n_classes).astype(np.float64)
    tp = np.diag(cm)
    denom = cm.sum(axis=0) + cm.sum(axis=1)
    present = denom > 0
    return float(np.mean(2 * tp[present] / denom[present]))


def _check_probs(probs: np.ndarray, y_true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(probs, dtype=np.float64)
    y = np.asarray(y_true)
    if p.ndim != 2 or y.shape != (p.shape[0],) or p.shape[0] < 1:
        raise ValueError(
            f"probs must have shape (N, K) and y_true shape (N,), got {p.shape} and {y.shape}"
        )
    if not np.all(np.isfinite(p)) or p.min() < 0 or not np.allclose(p.sum(axis=1), 1.0, atol=1e-4):
        raise ValueError("probs must be finite, non-negative and sum to 1 over axis 1")
    if not np.issubdtype(y.dtype, np.integer) or y.min() < 0 or y.max() >= p.shape[1]:
        raise ValueError(f"y_true must hold integer labels in 0..{p.shape[1] - 1}")
    return p, y.astype(np.int64)


def expected_calibration_error(probs: np.ndarray, y_true: np.ndarray, n_bins: int = 15) -> float:
    """ECE of the top-class confidence: sum over equal-width bins of |accuracy - confidence|
    weighted by the bin's share of samples (0 = perfectly calibrated)."""
    if isinstance(n_bins, bool) or not isinstance(n_bins, int) or not 1 <= n_bins <= 1000:
        raise ValueError(f"n_bins must be an integer in 1..1000, got {n_bins!r}")
    p, y = _check_probs(probs, y_true)
    conf = p.max(axis=1)
    correct = (p.argmax(axis=1) == y).astype(np.float64)
    # Bin i holds confidences in (i/n, (i+1)/n]; a confidence of exactly 0 cannot occur.
    idx = np.clip(np.ceil(conf * n_bins).astype(np.int64) - 1, 0, n_bins - 1)
    ece = 0.0
    for b in range(n_bins):
        mask = idx == b
        if mask.any():
            ece += mask.mean() * abs(correct[mask].mean() - conf[mask].mean())
    return float(ece)


def classification_report(
    y_true: np.ndarray, probs: np.ndarray, label_names: Sequence[str]
) -> dict[str, Any]:
    """JSON-ready summary: accuracy, n_incorrect, confusion (list of lists), ece, balanced
    accuracy, macro F1, n_samples and the label names (the confusion matrix's order)."""
    p, y = _check_probs(probs, y_true)
    k = len(label_names)
    if p.shape[1] != k:
        raise ValueError(f"probs has {p.shape[1]} columns but label_names has {k} names")
    pred = p.argmax(axis=1)
    return {
        "accuracy": accuracy(y, pred),
        "n_incorrect": n_incorrect(y, pred),
        "confusion": confusion_matrix(y, pred, k).tolist(),
        "ece": expected_calibration_error(p, y),
        "balanced_accuracy": balanced_accuracy(y, pred, k),
        "macro_f1": macro_f1(y, pred, k),
        "n_samples": int(y.size),
        "label_names": list(label_names),
    }


def regression_report(
    y_true: np.ndarray, y_pred: np.ndarray, channel_names: Sequence[str]
) -> dict[str, dict[str, float]]:
    """Per channel name: ``{"rmse", "mae", "r2"}`` (targets of shape (N, C))."""
    a, b = _pair(y_true, y_pred)
    if a.ndim != 2 or a.shape[1] != len(channel_names):
        raise ValueError(
            f"y_true must have shape (N, {len(channel_names)}) to match channel_names, "
            f"got {a.shape}"
        )
    e_rmse, e_mae, e_r2 = rmse(a, b), mae(a, b), r2(a, b)
    return {
        str(name): {"rmse": float(e_rmse[i]), "mae": float(e_mae[i]), "r2": float(e_r2[i])}
        for i, name in enumerate(channel_names)
    }
