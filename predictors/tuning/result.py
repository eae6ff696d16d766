"""What a study returns: :class:`TuneResult` (the best trial, counts, the per-trial history)
and the best trial's hyper-parameters, augmentation and display name."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from predictors.augment import AugmentConfig
from predictors.estimator import EnsembleEstimator, Estimator, HyperParams
from predictors.models import LAYER_DISPLAY, validate_layer
from predictors.tuning.settings import TuneSettings
from predictors.tuning.space import AUGMENT_DIMENSIONS, SearchSpace
from predictors.tuning.storage import redact


@dataclass
class TuneResult:
    """A finished (or resumed) study's summary and its best estimator."""

    study_name: str
    storage: str
    settings: TuneSettings
    best_params: dict[str, Any]
    best_hyperparams: HyperParams
    best_value: float
    best_trial: int
    n_trials: int
    n_complete: int  # completed and not stopped by the pruner
    n_pruned: int  # pruned, or stopped by the pruner and completed (GP sampler)
    n_failed: int
    epochs_trained_total: int
    wall_s: float
    history: list[dict[str, Any]] = field(default_factory=list)
    estimator: Estimator | EnsembleEstimator | None = None
    estimator_path: Path | None = None
    ensemble: dict[str, Any] | None = None  # a seed ensemble's members and scores
    best_augment: AugmentConfig = field(default_factory=AugmentConfig)

    def summary(self) -> dict[str, Any]:
        """JSON-ready summary (without the estimator); a seed ensemble's members, their
        seeds, validation losses and test scores beside the ensemble's under ``ensemble``."""
        summary = {
            "study_name": self.study_name,
            "storage": redact(self.storage),
            "layer": self.settings.layer,
            "task": self.settings.task,
            "sampler": self.settings.sampler,
            "n_trials": self.n_trials,
            "n_complete": self.n_complete,
            "n_pruned": self.n_pruned,
            "n_failed": self.n_failed,
            "best_trial": self.best_trial,
            "best_value": self.best_value,
            "best_params": self.best_params,
            "best_hyperparams": self.best_hyperparams.to_dict(),
            "best_augment": self.best_augment.to_dict(),
            "best_epochs": (
                self.estimator.spec.info.get("epochs_trained")
                if self.estimator is not None
                else None
            ),
            "epochs_trained_total": self.epochs_trained_total,
            "wall_s": self.wall_s,
            "estimator_path": str(self.estimator_path) if self.estimator_path else None,
            "history": self.history,
        }
        if self.ensemble is not None:
            summary["ensemble"] = self.ensemble
        return summary


def trial_history(study: Any) -> list[dict[str, Any]]:
    """Per trial: number, state, value, params, epochs trained, wall time and, with rotated
    validation groups, the best validation loss of each rotation (JSON-ready)."""
    from optuna.trial import TrialState

    rows = []
    for t in study.get_trials(deepcopy=False):
        value = None
        if t.state == TrialState.COMPLETE and t.value is not None and math.isfinite(t.value):
            value = float(t.value)
        last_value = None
        if t.intermediate_values:
            inter = t.intermediate_values[max(t.intermediate_values)]
            last_value = float(inter) if math.isfinite(inter) else None
        rows.append(
            {
                "number": t.number,
                "state": t.state.name,
                "value": value,
                "last_intermediate": last_value,
                "params": dict(t.params),
                "epochs_trained": int(t.user_attrs.get("epochs_trained", 0)),
                "wall_s": t.user_attrs.get("wall_s"),
                "worker": t.user_attrs.get("worker"),
                "retry_of": t.system_attrs.get("failed_trial"),
                "pruned": t.state == TrialState.PRUNED or "stopped_by_pruner" in t.user_attrs,
                "rotation_val_losses": t.user_attrs.get("rotation_val_losses"),
                "member_val_losses": t.user_attrs.get("member_val_losses"),
            }
        )
    return rows


def best_hyperparams(params: dict[str, Any], space: SearchSpace) -> HyperParams:
    """HyperParams from a trial's params; fixed dimensions of ``space`` fill the rest (the
    augmentation's are not hyper-parameters of the network: :func:`best_augment`)."""
    fixed = {name: values[0] for name, values in space.dimensions().items()}
    merged = {**fixed, **params}
    return HyperParams.from_dict({k: v for k, v in merged.items() if k not in AUGMENT_DIMENSIONS})


def best_augment(params: dict[str, Any], space: SearchSpace) -> AugmentConfig:
    """The augmentation of a trial's params; fixed ranges of ``space`` fill the rest."""
    values = {name: params.get(name, getattr(space, name)[0]) for name in AUGMENT_DIMENSIONS}
    return AugmentConfig(**{k.removeprefix("augment_"): float(v) for k, v in values.items()})


def model_display_name(layer: str, tuned: bool) -> str:
    """``"LSTM"`` or ``"BO-LSTM"``."""
    base = LAYER_DISPLAY[validate_layer(layer)]
    return f"BO-{base}" if tuned else base
