"""The one episode loop (:func:`scara_gym.episodes.play`): what it steps and when it stops."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from scara_gym.envs.maintenance import ACTION_MAINTAIN, ACTION_NOMINAL
from scara_gym.episodes import play


class _CountSteps(gym.Wrapper):
    """Counts the steps the loop takes."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.steps = 0

    def step(self, action):
        self.steps += 1
        return self.env.step(action)


def test_play_steps_until_the_time_limit_and_chains_the_transitions(make_env):
    """From ``reset(seed)`` to truncation: each step acts on the observation and info that the
    last one led to, and only the last transition ends the episode."""
    env = make_env(max_episode_steps=6)
    first_obs, first_info = env.reset(seed=4)
    seen = []

    def act(obs, info):
        seen.append((obs, info))
        return ACTION_NOMINAL

    steps = list(play(env, act, seed=4))
    assert len(steps) == 6
    np.testing.assert_array_equal(steps[0].obs["currents"], first_obs["currents"])
    np.testing.assert_array_equal(steps[0].info["health"], first_info["health"])
    for before, after in zip(steps, steps[1:], strict=False):
        assert after.obs is before.next_obs and after.info is before.next_info
    assert [s.done for s in steps] == [False] * 5 + [True]
    assert steps[-1].truncated and not steps[-1].terminated
    assert [obs for obs, _ in seen] == [s.obs for s in steps]
    assert all(s.action == ACTION_NOMINAL for s in steps)


def test_play_ends_on_a_failure(make_env):
    """A worn-out joint ends the episode with ``terminated`` before the time limit."""
    env = make_env(max_episode_steps=200)
    wear = {"J4": 0.999}
    steps = list(play(env, lambda obs, info: ACTION_NOMINAL, seed=1, options={"wear": wear}))
    assert steps[-1].terminated and steps[-1].next_info["failure_reason"] is not None
    assert len(steps) < 200 and not any(s.done for s in steps[:-1])


def test_play_steps_no_further_than_the_caller_reads(make_env):
    """Leaving the loop early (a step cap) takes no extra step, so a capped recording is the
    same as the first steps of an uncapped one."""
    env = _CountSteps(make_env(max_episode_steps=50))
    capped = []
    for step in play(env, lambda obs, info: ACTION_MAINTAIN, seed=2):
        capped.append(step)
        if len(capped) == 3:
            break
    assert env.steps == 3
    full = list(play(env, lambda obs, info: ACTION_MAINTAIN, seed=2))
    for a, b in zip(capped, full, strict=False):
        np.testing.assert_array_equal(a.next_obs["currents"], b.next_obs["currents"])
        assert a.reward == b.reward
