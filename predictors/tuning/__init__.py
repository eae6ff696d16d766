"""Bayesian optimisation of the estimators' hyper-parameters with Optuna.

The objective of a trial is the best validation loss (cross-entropy or MSE in scaled units)
of an estimator trained with the trial's hyper-parameters on the training part; the
validation windows are the chronological tail of each training segment, so the test part is
never seen. Poor trials are pruned on their per-epoch validation loss.

Studies live in an Optuna storage (:mod:`predictors.tuning.storage` lists the forms), so
that any number of worker processes, on one machine or many, can work on one study and a
study can be resumed. :func:`tune` runs a study and builds its best estimator.
"""

from predictors.tuning.final_fit import finish_study
from predictors.tuning.objective import BestKeeper, make_objective
from predictors.tuning.optuna_study import (
    count_finished,
    make_pruner,
    make_sampler,
    open_study,
    require_complete_trial,
)
from predictors.tuning.result import (
    TuneResult,
    best_hyperparams,
    model_display_name,
    trial_history,
)
from predictors.tuning.runner import MAX_WORKERS, check_tune_inputs, tune
from predictors.tuning.settings import PRUNERS, SAMPLERS, TuneSettings
from predictors.tuning.space import SearchSpace
from predictors.tuning.storage import (
    DEFAULT_DB_NAME,
    RDB_SCHEMES,
    STORAGE_FORMS,
    open_storage,
    redact,
    resolve_storage,
)
from predictors.tuning.workers import run_worker, split_trials

__all__ = [
    "DEFAULT_DB_NAME",
    "MAX_WORKERS",
    "PRUNERS",
    "RDB_SCHEMES",
    "SAMPLERS",
    "STORAGE_FORMS",
    "BestKeeper",
    "SearchSpace",
    "TuneResult",
    "TuneSettings",
    "best_hyperparams",
    "check_tune_inputs",
    "count_finished",
    "finish_study",
    "make_objective",
    "make_pruner",
    "make_sampler",
    "model_display_name",
    "open_storage",
    "open_study",
    "redact",
    "require_complete_trial",
    "resolve_storage",
    "run_worker",
    "split_trials",
    "trial_history",
    "tune",
]
