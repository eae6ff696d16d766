"""How far a wear read-out (:mod:`agents.wear_readout`) lies from the true wear, and where.

A policy that maintains at a read-out's threshold waits too long where the read-out reads a
worn joint low. The error is split the ways that tell what could undo it: by band of the true
wear (:func:`band_errors`), by episode at high wear (:func:`worst_episodes`), and per joint
and magnet state into a robot-to-robot part, which no threshold undoes, and a part within a
cycle, which smoothing over time could (:func:`readout_errors`). ``studies/maintenance_rules.py``
and ``studies/wear_readout_error.py`` report them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.maintenance_rules import Records

#: Bands of the true largest wear that :func:`band_errors` splits the error by: (low, high).
BANDS = ((0.0, 0.5), (0.5, 0.7), (0.7, 0.8), (0.8, 0.9), (0.9, 1.0))
#: The band of :func:`worst_episodes`: where maintenance is decided.
HIGH = (0.8, 1.0)
#: Worst episodes :func:`worst_episodes` lists.
WORST = 4
#: The wear from which :func:`readout_errors` splits the read-out's error.
ERROR_MIN_WEAR = 0.85


def _same_shape(**arrays: np.ndarray) -> None:
    shapes = {name: np.shape(a) for name, a in arrays.items()}
    if len(set(shapes.values())) != 1:
        raise ValueError(f"{', '.join(shapes)} must have one shape, got {shapes}")


def band_errors(fitted: np.ndarray, truth: np.ndarray) -> list[tuple[float, float, int]]:
    """Per band of :data:`BANDS` (by ``truth``), the mean and RMSE of ``fitted - truth`` and
    the periods it rests on (NaN where the band is empty)."""
    _same_shape(fitted=fitted, truth=truth)
    rows = []
    for lo, hi in BANDS:
        error = (fitted - truth)[(truth >= lo) & (truth < hi)]
        if error.size == 0:
            rows.append((float("nan"), float("nan"), 0))
        else:
            rows.append((float(error.mean()), float(np.sqrt(np.mean(error**2))), error.size))
    return rows


def worst_episodes(
    fitted: np.ndarray, truth: np.ndarray, episode: np.ndarray, n: int = WORST
) -> list[tuple[int, float]]:
    """The ``n`` episodes (ids from ``episode``, one per period) whose mean error at a true wear
    in :data:`HIGH` is lowest, with that error."""
    _same_shape(fitted=fitted, truth=truth, episode=episode)
    use = (truth >= HIGH[0]) & (truth < HIGH[1])
    ids, at = np.unique(episode[use], return_inverse=True)
    means = np.bincount(at, weights=(fitted - truth)[use]) / np.bincount(at)
    order = np.argsort(means)[:n]
    return [(int(ids[i]), float(means[i])) for i in order]


def readout_errors(
    records: Records, per_joint: np.ndarray, min_wear: float = ERROR_MIN_WEAR
) -> list[dict[str, Any]]:
    """Per joint and magnet state (sound, demagnetising), the error of a per-joint wear
    estimate ``per_joint`` (periods, joints) over the periods whose true wear of that joint is
    at least ``min_wear``: its mean (``bias``), its spread over the cycles' means
    (``between_sd``: robot to robot, which no threshold can undo) and within the cycles
    (``within_sd``: what smoothing could), and the ``cycles`` and ``periods`` it rests on."""
    _same_shape(per_joint=per_joint, wear=records.wear)
    rows = []
    for j in range(per_joint.shape[1]):
        for demag in (False, True):
            use = (records.wear[:, j] >= min_wear) & ((records.demag[:, j] > 0) == demag)
            if not use.any():
                continue
            error = per_joint[use, j] - records.wear[use, j]
            cycles = records.cycle[use]
            ids, at = np.unique(cycles, return_inverse=True)
            means = np.bincount(at, weights=error) / np.bincount(at)
            rows.append(
                {
                    "joint": f"J{j + 1}",
                    "demag": demag,
                    "bias": float(error.mean()),
                    "between_sd": float(means.std()),
                    "within_sd": float(np.sqrt(np.mean((error - means[at]) ** 2))),
                    "cycles": len(ids),
                    "periods": int(use.sum()),
                }
            )
    return rows


__all__ = [
    "BANDS",
    "ERROR_MIN_WEAR",
    "HIGH",
    "WORST",
    "band_errors",
    "readout_errors",
    "worst_episodes",
]
