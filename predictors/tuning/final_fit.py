"""The end of a tuning run: the best trial's estimator (kept from this process, or trained
again with the same seed and data) and, on request, the estimator and a JSON summary on disk."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from predictors.datasets import CurrentDataset
from predictors.datasets.atomic import atomic_write
from predictors.tuning.objective import FAIL_REASON_ATTR, BestKeeper, fit_with_settings
from predictors.tuning.result import TuneResult, best_hyperparams, trial_history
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
) -> TuneResult:
    """The :class:`TuneResult` of a study whose trials have run, with its best estimator unless
    ``build_estimator`` is off; with ``save``, the estimator and summary go into ``out``."""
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
    estimator = None
    if build_estimator and keeper.number == best.number and keeper.estimator is not None:
        estimator = keeper.estimator
    elif build_estimator:  # trained elsewhere: the same seed and data give the same weights again
        estimator = fit_with_settings(datasets, settings, hp).estimator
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
    )
    if save:
        stem = f"best-{settings.layer}-{settings.task}"
        if estimator is not None:
            result.estimator_path = estimator.save(out / f"{stem}.safetensors")
        with atomic_write(out / f"{stem}.json") as handle:
            handle.write(json.dumps(result.summary(), indent=2, default=_json_default).encode())
    return result


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    return str(value)
