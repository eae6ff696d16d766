""":func:`tune`: check its inputs, run the trials a study still needs (here or in worker
processes), then build the best estimator and, on request, save it with a summary."""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from pathlib import Path

from predictors.datasets import CurrentDataset
from predictors.scaling import as_dataset_list, fit_scaling
from predictors.training import resolve_device
from predictors.tuning.final_fit import finish_study
from predictors.tuning.objective import BestKeeper
from predictors.tuning.optuna_study import (
    count_finished,
    open_study,
    require_complete_trial,
)
from predictors.tuning.result import TuneResult
from predictors.tuning.settings import TuneSettings
from predictors.tuning.space import SearchSpace
from predictors.tuning.storage import open_storage, resolve_storage
from predictors.tuning.workers import run_worker, run_worker_processes

#: The most local worker processes one call starts.
MAX_WORKERS = 256


def check_tune_inputs(
    settings: TuneSettings,
    *,
    storage: str | os.PathLike | None = None,
    study_name: str | None = None,
    workers: int = 1,
    out_dir: str | os.PathLike = "runs/tune",
    total_trials: int | None = None,
) -> tuple[str, str]:
    """Check what :func:`tune` is given before any data are read or trial runs: the worker
    count, the trial target, that the storage opens and, where no trial would run, that the
    study has a completed trial, and that the device is there (``"cuda"`` with no GPU fails
    here, not inside every trial). Returns the storage URL and the study name."""
    resolve_device(settings.device)
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= MAX_WORKERS:
        raise ValueError(f"workers must be an integer in 1..{MAX_WORKERS}, got {workers!r}")
    if total_trials is not None and (not isinstance(total_trials, int) or total_trials < 1):
        raise ValueError(f"total_trials must be None or an integer >= 1, got {total_trials!r}")
    url = resolve_storage(storage, Path(out_dir))
    name = study_name or settings.default_study_name()
    if settings.n_trials == 0 and total_trials is None:
        require_complete_trial(settings, url, name)
    else:
        open_storage(
            url,
            heartbeat_interval=settings.heartbeat_interval,
            grace_period=settings.grace_period,
            max_retry=settings.max_retry,
        )
    return url, name


def check_tune_data(
    datasets: CurrentDataset | Sequence[CurrentDataset], settings: TuneSettings
) -> None:
    """Check, before the study starts, what every trial would otherwise fail on inside its
    objective: data sets that agree, labels for classification and enough training rows to
    fit the scaling on."""
    items = as_dataset_list(datasets)
    if settings.task == "classification" and any(ds.y is None for ds in items):
        raise ValueError("task='classification' needs labelled data sets (y is None)")
    fit_scaling(items)


def tune(
    datasets: CurrentDataset | Sequence[CurrentDataset],
    settings: TuneSettings,
    space: SearchSpace | None = None,
    *,
    storage: str | os.PathLike | None = None,
    study_name: str | None = None,
    workers: int = 1,
    out_dir: str | os.PathLike = "runs/tune",
    total_trials: int | None = None,
    save: bool = True,
    build_estimator: bool = True,
    progress: bool = True,
) -> TuneResult:
    """Run ``settings.n_trials`` more trials of a study (created or resumed), then build the
    best estimator and, with ``save``, write it and a summary into ``out_dir``.

    ``total_trials``, when given, instead runs only as many trials as the study lacks to have
    that many completed or pruned ones (a rerun after an interruption finishes the budget).
    ``workers > 1`` starts that many local processes on the same study (the trials are shared
    out); other machines may join the same study with the same storage URL and name.
    ``build_estimator=False`` skips building (and saving) the best estimator, for workers whose
    study is finished elsewhere. With ``settings.ensemble_size`` > 1 the best estimator is a
    seed ensemble (:func:`~predictors.tuning.final_fit.fit_final`).
    """
    space = space or SearchSpace()
    if space.augments and settings.task != "classification":
        raise ValueError(
            f"the search space's augmentation needs task='classification', got {settings.task!r}"
        )
    url, name = check_tune_inputs(
        settings,
        storage=storage,
        study_name=study_name,
        workers=workers,
        out_dir=out_dir,
        total_trials=total_trials,
    )
    if settings.n_trials > 0 or total_trials is not None or build_estimator:
        check_tune_data(datasets, settings)
    out = Path(out_dir)
    start = time.perf_counter()
    keeper = BestKeeper()
    n_new = settings.n_trials
    study = None
    if total_trials is not None or workers > 1 or n_new == 0:
        study = open_study(settings, url, name)  # created once, before any workers race
        if total_trials is not None:
            n_new = max(0, total_trials - count_finished(study))
    if n_new == 0:
        pass
    elif workers == 1:
        study = run_worker(
            datasets,
            settings,
            space,
            url,
            name,
            n_new,
            progress=progress,
            keeper=keeper,
        )
    else:
        run_worker_processes(datasets, settings, space, url, name, n_new, workers, study, progress)
    assert study is not None
    return finish_study(
        study,
        datasets,
        settings,
        space,
        url,
        name,
        keeper,
        out,
        save,
        build_estimator,
        time.perf_counter() - start,
        progress=progress,
    )
