"""Shared test set-up: headless MuJoCo rendering, small env factories, and the estimator file
and small trained agent that several agent test files share."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import pytest  # noqa: E402

import scara_gym  # noqa: E402,F401


@pytest.fixture
def make_env():
    """Build ScaraCurrent-v0 environments and close them after the test."""
    envs = []

    def factory(**kwargs):
        env = gym.make("ScaraCurrent-v0", **kwargs)
        envs.append(env)
        return env

    yield factory
    for env in envs:
        env.close()


@pytest.fixture(scope="module")
def classifier_file(tmp_path_factory):
    from test_wrappers import make_estimator

    from predictors.estimator import save_estimator

    return save_estimator(tmp_path_factory.mktemp("est") / "cls.safetensors", make_estimator())


@pytest.fixture(scope="module")
def dq_health_file(tmp_path_factory):
    """An untrained, small health estimator of ``ppo_health``'s environment: the dq currents,
    the q jitter and the commanded motion."""
    from predictors.health.estimator import save_health_estimator, untrained_estimator
    from predictors.health.model import HealthConfig

    dq = tuple(f"J{j}_{axis}" for j in range(1, 5) for axis in ("d", "q"))
    estimator = untrained_estimator(
        dq,
        jitter=tuple(c for c in dq if c.endswith("_q")),
        sensor_mode="dq",
        command=True,
        config=HealthConfig(inner_hidden=8, outer_hidden=8),
    )
    return save_health_estimator(tmp_path_factory.mktemp("health") / "dq.safetensors", estimator)


@pytest.fixture(scope="module")
def trained(tmp_path_factory, classifier_file):
    """A PPO agent with the estimator, trained for 256 steps."""
    from agent_helpers import tiny_config

    from agents.training import train_agent

    out = tmp_path_factory.mktemp("agent")
    cfg = tiny_config(eval_freq=128, eval_episodes=1, checkpoint_freq=128)
    return train_agent(
        cfg, out, estimator_files={"classifier": classifier_file}, progress=False, tensorboard=False
    )
