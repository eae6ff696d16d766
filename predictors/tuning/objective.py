"""The objective of a trial: train an estimator with the trial's hyper-parameters (and
augmentation), report every epoch's validation loss to the pruner, and return the best
validation loss (with rotated validation groups, its mean over the rotations; with trial
ensembles, the mean over the ensemble's members)."""

from __future__ import annotations

import dataclasses
import math
import os
import socket
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from predictors.augment import AugmentConfig
from predictors.datasets import CurrentDataset
from predictors.datasets.splits import validation_rotation_count, with_validation_rotation
from predictors.ensemble import EnsembleEstimator, ensemble_of
from predictors.estimator import Estimator, fit_estimator
from predictors.training import EpochRecord
from predictors.tuning.settings import TuneSettings
from predictors.tuning.space import SearchSpace

#: The user attribute that holds why a trial failed, in one line (Optuna keeps no reason).
FAIL_REASON_ATTR = "fail_reason"
#: What the pruner is told for an epoch whose validation loss is not finite (it needs a number).
DIVERGED_REPORT = 1e30


def fit_with_settings(
    datasets: CurrentDataset | Sequence[CurrentDataset],
    settings: TuneSettings,
    hp: Any,
    callback: Any = None,
    augment: AugmentConfig | None = None,
) -> Any:
    """:func:`fit_estimator` with the study's layer, task, seed, window cap, training overrides
    and residual flag: a trial's fit, and the best trial's again where it was trained elsewhere.
    ``augment`` is the trial's augmentation (None: off)."""
    return fit_estimator(
        datasets,
        settings.layer,
        settings.task,
        hp,
        seed=settings.seed,
        max_windows=settings.max_windows,
        train_overrides=settings.train_overrides(),
        residual=settings.residual,
        callback=callback,
        augment=augment,
    )


def first_line(err: BaseException) -> str:
    """``Type: message`` of an exception, its first line only."""
    lines = str(err).strip().splitlines()
    return f"{type(err).__name__}: {lines[0]}" if lines else type(err).__name__


class _StoppedByPruner(Exception):
    """Raised from the epoch callback to end a trial the pruner judged poor."""


@dataclass
class BestKeeper:
    """Keeps the best estimator trained in this process (saves a retrain at the end): the
    trial's first network, or with trial ensembles the trial's whole ensemble."""

    value: float = math.inf
    number: int | None = None
    estimator: Estimator | EnsembleEstimator | None = None


def member_plan(settings: TuneSettings) -> list[tuple[int, int]]:
    """The (rotation, seed) of every member of the final fit's seed ensemble: member ``i``
    validates on rotation ``i`` (cyclically) and trains with its own seed."""
    return list(enumerate(settings.member_seeds))


def trial_fits(
    datasets: CurrentDataset | Sequence[CurrentDataset], settings: TuneSettings
) -> list[tuple[int, int]]:
    """The (rotation, seed) of every network a trial trains, the pruned one first: one per
    rotation of the validation groups at the study's seed, or with ``trial_ensemble`` the
    final fit's members (:func:`member_plan`)."""
    if settings.trial_ensemble:
        return member_plan(settings)
    return [(r, settings.seed) for r in range(validation_rotation_count(datasets))]


def make_objective(
    datasets: CurrentDataset | Sequence[CurrentDataset],
    settings: TuneSettings,
    space: SearchSpace,
    keeper: BestKeeper | None = None,
) -> Any:
    """The Optuna objective: train with the trial's values, report every epoch's validation
    loss (pruning), return the best validation loss.

    Optuna's GPSampler learns only from completed trials, so a pruned trial would leave no
    trace and the same point would be proposed again; with ``sampler="gp"`` a trial the
    pruner stops is therefore completed with its best validation loss so far (a pessimistic
    value) and marked with the user attribute ``stopped_by_pruner``.

    Where the data sets name rotations of their validation groups
    (:func:`~predictors.datasets.splits.with_validation_rotation`), the trial trains once per
    rotation and returns the mean of the best validation losses (user attribute
    ``rotation_val_losses``); with ``settings.trial_ensemble`` it trains the final fit's seed
    ensemble instead (:func:`trial_fits`; ``member_val_losses``). The pruner watches the first
    network's epochs.
    """
    import optuna

    worker_id = f"{socket.gethostname()}:{os.getpid()}"
    complete_pruned = settings.sampler == "gp"

    def objective(trial: optuna.Trial) -> float:
        hp = space.suggest(trial)
        augment = space.suggest_augment(trial)
        trial.set_user_attr("worker", worker_id)
        start = time.perf_counter()
        best_so_far = [math.inf]

        def on_epoch(rec: EpochRecord) -> None:
            finite = math.isfinite(rec.val_loss)
            if finite:
                best_so_far[0] = min(best_so_far[0], rec.val_loss)
            trial.report(rec.val_loss if finite else DIVERGED_REPORT, rec.epoch)
            if trial.should_prune():
                trial.set_user_attr("epochs_trained", rec.epoch)
                trial.set_user_attr("wall_s", time.perf_counter() - start)
                if complete_pruned:
                    trial.set_user_attr("stopped_by_pruner", rec.epoch)
                    raise _StoppedByPruner
                raise optuna.TrialPruned(f"pruned at epoch {rec.epoch}")

        try:
            extra = {"augment": augment} if augment.enabled else {}  # off: the call as before
            plan = trial_fits(datasets, settings)
            fits = [
                fit_with_settings(
                    with_validation_rotation(datasets, rotation),
                    dataclasses.replace(settings, seed=seed),
                    hp,
                    callback=on_epoch if i == 0 else None,
                    **extra,
                )
                for i, (rotation, seed) in enumerate(plan)
            ]
        except _StoppedByPruner:
            if not math.isfinite(best_so_far[0]):  # no finite loss: not a point for the GP
                trial.set_user_attr(FAIL_REASON_ATTR, "the validation loss diverged (not finite)")
                return float("nan")
            return float(best_so_far[0])
        except ValueError as err:  # the study catches it: the trial fails, the reason is kept
            trial.set_user_attr(FAIL_REASON_ATTR, first_line(err))
            raise
        fit, res = fits[0], fits[0].train
        # the trial's cost: the epochs of all its networks (rotations or ensemble members)
        trial.set_user_attr("epochs_trained", sum(f.train.epochs_trained for f in fits))
        trial.set_user_attr("best_epoch", res.best_epoch)
        trial.set_user_attr("wall_s", time.perf_counter() - start)
        best = res.history[res.best_epoch - 1] if res.best_epoch else None
        if best is not None and best.val_accuracy is not None:
            trial.set_user_attr("val_accuracy", best.val_accuracy)
        losses = [float(f.train.best_val_loss) for f in fits]
        if len(fits) > 1:
            key = "member_val_losses" if settings.trial_ensemble else "rotation_val_losses"
            trial.set_user_attr(key, losses)
        value = sum(losses) / len(losses)
        if not math.isfinite(value):
            trial.set_user_attr(FAIL_REASON_ATTR, "the validation loss diverged (not finite)")
            return float("nan")  # diverged: Optuna marks the trial FAIL
        if keeper is not None and value < keeper.value:
            keeper.value, keeper.number = value, trial.number
            keeper.estimator = (
                ensemble_of([f.estimator for f in fits])
                if settings.trial_ensemble
                else fit.estimator
            )
        return value

    return objective
