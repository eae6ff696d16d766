"""The agent's observation stack: the one place that composes an estimator and the policy's
inputs over a ``ScaraCurrent-v0`` (:func:`observation_wrappers`).

The inputs are the engineered current features (:class:`agents.engineered_features.
PolicyFeatures`, with a state classifier inside or none), the health estimator's outputs
(:class:`agents.health_inputs.HealthPolicyInputs`) or the current summaries
(:class:`agents.current_inputs.CurrentSummaryInputs`). :class:`ObservationPipeline` applies the
same wrappers' transforms to raw observations, so a trained agent can act in an environment
that is not wrapped (evaluation, recording).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from agents.engineered_features import PolicyFeatures
from agents.feature_config import FeatureConfig


class ObservationPipeline:
    """The transforms of a stack of observation wrappers, applied to raw observations.

    ``wrappers`` are innermost first; each must have ``observation(obs)`` and
    ``reset_state()``. Call :meth:`reset` at the start of every episode.
    """

    def __init__(self, wrappers: list[gym.ObservationWrapper]) -> None:
        for w in wrappers:
            if not hasattr(w, "reset_state"):
                raise ValueError(f"{type(w).__name__} has no reset_state(): cannot be replayed")
        self.wrappers = list(wrappers)

    @property
    def observation_space(self) -> spaces.Space:
        """The space of the transformed observations."""
        return self.wrappers[-1].observation_space

    def reset(self) -> None:
        """Forget the episode in every stage."""
        for w in self.wrappers:
            w.reset_state()

    def __call__(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        for w in self.wrappers:
            observation = w.observation(observation)
        return observation


def observation_wrappers(
    env: gym.Env,
    estimators: dict[str, Any] | None = None,
    features: FeatureConfig | None = None,
) -> list[gym.ObservationWrapper]:
    """The agent's observation stack over ``env``, innermost first: an
    :class:`~predictors.wrappers.EstimatorObservation` when ``estimators`` (roles
    ``"classifier"``/``"regressor"`` to estimators or files) are given, then
    :class:`agents.engineered_features.PolicyFeatures`. With a ``"health"`` estimator alone, a
    :class:`~predictors.health.wrapper.HealthObservation` and then
    :class:`~agents.health_inputs.HealthPolicyInputs` (``features.horizon_steps`` its
    horizon, ``features.trend_steps`` its wear trend's window): no feature computed from the
    currents. With ``features.inputs`` of ``"current_summaries"`` (no estimator: a health config's ablation), a
    :class:`~agents.current_inputs.CurrentSummaryInputs` alone. ``stack[-1]`` is the
    environment the policy acts in."""
    stack: list[gym.ObservationWrapper] = []
    inner = env
    features = features or FeatureConfig()
    if features.inputs == "current_summaries":
        if estimators:
            raise ValueError(
                "features inputs='current_summaries' are the inputs of a policy without an "
                f"estimator, got estimator roles {sorted(estimators)}"
            )
        from agents.current_inputs import CurrentSummaryInputs

        return [
            CurrentSummaryInputs(
                env,
                filter_n=features.filter_n,
                reference_steps=features.reference_steps,
                ema_steps=features.ema_steps,
                horizon_steps=features.horizon_steps,
            )
        ]
    if estimators and "health" in estimators:
        from agents.health_inputs import HealthPolicyInputs  # torch only with estimators
        from predictors.health.wrapper import HealthObservation

        if set(estimators) != {"health"}:
            raise ValueError(
                f"a health estimator is the policy's only estimator, got roles {sorted(estimators)}"
            )
        inner = HealthObservation(inner, estimators["health"])
        inputs = HealthPolicyInputs(
            inner, horizon_steps=features.horizon_steps, trend_steps=features.trend_steps
        )
        return [inner, inputs]
    if estimators:
        from predictors.wrappers import EstimatorObservation  # torch only with estimators

        unknown = sorted(set(estimators) - {"classifier", "regressor"})
        if unknown:
            raise ValueError(
                "estimator roles must be 'classifier' and/or 'regressor' (or 'health' alone), "
                f"got {unknown}"
            )
        inner = EstimatorObservation(
            inner, estimators.get("classifier"), estimators.get("regressor")
        )
        stack.append(inner)
    stack.append(PolicyFeatures(inner, features))
    return stack


__all__ = ["ObservationPipeline", "observation_wrappers"]
