"""Bayesian optimisation of the health estimator, as the study's models are tuned: an Optuna
study (GPSampler by default, :func:`predictors.tuning.make_sampler`) in a storage
(:func:`predictors.tuning.resolve_storage`: SQLite in the output folder by default), a median
pruner on the per-epoch validation loss from the space's fewest epochs on (earlier, a trial's
loss under its cosine decay says little about its end), and the best trial's estimator saved.

The validation robots are whole episodes (``validation_fraction`` of the data set's episodes,
spread over it), never split: BO selects on robots the training never saw.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from predictors.datasets.atomic import atomic_write
from predictors.health.dataset import HealthDataset
from predictors.health.estimator import HealthEstimator, health_ensemble, save_health_estimator
from predictors.health.model import HEALTH_LAYERS, INNER_KINDS
from predictors.health.training import HealthFit, HealthHyperParams, fit_health

#: The default file name of the tuned estimator in the output folder.
BEST_FILE = "best-health.safetensors"


@dataclass(frozen=True)
class HealthSearchSpace:
    """Ranges of the tuned quantities (bounds inclusive; learning rate [1/step] and the widths
    on a log scale). Epochs reach 240: the 180-robot study's best sat at the former cap of 120,
    and early stopping ends a fit that no longer improves (docs/health-estimator.md)."""

    layers: tuple[str, ...] = HEALTH_LAYERS
    inners: tuple[str, ...] = ("pool",)
    inner_hidden: tuple[int, int] = (8, 48)
    outer_hidden: tuple[int, int] = (16, 96)
    dropout: tuple[float, float] = (0.0, 0.3)
    learning_rate: tuple[float, float] = (2e-3, 1e-2)
    epochs: tuple[int, int] = (40, 240)
    batch_size: tuple[int, ...] = (4, 8, 16)
    reference_steps: tuple[int | None, ...] = (5,)

    def __post_init__(self) -> None:
        if not self.layers or any(v not in HEALTH_LAYERS for v in self.layers):
            raise ValueError(f"layers must be a non-empty subset of {HEALTH_LAYERS}")
        if not self.inners or any(v not in INNER_KINDS for v in self.inners):
            raise ValueError(f"inners must be a non-empty subset of {INNER_KINDS}")
        for name in ("inner_hidden", "outer_hidden", "epochs"):
            lo, hi = getattr(self, name)
            if not (isinstance(lo, int) and isinstance(hi, int) and 1 <= lo <= hi):
                raise ValueError(f"{name} range must be integers 1 <= lo <= hi, got {lo, hi}")
        d0, d1 = self.dropout
        if not 0.0 <= d0 <= d1 < 1.0:
            raise ValueError(f"dropout range must satisfy 0 <= lo <= hi < 1, got {d0, d1}")
        lo, hi = self.learning_rate
        if not 0 < lo <= hi <= 1:
            raise ValueError(f"learning_rate range must satisfy 0 < lo <= hi <= 1, got {lo, hi}")
        if not self.batch_size or any(not isinstance(b, int) or b < 1 for b in self.batch_size):
            raise ValueError(f"batch_size must be integers >= 1, got {self.batch_size}")

    def suggest(self, trial: Any) -> HealthHyperParams:
        """One point from an Optuna trial (a dimension with one value is not sampled)."""

        def choose(name: str, values: tuple) -> Any:
            return values[0] if len(values) == 1 else trial.suggest_categorical(name, list(values))

        def integer(name: str, bounds: tuple[int, int], log: bool = False) -> int:
            lo, hi = bounds
            return lo if lo == hi else trial.suggest_int(name, lo, hi, log=log)

        def real(name: str, bounds: tuple[float, float], log: bool = False) -> float:
            lo, hi = bounds
            return float(lo) if lo == hi else trial.suggest_float(name, lo, hi, log=log)

        return HealthHyperParams(
            layer=str(choose("layer", self.layers)),
            inner=str(choose("inner", self.inners)),
            inner_hidden=integer("inner_hidden", self.inner_hidden, log=True),
            outer_hidden=integer("outer_hidden", self.outer_hidden, log=True),
            dropout=real("dropout", self.dropout),
            learning_rate=real("learning_rate", self.learning_rate, log=True),
            epochs=integer("epochs", self.epochs),
            batch_size=int(choose("batch_size", self.batch_size)),
            reference_steps=choose("reference_steps", self.reference_steps),
        )


#: A small space for quick runs and tests: LSTM, short training.
QUICK_SPACE = HealthSearchSpace(
    layers=("lstm",), inner_hidden=(8, 16), outer_hidden=(16, 32), epochs=(2, 4)
)
#: The larger preset: the recurrent inner encoder is searched as well (about three times the
#: cost of a trial).
LARGE_SPACE = HealthSearchSpace(inners=INNER_KINDS)
#: A known-good point evaluated first.
START_POINT: dict[str, Any] = {
    "layer": "lstm",
    "inner": "pool",
    "inner_hidden": 24,
    "outer_hidden": 48,
    "dropout": 0.1,
    "learning_rate": 5e-3,
    "epochs": 100,
    "batch_size": 8,
}


def split_robots(
    ds: HealthDataset, validation_fraction: float = 0.2
) -> tuple[HealthDataset, HealthDataset]:
    """Training and validation parts by whole episodes: ``validation_fraction`` of the
    episodes (at least one), spread evenly over the recording (its episodes with a forced
    obstruction come last), validate."""
    if not 0.0 < float(validation_fraction) < 1.0:
        raise ValueError(f"validation_fraction must be in (0, 1), got {validation_fraction!r}")
    episodes = ds.episodes
    if episodes.size < 2:
        raise ValueError(f"the data set needs at least 2 episodes to split, got {episodes.size}")
    n_val = min(episodes.size - 1, max(1, round(episodes.size * float(validation_fraction))))
    picked = np.unique(np.round(np.linspace(episodes.size - 1, 0, n_val)).astype(int))
    val = episodes[picked]
    return ds.select(np.setdiff1d(episodes, val)), ds.select(val)


@dataclass
class HealthTuneResult:
    """A finished study: its best estimator and trial, and every trial's value and params."""

    estimator: HealthEstimator
    best_value: float
    best_params: dict[str, Any]
    trials: list[dict[str, Any]]
    path: Path | None

    def summary(self) -> dict[str, Any]:
        return {
            "best_value": self.best_value,
            "best_params": self.best_params,
            "n_trials": len(self.trials),
            "trials": self.trials,
            "estimator": None if self.path is None else str(self.path),
            "ensemble_seeds": list(self.estimator.spec.ensemble_seeds),
        }


def tune_health(
    ds: HealthDataset,
    out_dir: str | os.PathLike,
    *,
    n_trials: int = 8,
    space: HealthSearchSpace = HealthSearchSpace(),
    sampler: str = "gp",
    seed: int = 0,
    storage: str | None = None,
    study_name: str = "health-gp",
    validation_fraction: float = 0.2,
    enqueue_start: bool = True,
    ensemble_size: int = 1,
    progress: bool = True,
) -> HealthTuneResult:
    """Run ``n_trials`` trials of a study (created or resumed) on ``ds``'s training robots,
    selecting on its validation robots. With the GP sampler a trial the pruner stops is
    completed at its best validation loss so far (the GP learns from completed trials only), as
    :func:`predictors.tuning.make_objective` does. With ``ensemble_size`` K > 1 the saved
    estimator is a seed ensemble (:func:`~predictors.health.estimator.health_ensemble`): the
    best trial's network (seed ``seed``) and K - 1 more fitted at its point with seeds
    ``seed + 1``, ... Writes ``BEST_FILE`` and ``health-tune.json`` into ``out_dir``."""
    import optuna
    from optuna.pruners import MedianPruner

    from predictors.tuning import make_sampler, open_storage, resolve_storage
    from predictors.tuning.settings import check_ensemble_size

    if isinstance(n_trials, bool) or not isinstance(n_trials, int) or n_trials < 1:
        raise ValueError(f"n_trials must be an integer >= 1, got {n_trials!r}")
    check_ensemble_size(ensemble_size)
    train, validation = split_robots(ds, validation_fraction)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(
        storage=open_storage(resolve_storage(storage, out)),
        study_name=study_name,
        direction="minimize",
        sampler=make_sampler(sampler, seed, max(2, min(10, n_trials // 3))),
        pruner=MedianPruner(n_startup_trials=3, n_warmup_steps=space.epochs[0]),
        load_if_exists=True,
    )
    study.set_user_attr("sampler", type(study.sampler).__name__)
    if enqueue_start and not study.trials:
        dims = dataclasses.asdict(space)
        point = {
            k: v for k, v in START_POINT.items() if len(set(dims.get(k + "s", dims.get(k, ())))) > 1
        }
        study.enqueue_trial(_clip(point, space))
    best: dict[str, Any] = {"value": math.inf, "fit": None}

    def objective(trial: Any) -> float:
        hp = space.suggest(trial)
        best_so_far = [math.inf]

        def on_epoch(epoch: int, val: float) -> None:
            best_so_far[0] = min(best_so_far[0], val)
            trial.report(val if math.isfinite(val) else 1e30, epoch)
            if trial.should_prune():
                trial.set_user_attr("stopped_by_pruner", epoch)
                if sampler == "gp":  # GPSampler learns from completed trials only
                    raise _Stopped
                raise optuna.TrialPruned(f"pruned at epoch {epoch}")

        try:
            fit: HealthFit = fit_health(train, validation, hp, seed=seed, callback=on_epoch)
        except _Stopped:
            return best_so_far[0] if math.isfinite(best_so_far[0]) else float("nan")
        trial.set_user_attr("best_epoch", fit.best_epoch)
        trial.set_user_attr("wall_s", fit.wall_s)
        if not math.isfinite(fit.best_val_loss):
            return float("nan")
        if fit.best_val_loss < best["value"]:
            best["value"], best["fit"] = fit.best_val_loss, fit
        return fit.best_val_loss

    study.optimize(objective, n_trials=n_trials, show_progress_bar=progress)
    complete = [t for t in study.trials if t.value is not None and math.isfinite(t.value)]
    if not complete:
        raise ValueError("no trial of the health study completed: nothing to save")
    top = min(complete, key=lambda t: t.value)
    fit = best["fit"]
    hp = space.suggest(optuna.trial.FixedTrial(top.params))
    if fit is None or best["value"] > top.value:  # the best trial ran in an earlier call
        fit = fit_health(train, validation, hp, seed=seed)
    estimator = fit.estimator
    if ensemble_size > 1:
        seeds = range(seed + 1, seed + ensemble_size)
        members = [fit.estimator] + [
            fit_health(train, validation, hp, seed=s).estimator
            for s in tqdm(seeds, desc="ensemble members", disable=not progress)
        ]
        estimator = health_ensemble(members)
    path = save_health_estimator(out / BEST_FILE, estimator)
    result = HealthTuneResult(
        estimator=estimator,
        best_value=float(top.value),
        best_params=dict(top.params),
        trials=[
            {"number": t.number, "state": t.state.name, "value": t.value, "params": t.params}
            for t in study.trials
        ],
        path=path,
    )
    with atomic_write(out / "health-tune.json") as handle:
        handle.write(json.dumps(result.summary(), indent=2, default=str).encode())
    return result


class _Stopped(Exception):
    """Raised from the epoch callback to end a trial the pruner judged poor."""


def _clip(point: dict[str, Any], space: HealthSearchSpace) -> dict[str, Any]:
    """``point`` moved inside ``space``'s ranges and choices."""
    out = dict(point)
    for name in ("inner_hidden", "outer_hidden", "epochs"):
        if name in out:
            lo, hi = getattr(space, name)
            out[name] = int(np.clip(out[name], lo, hi))
    for name in ("dropout", "learning_rate"):
        if name in out:
            lo, hi = getattr(space, name)
            out[name] = float(np.clip(out[name], lo, hi))
    for name, values in (
        ("layer", space.layers),
        ("inner", space.inners),
        ("batch_size", space.batch_size),
    ):
        if name in out and out[name] not in values:
            out[name] = values[0]
    return out


__all__ = [
    "BEST_FILE",
    "LARGE_SPACE",
    "QUICK_SPACE",
    "START_POINT",
    "HealthSearchSpace",
    "HealthTuneResult",
    "split_robots",
    "tune_health",
]
