"""ScaraCurrent-v0 in Gymnasium's and SB3's vectorised environments."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import SubprocVecEnv

import scara_gym  # noqa: F401


def _make(**kwargs):
    # "module:id" imports scara_gym in spawned workers, which registers the environment
    return lambda: gym.make("scara_gym:ScaraCurrent-v0", **kwargs)


@pytest.mark.parametrize("vector_cls", [gym.vector.SyncVectorEnv, gym.vector.AsyncVectorEnv])
def test_gymnasium_vector_envs_step_and_match_single_envs(vector_cls):
    envs = vector_cls([_make(), _make(randomize=True)])
    obs, _ = envs.reset(seed=[3, 4])
    assert obs["currents"].shape == (2, 240, 4)
    for _ in range(3):
        obs, reward, terminated, truncated, info = envs.step(np.array([0, 1]))
    assert reward.shape == (2,) and np.all(np.isfinite(obs["currents"]))
    envs.close()
    single = gym.make("ScaraCurrent-v0")
    expected, _ = single.reset(seed=3)
    for _ in range(3):
        expected, *_ = single.step(0)
    np.testing.assert_array_equal(obs["currents"][0], expected["currents"])
    single.close()


def test_sb3_subproc_vec_env():
    envs = SubprocVecEnv([_make(), _make()], start_method="spawn")
    envs.seed(5)
    obs = envs.reset()
    assert obs["currents"].shape == (2, 240, 4)
    obs, rewards, dones, infos = envs.step(np.array([0, 2]))
    assert rewards.shape == (2,) and "health" in infos[0]
    envs.close()
