"""HealthObservation: the health estimate streamed into ScaraCurrent-v0's observation."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import scara_gym  # noqa: F401
from predictors.filters import estimator_inputs
from predictors.health.estimator import (
    load_health_estimator,
    save_health_estimator,
    untrained_estimator,
)
from predictors.health.model import HealthConfig
from predictors.health.wrapper import HEALTH_KEYS, HealthObservation

CHANNELS = ("J1_rms", "J2_rms", "J3_rms", "J4_rms")


@pytest.fixture(scope="module")
def estimator():
    config = HealthConfig(inner_hidden=8, outer_hidden=16)
    return untrained_estimator(CHANNELS, jitter=CHANNELS, config=config)


def _env():
    return gym.make("ScaraCurrent-v0", randomize=True, max_episode_steps=8)


def test_adds_the_estimate_in_its_space_and_streams_as_the_estimator_steps(estimator):
    env = HealthObservation(_env(), estimator)
    obs, _ = env.reset(seed=11)
    assert set(HEALTH_KEYS) <= set(obs)
    assert env.observation_space.contains(obs)
    state, n = None, estimator.spec.filter_n
    for _ in range(4):
        obs, *_ = env.step(0)
        assert env.observation_space.contains(obs)
        assert obs["rul_s_interval"].shape == (4, 2)
        x = estimator_inputs(obs["currents"], n, tuple(range(4)))
        expected, state = estimator.step(x, float(obs["speed"][0]), False, state)
        assert np.allclose(obs["wear"], expected.wear, atol=1e-6)
        assert np.allclose(obs["rul_s"], expected.rul_s, rtol=1e-5)
        assert np.all(obs["rul_s_interval"][:, 0] <= obs["rul_s"])
    env.close()


def test_reset_forgets_the_carried_state(estimator):
    env = HealthObservation(_env(), estimator)
    runs = []
    for _ in range(2):
        env.reset(seed=12)
        runs.append([env.step(0)[0]["wear"] for _ in range(3)])
    assert np.allclose(runs[0], runs[1])
    env.close()


def test_loads_a_file_and_refuses_another_sensor_mode(estimator, tmp_path):
    path = save_health_estimator(tmp_path / "h.safetensors", estimator)
    env = HealthObservation(_env(), path)
    assert isinstance(env.estimator, type(load_health_estimator(path)))
    env.close()
    with pytest.raises(ValueError, match="channels"):
        HealthObservation(gym.make("ScaraCurrent-v0", sensor_mode="dq"), estimator)


def test_refuses_to_wrap_twice_and_a_wrong_estimator(estimator):
    env = HealthObservation(_env(), estimator)
    with pytest.raises(ValueError, match="wrapped twice"):
        HealthObservation(env, estimator)
    with pytest.raises(TypeError, match="HealthEstimator"):
        HealthObservation(_env(), 3)


def test_reads_the_q_currents_jitter_and_the_commanded_velocity_in_dq_mode():
    from predictors.health.inputs import command_inputs

    dq = tuple(f"J{j}_{a}" for j in range(1, 5) for a in "dq")
    q = tuple(c for c in dq if c.endswith("_q"))
    est = untrained_estimator(
        dq, jitter=q, command=True, sensor_mode="dq", config=HealthConfig(outer_hidden=8)
    )
    make = dict(sensor_mode="dq", command_observation=True, max_episode_steps=5)
    env = HealthObservation(gym.make("ScaraCurrent-v0", **make), est)
    env.reset(seed=3)
    obs, *_ = env.step(0)
    x = estimator_inputs(obs["currents"], 12, tuple(dq.index(c) for c in q))
    x = np.concatenate([x, command_inputs(obs["command_velocity"], 12)], axis=1)
    expected, _ = est.step(x, float(obs["speed"][0]), False, None)
    assert np.allclose(obs["wear"], expected.wear, atol=1e-6)
    env.close()
    with pytest.raises(ValueError, match="command_observation=True"):
        HealthObservation(gym.make("ScaraCurrent-v0", sensor_mode="dq"), est)
