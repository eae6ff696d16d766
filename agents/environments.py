"""The environments of the agents: ``ScaraCurrent-v0`` with given arguments (:func:`make_env`,
the one place an agent's environment is made), the learner's vectorised environments
(:func:`make_vec_env`: the observation stack, a Monitor of unscaled returns, the reward scaled by
``reward_scale``) and how many processes play the validation episodes
(:func:`validation_workers`).
"""

from __future__ import annotations

import os
from functools import partial
from typing import TYPE_CHECKING, Any

import gymnasium as gym

from agents.observation_stack import observation_wrappers

if TYPE_CHECKING:  # the config reads agent files, which make their environment here
    from agents.config import AgentConfig

ENV_ID = "ScaraCurrent-v0"


def make_env(
    env_kwargs: dict[str, Any] | None = None, max_episode_steps: int | None = None
) -> gym.Env:
    """A plain ``ScaraCurrent-v0`` with the arguments ``env_kwargs`` (a config's ``[env]``) and a
    time limit of ``max_episode_steps`` (None: the one in ``env_kwargs``, else the registered
    one)."""
    import scara_gym  # noqa: F401  (registers ScaraCurrent-v0)

    limit = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
    return gym.make(ENV_ID, **limit, **(env_kwargs or {}))


def _scale_reward(reward: float, scale: float) -> float:
    return reward * scale


def _make_train_env(config: AgentConfig, estimator_files: dict[str, str], threads: int) -> gym.Env:
    """One training environment: the observation stack, a Monitor (unscaled returns), then the
    learner's reward scaling. Runs in a worker process for ``SubprocVecEnv``."""
    from stable_baselines3.common.monitor import Monitor

    if threads:
        import torch

        torch.set_num_threads(threads)
    env = make_env(config.env, config.max_episode_steps)
    env = observation_wrappers(env, estimator_files or None, config.features)[-1]
    env = Monitor(env)
    return gym.wrappers.TransformReward(env, partial(_scale_reward, scale=config.reward_scale))


def resolve_vec_env(config: AgentConfig) -> str:
    """``"subproc"`` or ``"dummy"``: subprocesses pay only with several envs and CPUs."""
    if config.vec_env != "auto":
        return config.vec_env
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:
        cpus = os.cpu_count() or 1
    return "subproc" if config.n_envs > 1 and cpus > 1 else "dummy"


def make_vec_env(config: AgentConfig, estimator_files: dict[str, str] | None = None) -> Any:
    """The vectorised training environments (not yet seeded)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    kind = resolve_vec_env(config)
    files = {k: str(v) for k, v in (estimator_files or {}).items()}
    fns = [
        partial(_make_train_env, config, files, 1 if kind == "subproc" else 0)
        for _ in range(config.n_envs)
    ]
    if kind == "subproc":
        return SubprocVecEnv(fns)
    return DummyVecEnv(fns)


def validation_workers(config: AgentConfig) -> int:
    """Processes that play the validation episodes: as many as the training's environments
    (at most one per episode) when those run in subprocesses, else one (in-process)."""
    if resolve_vec_env(config) != "subproc":
        return 1
    return min(config.n_envs, config.eval_episodes)


__all__ = ["ENV_ID", "make_env", "make_vec_env", "resolve_vec_env", "validation_workers"]
