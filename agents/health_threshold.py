"""The health estimator without RL: call maintenance when its wear estimate reaches a threshold.

It is the baseline an agent on the health estimator (:mod:`agents.health_inputs`) must beat
to show what RL adds to the estimate: the same estimator, streaming as the agent sees it
(:class:`~predictors.health.wrapper.HealthObservation`, restarted by every maintenance), and
one threshold, searched on tuning episodes, on the largest joint's estimated wear.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from agents.observation_stack import ObservationPipeline
from scara_gym.envs.maintenance import ACTION_MAINTAIN, ACTION_NOMINAL


class HealthThreshold:
    """Call maintenance when the largest estimated joint wear reaches ``threshold``; no second
    call while one is pending (``"maintenance_call"``) or the robot is stopped."""

    def __init__(
        self, threshold: float, estimator: Any, env: gym.Env, name: str = "health_threshold"
    ) -> None:
        from predictors.health.wrapper import HealthObservation  # torch only for an estimator

        if not 0.0 < threshold <= 1.0:
            raise ValueError(f"threshold must lie in (0, 1] (a wear), got {threshold}")
        self.threshold = float(threshold)
        self.name = name
        self.pipeline = ObservationPipeline([HealthObservation(env, estimator)])

    def reset(self) -> None:
        self.pipeline.reset()

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> int:
        estimate = self.pipeline(obs)
        waiting = float(obs.get("maintenance_call", np.zeros(1))[0]) > 0.0
        if float(obs["maintenance"][0]) > 0.0 or waiting:
            return ACTION_NOMINAL
        if float(np.max(estimate["wear"])) >= self.threshold:
            return ACTION_MAINTAIN
        return ACTION_NOMINAL


__all__ = ["HealthThreshold"]
