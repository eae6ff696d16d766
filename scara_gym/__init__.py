"""scara_gym: a MuJoCo SCARA robot whose observations are Hall-sensor stator currents.

``import scara_gym`` registers ``ScaraCurrent-v0`` with Gymnasium.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from scara_gym.envs.scara_current import SCENARIOS, ScaraCurrentEnv

__all__ = ["SCENARIOS", "ScaraCurrentEnv", "MAX_EPISODE_STEPS"]
__version__ = "0.1.0"

MAX_EPISODE_STEPS = 600

if "ScaraCurrent-v0" not in registry:
    register(
        id="ScaraCurrent-v0",
        entry_point="scara_gym.envs.scara_current:ScaraCurrentEnv",
        max_episode_steps=MAX_EPISODE_STEPS,
    )
