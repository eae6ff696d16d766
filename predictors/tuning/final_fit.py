"""The end of a tuning run: the best trial's estimator (kept from this process, or trained
again with the same seed and data), as one network or as a seed ensemble of several
(:func:`fit_final`), and, on request, the estimator and a JSON summary on disk."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from predictors.augment import AugmentConfig
from predictors.datasets import CurrentDataset
from predictors.datasets.atomic import atomic_write
from predictors.datasets.splits import with_validation_rotation
from predictors.ensemble import EnsembleEstimator, ensemble_of
from predictors.inference import Estimator
from predictors.metrics import accuracy, r2
from predictors.scaling import as_dataset_list
from predictors.task_windows import build_windows
from predictors.tuning.objective import (
    FAIL_REASON_ATTR,
    BestKeeper,
    fit_with_settings,
    member_plan,
)
from predictors.tuning.result import TuneResult, best_augment, best_hyperparams, trial_history
from predictors.tuning.settings import TuneSettings
from predictors.tuning.space import SearchSpace


def finish_study(
    study: Any,
    datasets: CurrentDataset | Sequence[CurrentDataset],
    settings: TuneSettings,
    space: SearchSpace,
    url: str,
    name: str,
    keeper: BestKeeper,
    out: Path,
    save: bool,
    build_estimator: bool,
    wall_s: float,
    progress: bool = False,
) -> TuneResult:
    """The :class:`TuneResult` of a study whose trials have run, with its best estimator unless
    ``build_estimator`` is off (a seed ensemble with ``settings.ensemble_size`` > 1); with
    ``save``, the estimator and summary go into ``out``."""
    from optuna.trial import TrialState

    trials = study.get_trials(deepcopy=False)
    complete = [t for t in trials if t.state == TrialState.COMPLETE]
    if not complete:
        failed = [t for t in trials if t.state == TrialState.FAIL]
        reasons = [
            t.user_attrs[FAIL_REASON_ATTR] for t in failed if t.user_attrs.get(FAIL_REASON_ATTR)
        ]
        advice = f"the last failed trial's error: {reasons[-1]}" if reasons else "run more trials"
        raise ValueError(
            f"study {name!r} has no completed trial ({len(trials)} trials, {len(failed)} failed), "
            f"so there is no best estimator to save; {advice}"
        )
    best = study.best_trial
    hp = best_hyperparams(best.params, space)
    augment = best_augment(best.params, space)
    estimator = None
    if build_estimator:
        kept = keeper.estimator if keeper.number == best.number else None
        if settings.trial_ensemble and kept is not None:  # the trial trained the ensemble
            estimator = kept
        else:
            estimator = fit_final(
                datasets, settings, hp, first=kept, progress=progress, augment=augment
            )
    epochs_total = sum(int(t.user_attrs.get("epochs_trained", 0)) for t in trials)
    result = TuneResult(
        study_name=name,
        storage=url,
        settings=settings,
        best_params=dict(best.params),
        best_hyperparams=hp,
        best_value=float(best.value),
        best_trial=best.number,
        n_trials=len(trials),
        n_complete=sum("stopped_by_pruner" not in t.user_attrs for t in complete),
        n_pruned=sum(
            t.state == TrialState.PRUNED or "stopped_by_pruner" in t.user_attrs for t in trials
        ),
        n_failed=sum(t.state == TrialState.FAIL for t in trials),
        epochs_trained_total=epochs_total,
        wall_s=wall_s,
        history=trial_history(study),
        estimator=estimator,
        ensemble=ensemble_summary(estimator, datasets) if estimator is not None else None,
        best_augment=augment,
    )
    if save:
        stem = f"best-{settings.layer}-{settings.task}"
        if estimator is not None:
            result.estimator_path = estimator.save(out / f"{stem}.safetensors")
        with atomic_write(out / f"{stem}.json") as handle:
            handle.write(json.dumps(result.summary(), indent=2, default=_json_default).encode())
    return result


def fit_final(
    datasets: CurrentDataset | Sequence[CurrentDataset],
    settings: TuneSettings,
    hp: Any,
    *,
    first: Estimator | None = None,
    progress: bool = False,
    augment: AugmentConfig | None = None,
) -> Estimator | EnsembleEstimator:
    """The final fit of hyper-parameters ``hp`` (the best trial's, or a study's hand-tuned
    ones): one network per seed of ``settings.member_seeds`` on the same data, averaged by an
    :class:`~predictors.ensemble.EnsembleEstimator` (saved as a format-2 file); with
    ``ensemble_size`` 1 the single network, as before. ``first``, the best trial's network
    when this process trained it, is the first member (the trial's seed and data give the
    same weights again), so that only the other members are trained. ``augment``: the
    training-time augmentation of every member (None: off). Where the data sets name
    rotations of their validation groups, member ``i`` validates on rotation ``i`` (cyclically),
    so that the members together train on every training group."""
    from tqdm.auto import tqdm

    plan = member_plan(settings)
    members: list[Estimator] = []
    bar = tqdm(
        plan,
        desc=f"final fit, {len(plan)} seeds",
        unit="member",
        disable=not progress or len(plan) == 1,
    )
    with bar:
        for rotation, seed in bar:
            if seed == settings.seed and first is not None:
                members.append(first)
            else:
                member_settings = dataclasses.replace(settings, seed=seed)
                fit = fit_with_settings(
                    with_validation_rotation(datasets, rotation),
                    member_settings,
                    hp,
                    augment=augment,
                )
                members.append(fit.estimator)
    return members[0] if len(members) == 1 else ensemble_of(members)


def score_test_part(
    estimator: Estimator | EnsembleEstimator, datasets: CurrentDataset | Sequence[CurrentDataset]
) -> tuple[float | None, int]:
    """Accuracy (classification) or mean R² over channels (regression) on every test window
    (split 1) of the estimator's length, each recording normalised as it was trained; None
    where the data have no test window. Returns the score and the number of windows."""
    norm = estimator.spec.recording_norm
    items = as_dataset_list(datasets)
    if norm is not None:
        items = [norm.apply_dataset(ds) for ds in items]
    X, y, _ = build_windows(items, estimator.window, estimator.task, 1)
    if X.shape[0] == 0:
        return None, 0
    if estimator.task == "classification":
        return float(accuracy(y, estimator.predict(X))), int(X.shape[0])
    return float(np.mean(r2(y, estimator.predict(X)))), int(X.shape[0])


def ensemble_summary(
    estimator: Estimator | EnsembleEstimator, datasets: CurrentDataset | Sequence[CurrentDataset]
) -> dict[str, Any] | None:
    """A seed ensemble's members beside it (JSON-ready): the seeds, each member's training
    facts (best validation loss, epochs) and test score, the ensemble's test score and the
    members' mean and sd; None for a single network."""
    if not isinstance(estimator, EnsembleEstimator):
        return None
    metric = "test_accuracy" if estimator.task == "classification" else "test_r2"
    score, n_windows = score_test_part(estimator, datasets)
    members = []
    for member, info in zip(estimator.members, estimator.spec.info["members"], strict=True):
        row = {k: info.get(k) for k in ("seed", "best_val_loss", "best_epoch", "epochs_trained")}
        row[metric] = score_test_part(member, datasets)[0]
        members.append(row)
    scores = [m[metric] for m in members if m[metric] is not None]
    return {
        "size": len(members),
        "seeds": list(estimator.spec.ensemble_seeds),
        "metric": metric,
        "n_test_windows": n_windows,
        metric: score,
        f"member_{metric}_mean": float(np.mean(scores)) if scores else None,
        f"member_{metric}_sd": float(np.std(scores, ddof=1)) if len(scores) > 1 else None,
        "members": members,
    }


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    return str(value)
