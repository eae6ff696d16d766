"""The operating status a maintenance policy reads beside its evidence, scaled to [0, 1].

:class:`OperatingStatus` gives the entries that both the policy on the health estimator
(:class:`agents.health_inputs.HealthPolicyInputs`) and its no-estimator ablation
(:class:`agents.current_inputs.CurrentSummaryInputs`) end with:

* ``"speed"`` (1,): the speed setting over the nominal one;
* ``"maintenance"`` (1,): the downtime left over the downtime;
* ``"maintenance_call"`` (1,): with a lead time, the time until the technician arrives over
  the lead time;
* ``"operating"`` (1,): the periods since the last maintenance over ``horizon_steps``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

#: Periods since maintenance at which ``"operating"`` reads 1 (an episode's default length).
DEFAULT_HORIZON_STEPS = 600


def _box(shape: tuple[int, ...], high: float = 1.0) -> spaces.Box:
    return spaces.Box(0.0, high, shape, np.float32)


class OperatingStatus:
    """The status entries every policy input ends with, scaled to [0, 1] (see the module):
    ``"speed"``, ``"maintenance"``, ``"maintenance_call"`` (with a lead time) and
    ``"operating"``, read from ``env``'s raw observation and maintenance config. Streaming:
    :meth:`reset` at the start of every episode."""

    def __init__(self, env: gym.Env, horizon_steps: int = DEFAULT_HORIZON_STEPS) -> None:
        if isinstance(horizon_steps, bool) or not isinstance(horizon_steps, int):
            raise ValueError(f"horizon_steps must be an integer >= 1, got {horizon_steps!r}")
        if horizon_steps < 1:
            raise ValueError(f"horizon_steps must be an integer >= 1, got {horizon_steps}")
        config = env.unwrapped.maintenance_config
        self.horizon_steps = horizon_steps
        self.nominal_speed = float(config.nominal_speed)
        self.downtime_s = float(config.downtime_s) or 1.0
        self.lead_time_s = float(config.lead_time_s)
        self.with_call = "maintenance_call" in env.observation_space.spaces
        self.reset()

    @property
    def spaces(self) -> dict[str, spaces.Box]:
        """The entries' spaces."""
        entries = {
            "speed": _box((1,), 1.0 / self.nominal_speed),
            "maintenance": _box((1,)),
            "operating": _box((1,)),
        }
        if self.with_call:
            entries["maintenance_call"] = _box((1,))
        return entries

    def reset(self) -> None:
        """Forget the episode: the next observation (a reset's, the period at rest) counts 0."""
        self._operating = -1

    @property
    def periods_since_maintenance(self) -> int:
        """Periods since the last maintenance stop (or the reset) up to the last observation:
        0 at the reset's observation and during a stop."""
        return max(self._operating, 0)

    def __call__(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The scaled entries of one step (counts the periods since maintenance)."""
        downtime = float(observation["maintenance"][0])
        self._operating = 0 if downtime > 0.0 else self._operating + 1
        out = {
            "speed": np.array([float(observation["speed"][0]) / self.nominal_speed], np.float32),
            "maintenance": np.array([min(downtime / self.downtime_s, 1.0)], np.float32),
            "operating": np.array([min(self._operating / self.horizon_steps, 1.0)], np.float32),
        }
        if self.with_call:
            call = float(observation["maintenance_call"][0]) / self.lead_time_s
            out["maintenance_call"] = np.array([min(call, 1.0)], np.float32)
        return out


__all__ = ["DEFAULT_HORIZON_STEPS", "OperatingStatus"]
