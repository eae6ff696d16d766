"""The health estimator: per-joint wear, remaining useful life with its uncertainty, and
obstruction probabilities, learned from the current stream at two time scales.

* :mod:`predictors.health.dataset`: the recorded periods and their labels
  (:class:`HealthDataset`, :func:`rul_labels`);
* :mod:`predictors.health.model`: the network (Eq. 4 within and across decision periods);
* :mod:`predictors.health.training` and :mod:`predictors.health.tuning`: training and
  Bayesian optimisation on validation robots;
* :mod:`predictors.health.estimator`: the trained estimator (one network or a seed
  ensemble), streaming, and its file;
* :mod:`predictors.health.wrapper`: :class:`HealthObservation`.

Names other than the data set's load torch on first use, so that recording needs none.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

from predictors.health.dataset import (
    JOINTS,
    RUL_CAP_S,
    HealthDataset,
    concatenate,
    life_ids,
    rul_labels,
)

_LAZY = {
    "HealthConfig": "model",
    "HealthNet": "model",
    "HealthHyperParams": "training",
    "fit_health": "training",
    "HealthSearchSpace": "tuning",
    "tune_health": "tuning",
    "split_robots": "tuning",
    "HealthEstimator": "estimator",
    "HealthSpec": "estimator",
    "health_ensemble": "estimator",
    "load_health_estimator": "estimator",
    "save_health_estimator": "estimator",
    "HealthObservation": "wrapper",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(import_module(f"predictors.health.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'predictors.health' has no attribute {name!r}")


__all__ = [
    "JOINTS",
    "RUL_CAP_S",
    "HealthDataset",
    "concatenate",
    "life_ids",
    "rul_labels",
    *_LAZY,
]
