"""The maintenance estimator's Bayesian optimisation: its search space
(:data:`MAINTENANCE_SPACE_BOUNDS`, :func:`maintenance_search_space`), a known-good first point
and :func:`tune_maintenance_estimator` on a data set of
:func:`agents.maintenance_data.record_maintenance_dataset`.
"""

from __future__ import annotations

import os
from typing import Any

from agents.maintenance_data import MAINTENANCE_LABELS, check_int
from predictors.datasets.container import CurrentDataset

#: The search space of the maintenance estimator: small, fast cells (they run every step of
#: every agent) and windows of one to three pick-and-place cycles; the cells read the samples'
#: changes too (``input_diff``: causal, so the estimator still streams).
MAINTENANCE_SPACE_BOUNDS: dict[str, Any] = {
    "learning_rate": (1e-3, 1e-2),
    "hidden_size": (16, 64),
    "num_layers": (1, 1),
    "dropout": (0.0, 0.3),
    "batch_size": (64, 128, 256),
    "epochs": (4, 12),
    "optimizers": ("adam", "adamw", "rmsprop"),
    "window": (20, 60),
    "input_diffs": (True,),
}
#: A known-good point evaluated first, so that a study of a few trials starts from it.
MAINTENANCE_START_POINT: dict[str, Any] = {
    "learning_rate": 3e-3,
    "hidden_size": 32,
    "dropout": 0.1,
    "batch_size": 128,
    "epochs": 10,
    "optimizer": "adam",
    "window": 40,
}


def maintenance_search_space(**changes: Any) -> Any:
    """The :class:`predictors.tuning.SearchSpace` of the maintenance estimator."""
    from predictors.tuning import SearchSpace  # torch and Optuna: not for recording

    return SearchSpace(**{**MAINTENANCE_SPACE_BOUNDS, **changes})


def tune_maintenance_estimator(
    dataset: CurrentDataset,
    out_dir: str | os.PathLike,
    *,
    n_trials: int = 8,
    layer: str = "lstm",
    sampler: str = "gp",
    seed: int = 0,
    max_windows: int | None = 20_000,
    space: Any = None,
    study_name: str | None = None,
    progress: bool = True,
) -> Any:
    """Bayesian-optimise the maintenance classifier with :func:`predictors.tuning.tune` (same
    pipeline as the study's estimators: GP sampler, pruning, SQLite storage in ``out_dir``).

    The study runs until it has ``n_trials`` finished trials (a rerun resumes it); the first is
    :data:`MAINTENANCE_START_POINT`. Classes are weighted by inverse frequency (critical and
    obstructed periods are rare). Writes ``best-<layer>-classification.safetensors`` and its
    summary into ``out_dir``; returns the :class:`predictors.tuning.TuneResult`.
    """
    from predictors.tuning import TuneSettings, tune  # torch and Optuna: not for recording

    if tuple(dataset.label_names) != MAINTENANCE_LABELS:
        raise ValueError(
            f"dataset labels must be {MAINTENANCE_LABELS} (record_maintenance_dataset), got "
            f"{dataset.label_names}"
        )
    check_int("n_trials", n_trials, 1)
    space = space or maintenance_search_space()
    start = {k: v for k, v in MAINTENANCE_START_POINT.items()}
    start["window"] = min(max(start["window"], space.window[0]), space.window[1])
    start["epochs"] = min(max(start["epochs"], space.epochs[0]), space.epochs[1])
    start["hidden_size"] = min(
        max(start["hidden_size"], space.hidden_size[0]), space.hidden_size[1]
    )
    dims = space.dimensions()
    start = {k: v for k, v in start.items() if len(set(dims[k])) > 1}  # sampled ones only
    settings = TuneSettings(
        layer=layer,
        task="classification",
        sampler=sampler,
        n_trials=n_trials,
        seed=seed,
        patience=3,
        pruner_warmup_epochs=2,
        max_windows=max_windows,
        balanced_classes=True,
        device="cpu",
        enqueue=(start,),
    )
    return tune(
        dataset,
        settings,
        space,
        out_dir=out_dir,
        total_trials=n_trials,
        study_name=study_name or f"maintenance-{layer}-classification-{sampler}",
        progress=progress,
    )


__all__ = [
    "MAINTENANCE_SPACE_BOUNDS",
    "MAINTENANCE_START_POINT",
    "maintenance_search_space",
    "tune_maintenance_estimator",
]
