"""The environments of the agents: ``ScaraCurrent-v0`` with given arguments (:func:`make_env`,
the one place an agent's environment is made), the same on robots outside the training ranges
(:func:`out_of_range`), the learner's vectorised environments (:func:`make_vec_env`: the
observation stack, a Monitor of unscaled returns, the reward scaled by ``reward_scale``) and how
many processes play the validation episodes (:func:`validation_workers`).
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

#: Robots outside the training ranges (``RandomizationRanges``' defaults: payload 0-4 kg,
#: friction x 0.8-1.25, magnet flux x 0.97-1.03, rotor inertia x 0.9-1.1): a payload at the
#: class's top, more friction, weaker magnets and a heavier rotor.
OUT_OF_RANGE_ROBOTS: dict[str, tuple[float, float]] = {
    "payload_kg": (3.5, 4.0),
    "friction_scale": (1.25, 1.5),
    "flux_scale": (0.93, 0.97),
    "rotor_inertia_scale": (1.1, 1.2),
}
#: Their wear rate multiplier (``WearConfig.rate``'s default: 0.3-2.5): faster wear.
OUT_OF_RANGE_WEAR_RATE: tuple[float, float] = (2.5, 4.0)


def make_env(
    env_kwargs: dict[str, Any] | None = None, max_episode_steps: int | None = None
) -> gym.Env:
    """A plain ``ScaraCurrent-v0`` with the arguments ``env_kwargs`` (a config's ``[env]``) and a
    time limit of ``max_episode_steps`` (None: the one in ``env_kwargs``, else the registered
    one)."""
    import scara_gym  # noqa: F401  (registers ScaraCurrent-v0)

    limit = {} if max_episode_steps is None else {"max_episode_steps": max_episode_steps}
    return gym.make(ENV_ID, **limit, **(env_kwargs or {}))


def out_of_range(env_kwargs: dict[str, Any] | None = None) -> dict[str, Any]:
    """``env_kwargs`` (a config's ``[env]``) on randomised robots outside the training ranges
    (:data:`OUT_OF_RANGE_ROBOTS`, :data:`OUT_OF_RANGE_WEAR_RATE`); the other arguments, and the
    other spreads and fault processes, stay as given. Refused where ``env_kwargs`` sets its own
    ``randomization`` or has no wear to speed up."""
    import dataclasses

    from scara_gym.envs.randomization import RandomizationRanges
    from scara_gym.faults.config import FaultConfig

    kwargs = dict(env_kwargs or {})
    if "randomization" in kwargs:
        raise ValueError(
            f"out of range: the environment already sets randomization={kwargs['randomization']!r}"
        )
    faults = kwargs.get("faults", True)
    if faults is True:
        faults = FaultConfig()
    if not isinstance(faults, FaultConfig) or faults.wear is None:
        raise ValueError(f"out of range needs the wear fault process, got faults={faults!r}")
    kwargs["randomize"] = True
    kwargs["randomization"] = RandomizationRanges(**OUT_OF_RANGE_ROBOTS)
    kwargs["faults"] = dataclasses.replace(
        faults, wear=dataclasses.replace(faults.wear, rate=OUT_OF_RANGE_WEAR_RATE)
    )
    return kwargs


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


__all__ = [
    "ENV_ID",
    "OUT_OF_RANGE_ROBOTS",
    "OUT_OF_RANGE_WEAR_RATE",
    "make_env",
    "make_vec_env",
    "out_of_range",
    "resolve_vec_env",
    "validation_workers",
]
