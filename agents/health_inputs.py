"""What a policy on the health estimator reads: the estimate and the robot's operating status.

:class:`HealthPolicyInputs` sits over :class:`~predictors.health.wrapper.HealthObservation`
and keeps only generic quantities, each scaled to about [0, 1]:

* ``"wear"`` (4,): the estimated wear per joint;
* ``"rul"`` (4,) and ``"rul_interval"`` (4, 2): the remaining useful life at the present
  speed and its 90 % interval, as ``log1p(rul_s) / log1p(RUL_CAP_S)`` (a minute and an hour
  differ as much as a second and a minute do, for a decision taken each period);
* ``"obstruction_probs"`` (4,);
* ``"speed"`` (1,): the speed setting over the nominal one;
* ``"maintenance"`` (1,): the downtime left over the downtime;
* ``"maintenance_call"`` (1,): with a lead time, the time until the technician arrives over
  the lead time;
* ``"operating"`` (1,): the periods since the last maintenance over ``horizon_steps``.

The status entries (the last four) are :class:`agents.policy_status.OperatingStatus`'s, which the no-estimator
ablation's inputs (:class:`agents.current_inputs.CurrentSummaryInputs`) share.

Nothing here is computed from the currents: where the estimator learns what a robot's
currents say about its health, the policy learns what to do about it.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from agents.policy_status import DEFAULT_HORIZON_STEPS, OperatingStatus
from predictors.health.dataset import RUL_CAP_S
from predictors.health.wrapper import HEALTH_KEYS


def _box(shape: tuple[int, ...], high: float = 1.0) -> spaces.Box:
    return spaces.Box(0.0, high, shape, np.float32)


class HealthPolicyInputs(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """The health estimate and the operating status, scaled (see the module)."""

    def __init__(self, env: gym.Env, horizon_steps: int = DEFAULT_HORIZON_STEPS) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, horizon_steps=horizon_steps)
        gym.ObservationWrapper.__init__(self, env)
        space = env.observation_space
        needed = {*HEALTH_KEYS, "speed", "maintenance"}
        if not isinstance(space, spaces.Dict) or not needed <= set(space.spaces):
            raise ValueError(
                f"HealthPolicyInputs needs a HealthObservation's Dict with {sorted(needed)}, "
                f"got {space}"
            )
        self.status = OperatingStatus(env, horizon_steps)
        self.horizon_steps = horizon_steps
        entries = {
            "wear": _box((4,)),
            "rul": _box((4,)),
            "rul_interval": _box((4, 2)),
            "obstruction_probs": _box((4,)),
            **self.status.spaces,
        }
        self.observation_space = spaces.Dict(entries)
        self.reset_state()

    def reset_state(self) -> None:
        """Forget the episode: the next observation (a reset's, the period at rest) counts 0."""
        self.status.reset()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset the environment and the count of periods since maintenance."""
        self.reset_state()
        return super().reset(seed=seed, options=options)

    def observation(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The scaled inputs of one step (counts the periods since maintenance)."""
        scale = np.log1p(RUL_CAP_S)
        return {
            "wear": np.clip(observation["wear"], 0.0, 1.0).astype(np.float32),
            "rul": np.clip(np.log1p(observation["rul_s"]) / scale, 0.0, 1.0).astype(np.float32),
            "rul_interval": np.clip(np.log1p(observation["rul_s_interval"]) / scale, 0.0, 1.0)
            .astype(np.float32)
            .reshape(4, 2),
            "obstruction_probs": np.clip(observation["obstruction_probs"], 0.0, 1.0).astype(
                np.float32
            ),
            **self.status(observation),
        }


__all__ = ["DEFAULT_HORIZON_STEPS", "HealthPolicyInputs"]
