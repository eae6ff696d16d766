"""What a policy on the health estimator reads: the estimate and the robot's operating status.

:class:`HealthPolicyInputs` sits over :class:`~predictors.health.wrapper.HealthObservation`
and keeps only generic quantities, each scaled to about [0, 1]:

* ``"wear"`` (4,): the estimated wear per joint;
* ``"rul"`` (4,) and ``"rul_interval"`` (4, 2): the remaining useful life at the present
  speed and its 90 % interval, as ``log1p(rul_s) / log1p(RUL_CAP_S)`` (a minute and an hour
  differ as much as a second and a minute do, for a decision taken each period);
* ``"obstruction_probs"`` (4,);
* with ``trend_steps`` > 0, ``"wear_trend"`` (4,): how much the estimated wear grew over the
  last ``trend_steps`` running periods of this life (the least-squares slope of those
  estimates times ``trend_steps``, in [-1, 1]). With a lead time the call must come a lead
  time before the failure, so when to call depends on how fast a joint wears, which one
  estimate of the wear does not tell;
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

from collections import deque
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

    def __init__(
        self, env: gym.Env, horizon_steps: int = DEFAULT_HORIZON_STEPS, trend_steps: int = 0
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, horizon_steps=horizon_steps, trend_steps=trend_steps
        )
        gym.ObservationWrapper.__init__(self, env)
        if isinstance(trend_steps, bool) or not isinstance(trend_steps, int) or trend_steps < 0:
            raise ValueError(
                f"trend_steps must be an integer >= 0 (0: no wear_trend), got {trend_steps!r}"
            )
        space = env.observation_space
        needed = {*HEALTH_KEYS, "speed", "maintenance"}
        if not isinstance(space, spaces.Dict) or not needed <= set(space.spaces):
            raise ValueError(
                f"HealthPolicyInputs needs a HealthObservation's Dict with {sorted(needed)}, "
                f"got {space}"
            )
        self.status = OperatingStatus(env, horizon_steps)
        self.horizon_steps = horizon_steps
        self.trend_steps = trend_steps
        self._recent: deque[np.ndarray] = deque(maxlen=max(trend_steps, 1))
        entries = {
            "wear": _box((4,)),
            "rul": _box((4,)),
            "rul_interval": _box((4, 2)),
            "obstruction_probs": _box((4,)),
            **self.status.spaces,
        }
        if trend_steps:
            entries["wear_trend"] = spaces.Box(-1.0, 1.0, (4,), np.float32)
        self.observation_space = spaces.Dict(entries)
        self.reset_state()

    def reset_state(self) -> None:
        """Forget the episode: the next observation (a reset's, the period at rest) counts 0."""
        self.status.reset()
        self._recent.clear()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset the environment and the count of periods since maintenance."""
        self.reset_state()
        return super().reset(seed=seed, options=options)

    def observation(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The scaled inputs of one step (counts the periods since maintenance)."""
        scale = np.log1p(RUL_CAP_S)
        out = {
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
        if self.trend_steps:
            out["wear_trend"] = self._trend(observation)
        return out

    def _trend(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        """The growth of the estimated wear over the recent running periods of this life (a
        stop starts a new life; the reset's period at rest is not one). Called after the
        status has counted this observation."""
        if self.status.periods_since_maintenance == 0:  # the reset's period, or a stop's
            self._recent.clear()
        else:
            self._recent.append(np.asarray(observation["wear"], np.float64))
        n = len(self._recent)
        if n < 2:
            return np.zeros(4, np.float32)
        t = np.arange(n, dtype=np.float64) - (n - 1) / 2.0
        slope = t @ np.stack(self._recent) / (t @ t)
        return np.clip(slope * self.trend_steps, -1.0, 1.0).astype(np.float32)


__all__ = ["DEFAULT_HORIZON_STEPS", "HealthPolicyInputs"]
