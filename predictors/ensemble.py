"""Seed ensembles: several networks of one architecture, trained on the same data with
different seeds, whose state probabilities (classification) or next-sample predictions
(regression, in amperes) are averaged.

A recurrent model trained on a few recordings moves by several points of accuracy from one
seed to the next; the mean of K members' probabilities is steadier than any one of them. The
ensemble has the :class:`~predictors.inference.Estimator`'s inference interface and is saved
as one estimator file (:func:`~predictors.estimator_file.save_estimator`).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from predictors.estimator_spec import EstimatorSpec
from predictors.inference import Estimator, EstimatorFacts, StreamState


def member_spec(spec: EstimatorSpec) -> EstimatorSpec:
    """The spec of one member of an ensemble with ``spec``: the same, as a single network."""
    return dataclasses.replace(spec, ensemble_seeds=())


def ensemble_of(members: Sequence[Estimator]) -> EnsembleEstimator:
    """The ensemble of ``members``, trained on the same data and hyper-parameters with the
    distinct seeds their ``spec.info["seed"]`` names; its info is the first member's, with
    every member's info (seed, epochs, validation loss) under ``"members"``."""
    members = tuple(members)
    if len(members) < 2:
        raise ValueError(f"an ensemble needs at least 2 members, got {len(members)}")
    seeds = tuple(m.spec.info.get("seed") for m in members)
    if any(isinstance(s, bool) or not isinstance(s, int) for s in seeds) or len(set(seeds)) < len(
        seeds
    ):
        raise ValueError(f"members need distinct integer seeds in spec.info, got {list(seeds)}")
    first = members[0].spec
    spec = dataclasses.replace(
        first,
        ensemble_seeds=seeds,
        info={**first.info, "seed": None, "members": [dict(m.spec.info) for m in members]},
    )
    return EnsembleEstimator(members, spec)


class EnsembleEstimator(EstimatorFacts):
    """The average of :class:`~predictors.inference.Estimator` members that share one spec.

    ``spec.ensemble_seeds`` names each member's training seed (one per member, at least two).
    """

    def __init__(self, members: Sequence[Estimator], spec: EstimatorSpec) -> None:
        members = tuple(members)
        if len(members) != spec.n_members or len(members) < 2:
            raise ValueError(
                f"an ensemble needs one member per seed of spec.ensemble_seeds "
                f"({len(spec.ensemble_seeds)}, at least 2), got {len(members)} members"
            )
        single = member_spec(spec)
        for i, m in enumerate(members):
            if not isinstance(m, Estimator):
                raise ValueError(f"member {i} must be an Estimator, got {type(m).__name__}")
            if dataclasses.replace(m.spec, info=single.info) != single:
                raise ValueError(f"member {i}'s spec disagrees with the ensemble's")
        self.members = members
        self.spec = spec

    # -- inference ---------------------------------------------------------------------------
    def predict_proba(self, windows: np.ndarray) -> np.ndarray:
        """The members' mean state probabilities (N, K) for filtered windows (N, T, C) [A]."""
        if self.task != "classification":
            raise ValueError("predict_proba needs a classification estimator")
        return np.mean([m.predict_proba(windows) for m in self.members], axis=0, dtype=np.float64)

    def predict(self, windows: np.ndarray) -> np.ndarray:
        """The most probable state (N,) by the mean probabilities; for a regressor the
        members' mean next filtered sample (N, C) [A]."""
        if self.task == "classification":
            return self.predict_proba(windows).argmax(axis=1).astype(np.int64)
        return np.mean([m.predict(windows) for m in self.members], axis=0).astype(np.float32)

    def init_state(self) -> tuple[StreamState, ...]:
        """Each member's state before the first sample."""
        return tuple(m.init_state() for m in self.members)

    def step(
        self, samples: np.ndarray, state: tuple[StreamState, ...]
    ) -> tuple[np.ndarray, tuple[StreamState, ...]]:
        """The members' mean outputs after each of ``samples`` (n, C) [A], and their states."""
        if not isinstance(state, tuple) or len(state) != len(self.members):
            raise ValueError(
                f"state must be the tuple of {len(self.members)} member states from init_state()"
            )
        outs, after = zip(
            *(m.step(samples, s) for m, s in zip(self.members, state, strict=True)), strict=True
        )
        return np.mean(outs, axis=0).astype(np.float32), tuple(after)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the ensemble to one estimator file, atomically."""
        from predictors.estimator_file import save_estimator  # the file module builds on this

        return save_estimator(path, self)
