"""``HealthObservation``: a saved health estimator as a Gymnasium observation wrapper.

Every step it filters the period's raw ``"currents"`` as the estimator's data set was
recorded (anti-pulse average with its block length, the block jitter of the channels it
names, and the ``"command_velocity"`` averaged per block where the estimator reads it), runs one period of the estimator with the outer layer's state carried from step to
step (with the self-calibration's references, :mod:`predictors.health.inputs`, where the
estimator reads them), and adds per joint:

* ``"wear"`` (4,): wear in [0, 1];
* ``"rul_s"`` (4,): the median remaining useful life at the present speed [s];
* ``"rul_s_interval"`` (4, 2): its 90 % interval (the 0.05 and 0.95 quantiles) [s];
* ``"obstruction_probs"`` (4,): the probability of an active obstruction.

The state is reset on ``reset()`` and in every maintenance stop (the observation's
``"maintenance"`` > 0): a maintained robot starts a new life. On ``reset()`` the estimate is
the fresh state's, as the estimator has seen no period yet.
"""

from __future__ import annotations

import os
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from predictors.filters import estimator_channel_names, estimator_inputs
from predictors.health.dataset import RUL_CAP_S
from predictors.health.estimator import HealthEstimate, HealthEstimator, load_health_estimator
from predictors.health.inputs import COMMAND_CHANNELS, command_inputs
from predictors.wrappers import env_sensor_facts, jitter_indices

#: The entries the wrapper adds.
HEALTH_KEYS: tuple[str, ...] = ("wear", "rul_s", "rul_s_interval", "obstruction_probs")


class HealthObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Adds a health estimator's ``"wear"``, ``"rul_s"``, ``"rul_s_interval"`` and
    ``"obstruction_probs"`` to a Dict observation that holds the raw ``"currents"`` of one
    step, its ``"speed"`` and its ``"maintenance"``."""

    def __init__(self, env: gym.Env, estimator: HealthEstimator | str | os.PathLike) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, estimator=estimator)
        gym.ObservationWrapper.__init__(self, env)
        if isinstance(estimator, str | os.PathLike):
            estimator = load_health_estimator(estimator)
        if not isinstance(estimator, HealthEstimator):
            raise TypeError(
                "estimator must be a HealthEstimator or the path of its .safetensors file, got "
                f"{type(estimator).__name__}"
            )
        space = env.observation_space
        needed = {"currents", "speed", "maintenance"}
        if not isinstance(space, spaces.Dict) or not needed <= set(space.spaces):
            raise ValueError(
                f"HealthObservation needs a Dict observation with {sorted(needed)}, got {space}"
            )
        taken = set(HEALTH_KEYS) & set(space.spaces)
        if taken:
            raise ValueError(f"the observation already holds {sorted(taken)}: wrapped twice?")
        spec = estimator.spec
        facts = env_sensor_facts(env)
        self._jitter = jitter_indices(spec, facts)
        expected = estimator_channel_names(facts["channel_names"], self._jitter)
        if spec.command:
            if "command_velocity" not in space.spaces:
                raise ValueError(
                    "the estimator reads the commanded joint velocity: make the environment "
                    "with command_observation=True"
                )
            expected = expected + COMMAND_CHANNELS
        if tuple(spec.channel_names) != expected:
            raise ValueError(
                f"the estimator's channels {list(spec.channel_names)} do not match the "
                f"environment's {list(expected)}"
            )
        if spec.sensor_mode is not None and spec.sensor_mode != facts["sensor_mode"]:
            raise ValueError(
                f"the estimator was trained on sensor mode {spec.sensor_mode!r}, the "
                f"environment's is {facts['sensor_mode']!r}"
            )
        if facts["samples_per_step"] % spec.filter_n:
            raise ValueError(
                f"the estimator's filter n = {spec.filter_n} does not divide the environment's "
                f"{facts['samples_per_step']} samples per step"
            )
        period = facts["samples_per_step"] / facts["adc_rate_hz"]
        if not np.isclose(period, spec.period_s):
            raise ValueError(
                f"the estimator was trained on decision periods of {spec.period_s:g} s, the "
                f"environment's are {period:g} s"
            )
        self.estimator = estimator
        entries = dict(space.spaces)
        entries["wear"] = spaces.Box(0.0, 1.0, (4,), np.float32)
        entries["rul_s"] = spaces.Box(0.0, np.inf, (4,), np.float32)
        entries["rul_s_interval"] = spaces.Box(0.0, np.inf, (4, 2), np.float32)
        entries["obstruction_probs"] = spaces.Box(0.0, 1.0, (4,), np.float32)
        self.observation_space = spaces.Dict(entries)
        self._state: Any = estimator.init_state()
        self._fresh = self.estimator.step(
            np.zeros((1, len(spec.channel_names)), np.float32), 0.0, True, None
        )[0]
        self._pending_reset = True

    def reset_state(self) -> None:
        """Forget the episode: the carried state starts afresh, and the next observation (a
        reset's) gets the fresh state's estimate."""
        self._state = self.estimator.init_state()
        self._pending_reset = True

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset the environment and the estimator's carried state."""
        self.reset_state()
        return super().reset(seed=seed, options=options)

    def observation(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The observation with this period's health estimate."""
        if self._pending_reset:
            self._pending_reset = False
            return self._with(observation, self._fresh)
        n = self.estimator.spec.filter_n
        x = estimator_inputs(np.asarray(observation["currents"], np.float32), n, self._jitter)
        if self.estimator.spec.command:
            x = np.concatenate([x, command_inputs(observation["command_velocity"], n)], axis=1)
        stop = float(observation["maintenance"][0]) > 0.0
        estimate, self._state = self.estimator.step(
            x, float(observation["speed"][0]), stop, self._state
        )
        return self._with(observation, estimate)

    @staticmethod
    def _with(observation: dict[str, np.ndarray], est: HealthEstimate) -> dict[str, np.ndarray]:
        out = dict(observation)
        out["wear"] = np.clip(est.wear, 0.0, 1.0).astype(np.float32)
        out["rul_s"] = np.clip(est.rul_s, 0.0, 10 * RUL_CAP_S).astype(np.float32)
        out["rul_s_interval"] = np.clip(est.rul_s_interval, 0.0, 10 * RUL_CAP_S).astype(np.float32)
        out["obstruction_probs"] = est.obstruction_probs.astype(np.float32)
        return out


__all__ = ["HEALTH_KEYS", "HealthObservation"]
