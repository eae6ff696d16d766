"""The Optuna study of a tuning run: its sampler and pruner, created or resumed in its
storage, and counts of its trials."""

from __future__ import annotations

import dataclasses
import json
from typing import Any

from predictors.tuning.settings import SAMPLERS, TuneSettings
from predictors.tuning.storage import open_storage, redact

#: A resumed study reseeds its sampler with ``seed + worker + stride * trials so far`` (a
#: prime, so that the seeds of workers and resumptions do not meet).
_RESUME_SEED_STRIDE = 7919


def make_sampler(name: str, seed: int, n_startup_trials: int) -> Any:
    """``"gp"`` (GPSampler), ``"tpe"`` (TPESampler) or ``"random"`` (RandomSampler)."""
    from optuna.samplers import GPSampler, RandomSampler, TPESampler

    if name == "gp":
        return GPSampler(
            seed=seed,
            n_startup_trials=n_startup_trials,
            warn_independent_sampling=False,
        )
    if name == "tpe":
        return TPESampler(seed=seed, n_startup_trials=n_startup_trials)
    if name == "random":
        return RandomSampler(seed=seed)
    raise ValueError(f"sampler must be one of {SAMPLERS}, got {name!r}")


def make_pruner(settings: TuneSettings) -> Any:
    """A median pruner on the per-epoch validation loss, or none."""
    from optuna.pruners import MedianPruner, NopPruner

    if settings.pruner == "none":
        return NopPruner()
    return MedianPruner(
        n_startup_trials=settings.pruner_startup_trials,
        n_warmup_steps=settings.pruner_warmup_epochs,
    )


def open_study(settings: TuneSettings, storage: str, study_name: str, *, worker: int = 0) -> Any:
    """Create the study or load it (``load_if_exists``); worker ``k`` seeds its sampler with
    ``seed + k`` so that workers do not propose the same points (and a resumed study reseeds
    it by its number of trials, so that it does not repeat its first points)."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    store = open_storage(
        storage,
        heartbeat_interval=settings.heartbeat_interval,
        grace_period=settings.grace_period,
        max_retry=settings.max_retry,
    )
    study = optuna.create_study(
        storage=store,
        study_name=study_name,
        direction="minimize",
        sampler=make_sampler(settings.sampler, settings.seed + worker, settings.startup_trials),
        pruner=make_pruner(settings),
        load_if_exists=True,
    )
    from optuna.trial import TrialState

    n_existing = len(
        study.get_trials(
            deepcopy=False,
            states=(
                TrialState.COMPLETE,
                TrialState.PRUNED,
                TrialState.FAIL,
                TrialState.RUNNING,
            ),
        )
    )
    if n_existing:
        # A resumed study: a sampler seeded as before would replay its first random points.
        study.sampler = make_sampler(
            settings.sampler,
            settings.seed + worker + _RESUME_SEED_STRIDE * n_existing,
            settings.startup_trials,
        )
    if worker == 0 and not study.user_attrs.get("scara_pdm_settings"):
        study.set_user_attr("scara_pdm_settings", _settings_json(settings))
        for params in settings.enqueue:
            study.enqueue_trial(dict(params), skip_if_exists=True)
    return study


def _settings_json(settings: TuneSettings) -> dict[str, Any]:
    d = dataclasses.asdict(settings)
    d["enqueue"] = [dict(p) for p in settings.enqueue]
    return json.loads(json.dumps(d, default=str))


def count_finished(study: Any) -> int:
    """Trials of the study that completed or were pruned (failed ones are not counted)."""
    from optuna.trial import TrialState

    return len(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.PRUNED)))


def require_complete_trial(settings: TuneSettings, storage: str, study_name: str) -> None:
    """Raise ValueError unless the study exists and has a completed trial (without creating
    it): with no trial to run, the best estimator comes from one."""
    from optuna.trial import TrialState

    store = open_storage(
        storage,
        heartbeat_interval=settings.heartbeat_interval,
        grace_period=settings.grace_period,
        max_retry=settings.max_retry,
    )
    try:
        study_id = store.get_study_id_from_name(study_name)
    except KeyError:
        n_complete = 0
    else:
        complete = store.get_all_trials(study_id, deepcopy=False, states=(TrialState.COMPLETE,))
        n_complete = len(complete)
    if n_complete == 0:
        raise ValueError(
            f"n_trials is 0, but study {study_name!r} in {redact(storage)} has no finished "
            "trial, so there is no best estimator to save; run trials first (n_trials >= 1, "
            "e.g. scara-pdm tune --n-trials 20)"
        )
