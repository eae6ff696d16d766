"""Shared test set-up: headless MuJoCo rendering and small env factories."""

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
