"""How a study is run: model, task, sampler, pruner, trial budget, early stopping and the
heartbeat settings of RDB storages, validated once."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from predictors.models import validate_layer, validate_task
from predictors.training import DEVICES

#: Samplers: Gaussian-process BO (default), TPE, and random search for comparison.
SAMPLERS: tuple[str, ...] = ("gp", "tpe", "random")
#: Pruners of poor trials on the intermediate validation loss.
PRUNERS: tuple[str, ...] = ("median", "none")
#: The most members a final fit's seed ensemble may have (each costs one more final fit).
MAX_ENSEMBLE_SIZE = 16


def check_ensemble_size(size: object) -> int:
    """``size`` if it is a number of seed-ensemble members (an integer in
    1..``MAX_ENSEMBLE_SIZE``), else a ValueError that says so."""
    if isinstance(size, bool) or not isinstance(size, int) or not 1 <= size <= MAX_ENSEMBLE_SIZE:
        raise ValueError(
            f"ensemble_size must be an integer in 1..{MAX_ENSEMBLE_SIZE}, got {size!r}"
        )
    return size


def check_trial_ensemble(flag: object, ensemble_size: int) -> bool:
    """``flag`` if it is a valid ``trial_ensemble`` for ``ensemble_size`` members (True needs
    at least 2: the ensemble each trial trains), else a ValueError that says so."""
    if not isinstance(flag, bool):
        raise ValueError(f"trial_ensemble must be True or False, got {flag!r}")
    if flag and ensemble_size < 2:
        raise ValueError(
            "trial_ensemble=True needs ensemble_size >= 2 (the ensemble each trial trains), "
            f"got ensemble_size={ensemble_size}"
        )
    return flag


@dataclass(frozen=True)
class TuneSettings:
    """How one study is run.

    ``n_startup_trials`` (random trials before the model-based sampler starts) defaults to a
    third of ``n_trials`` (2..10); ``n_trials=0`` runs none (only the best estimator is
    built). ``patience`` [epochs] is each trial's early stopping;
    ``max_windows`` subsamples the training windows; ``heartbeat_interval`` and
    ``grace_period`` [s] apply to RDB storages; a heartbeat-stale trial is re-queued up to
    ``max_retry`` times. ``enqueue`` holds parameter dicts to evaluate first. ``residual``
    needs the regression task and ``balanced_classes`` the classification task.
    ``ensemble_size`` > 1 makes the best trial's final fit a seed ensemble of that many
    members, trained with seeds ``seed``, ``seed + 1``, ... on the same data and
    hyper-parameters (1: the single network, as the trials). ``trial_ensemble`` (with
    ``ensemble_size`` > 1) makes every trial train that whole ensemble, member ``i`` validating
    on rotation ``i`` of the validation groups, and score the mean of the members' best
    validation losses: one network's loss moves with its training seed as much as the good
    configurations differ (``benchmarks/validation_ranking.py``), so single-network trials
    choose among them by chance. The best trial's members are the final estimator.
    """

    layer: str = "lstm"
    task: str = "classification"
    sampler: str = "gp"
    n_trials: int = 20
    seed: int = 0
    pruner: str = "median"
    n_startup_trials: int | None = None
    pruner_startup_trials: int = 3
    pruner_warmup_epochs: int = 2
    patience: int = 5
    max_windows: int | None = None
    residual: bool = False
    balanced_classes: bool = False
    device: str = "auto"
    heartbeat_interval: int = 10
    grace_period: int | None = 30
    max_retry: int = 2
    timeout_s: float | None = None
    enqueue: tuple[dict[str, Any], ...] = ()
    ensemble_size: int = 1
    trial_ensemble: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "layer", validate_layer(self.layer))
        validate_task(self.task)
        if self.sampler not in SAMPLERS:
            raise ValueError(f"sampler must be one of {SAMPLERS}, got {self.sampler!r}")
        if self.pruner not in PRUNERS:
            raise ValueError(f"pruner must be one of {PRUNERS}, got {self.pruner!r}")
        for name, lo in (
            ("n_trials", 0),
            ("seed", 0),
            ("pruner_startup_trials", 0),
            ("pruner_warmup_epochs", 0),
            ("patience", 0),
            ("heartbeat_interval", 1),
            ("max_retry", 0),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
        check_ensemble_size(self.ensemble_size)
        check_trial_ensemble(self.trial_ensemble, self.ensemble_size)
        if self.n_startup_trials is not None and (
            not isinstance(self.n_startup_trials, int) or self.n_startup_trials < 0
        ):
            raise ValueError(
                f"n_startup_trials must be None or >= 0, got {self.n_startup_trials!r}"
            )
        if self.grace_period is not None and (
            not isinstance(self.grace_period, int) or self.grace_period <= self.heartbeat_interval
        ):
            raise ValueError(
                f"grace_period must be None or an integer > heartbeat_interval "
                f"({self.heartbeat_interval}), got {self.grace_period!r}"
            )
        if self.max_windows is not None and (
            not isinstance(self.max_windows, int) or self.max_windows < 16
        ):
            raise ValueError(
                f"max_windows must be None or an integer >= 16, got {self.max_windows!r}"
            )
        if self.timeout_s is not None and not self.timeout_s > 0:
            raise ValueError(f"timeout_s must be None or > 0, got {self.timeout_s!r}")
        for name, task in (("residual", "regression"), ("balanced_classes", "classification")):
            value = getattr(self, name)
            if not isinstance(value, bool):
                raise ValueError(f"{name} must be True or False, got {value!r}")
            if value and self.task != task:
                raise ValueError(f"{name}=True needs task={task!r}, got task={self.task!r}")
        if self.device not in DEVICES:
            raise ValueError(f"device must be one of {DEVICES}, got {self.device!r}")

    @property
    def startup_trials(self) -> int:
        """Random trials before the sampler's model takes over."""
        if self.n_startup_trials is not None:
            return self.n_startup_trials
        return int(min(10, max(2, self.n_trials // 3)))

    def train_overrides(self) -> dict[str, Any]:
        """The training settings a trial takes from these settings."""
        return {
            "patience": self.patience,
            "device": self.device,
            "balanced_classes": self.balanced_classes,
        }

    def default_study_name(self) -> str:
        """``<layer>-<task>-<sampler>``, e.g. ``lstm-classification-gp``."""
        return f"{self.layer}-{self.task}-{self.sampler}"

    @property
    def member_seeds(self) -> tuple[int, ...]:
        """The training seeds of the final fit's members: ``seed``, ``seed + 1``, ..."""
        return tuple(range(self.seed, self.seed + self.ensemble_size))
