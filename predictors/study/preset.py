"""The sizes of one run of the study (:class:`StudyPreset`) and the two presets, ``quick``
and ``full``."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from predictors.augment import AugmentConfig
from predictors.estimator import HyperParams
from predictors.tuning import SearchSpace
from predictors.tuning.settings import check_ensemble_size, check_trial_ensemble


@dataclass(frozen=True)
class StudyPreset:
    """Sizes of one run of the study.

    ``hand_tuned`` is the fixed configuration of the hand-tuned twins, trained for its full
    ``epochs`` (``hand_patience=0``, as the study) with the best validation epoch kept;
    BO trials stop early after ``bo_patience`` epochs without improvement;
    ``hand_augment`` is the hand-tuned twins' training-time augmentation (classification only;
    None: off); ``enqueue_hand_tuned`` makes BO's first trials the hand-tuned configuration,
    once with each readout of the search space, with the hand-tuned spreads where the space
    searches them.
    ``max_train_windows`` subsamples the training windows evenly (None: all);
    ``samples_per_state`` applies when the data are recorded from the simulator.
    ``balanced_classes`` weights the classification loss by inverse class frequency; None
    turns it on when the rarest training label has under a fifth of the commonest's samples
    (a fault log such as the UR3's protective stops).
    ``ensemble_size`` > 1 fits each BO model as a seed ensemble of that many members (seeds
    ``seed``, ``seed + 1``, ...; the hand-tuned twins stay single networks);
    ``trial_ensemble`` makes every BO trial train and score that ensemble
    (:class:`~predictors.tuning.TuneSettings`).
    """

    name: str
    hand_tuned: HyperParams
    space: SearchSpace
    n_trials: int
    sampler: str = "gp"
    bo_patience: int = 5
    hand_patience: int = 0
    pruner_warmup_epochs: int = 2
    max_train_windows: int | None = None
    samples_per_state: int = 10_000
    minirocket_kernels: int = 10_000
    minirocket_max_windows: int = 8_000
    residual_regression: bool = False
    enqueue_hand_tuned: bool = False
    balanced_classes: bool | None = None
    notes: tuple[str, ...] = ()
    ensemble_size: int = 1
    hand_augment: AugmentConfig | None = None
    trial_ensemble: bool = False

    def __post_init__(self) -> None:
        if self.hand_augment is not None and not isinstance(self.hand_augment, AugmentConfig):
            raise ValueError(
                f"hand_augment must be None or an AugmentConfig, got {self.hand_augment!r}"
            )
        if (
            isinstance(self.n_trials, bool)
            or not isinstance(self.n_trials, int)
            or (self.n_trials < 1)
        ):
            raise ValueError(f"n_trials must be an integer >= 1, got {self.n_trials!r}")
        check_ensemble_size(self.ensemble_size)
        check_trial_ensemble(self.trial_ensemble, self.ensemble_size)
        if self.max_train_windows is not None and self.max_train_windows < 16:
            raise ValueError(
                f"max_train_windows must be None or >= 16, got {self.max_train_windows}"
            )
        if self.samples_per_state < 100:
            raise ValueError(f"samples_per_state must be >= 100, got {self.samples_per_state}")
        if self.minirocket_max_windows < 16:
            raise ValueError(
                f"minirocket_max_windows must be >= 16, got {self.minirocket_max_windows}"
            )

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        d = dataclasses.asdict(self)
        d["space"] = self.space.to_dict()
        d["notes"] = list(self.notes)
        return d

    def with_windows(self, windows: tuple[int, int] | None) -> StudyPreset:
        """This preset with BO searching ``windows`` [samples] and the hand-tuned window
        clipped into them (None: unchanged)."""
        if windows is None:
            return self
        lo, hi = windows
        window = min(max(self.hand_tuned.window, lo), hi)
        hand = dataclasses.replace(self.hand_tuned, window=window)
        note = f"windows {lo}-{hi} samples (--windows), the hand-tuned window {hand.window}"
        return dataclasses.replace(
            self,
            space=dataclasses.replace(self.space, window=(lo, hi)),
            hand_tuned=hand,
            notes=(*self.notes, note),
        )


PRESETS: dict[str, StudyPreset] = {
    "quick": StudyPreset(
        name="quick",
        hand_tuned=HyperParams(
            learning_rate=3e-3,
            hidden_size=32,
            num_layers=1,
            dropout=0.1,
            batch_size=64,
            epochs=8,
            optimizer="adam",
            window=20,
        ),
        space=SearchSpace(
            learning_rate=(1e-3, 2e-2),
            hidden_size=(8, 64),
            num_layers=(1, 2),
            dropout=(0.0, 0.3),
            batch_size=(32, 64, 128),
            epochs=(3, 8),
            optimizers=("adam", "adamw", "rmsprop"),
            window=(10, 30),
        ),
        n_trials=5,
        bo_patience=3,
        pruner_warmup_epochs=1,
        max_train_windows=2_000,
        samples_per_state=2_000,
        minirocket_kernels=2_000,
        minirocket_max_windows=2_000,
        notes=(
            "quick preset: hidden sizes 8-64 instead of up to 256, at most 8 epochs, 5 BO "
            "trials per model, and an even subsample of at most 2,000 training windows; "
            "simulator recordings are 2,000 samples per state instead of 10,000",
        ),
    ),
    "full": StudyPreset(
        name="full",
        hand_tuned=HyperParams(
            learning_rate=1e-3,
            hidden_size=256,
            num_layers=1,
            dropout=0.2,
            batch_size=64,
            epochs=40,
            optimizer="adam",
            window=20,
        ),
        space=SearchSpace(
            learning_rate=(1e-4, 1e-2),
            hidden_size=(16, 256),
            num_layers=(1, 3),
            dropout=(0.0, 0.5),
            batch_size=(32, 64, 128, 256),
            epochs=(10, 40),
            optimizers=("adam", "adamw", "rmsprop", "sgd"),
            window=(10, 60),
        ),
        n_trials=30,
        bo_patience=6,
        pruner_warmup_epochs=3,
        notes=("full preset: the study's hand-tuned size (hidden 256, 40 epochs), 30 BO trials",),
    ),
}


def get_preset(preset: str | StudyPreset) -> StudyPreset:
    """A preset by name (``"quick"`` or ``"full"``) or the given object."""
    if isinstance(preset, StudyPreset):
        return preset
    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {sorted(PRESETS)}, got {preset!r}")
    return PRESETS[preset]
