"""ScaraCurrent-v0 as a Gymnasium environment: spaces, checkers, rendering, seeding, bad input."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

from scara_gym import MAX_EPISODE_STEPS, ScaraCurrentEnv
from scara_gym.envs.maintenance import MaintenanceConfig

CHANNELS = {"rms": 4, "abc": 12, "dq": 8}


@pytest.mark.parametrize("mode", ["rms", "abc", "dq"])
def test_checkers_pass_in_every_sensor_mode(mode):
    env = gym.make(
        "ScaraCurrent-v0", sensor_mode=mode, render_mode="rgb_array", width=160, height=120
    )
    gym_check_env(env.unwrapped, skip_render_check=False)
    sb3_check_env(env.unwrapped, warn=True)
    obs, _ = env.reset(seed=1)
    assert obs["currents"].shape == (240, CHANNELS[mode])
    assert obs["currents"].dtype == np.float32
    assert len(env.unwrapped.channel_names) == CHANNELS[mode]
    frame = env.render()
    assert frame.shape == (120, 160, 3) and frame.std() > 1.0
    env.close()


def test_command_observation_is_the_programs_reference_velocity():
    """``command_observation=True`` adds the commanded joint velocity per ADC sample: the
    servo tracks it, it is zero during a maintenance stop and lower at the slow speed; the
    default observation does not carry it."""
    assert "command_velocity" not in gym.make("ScaraCurrent-v0").observation_space.spaces
    env = gym.make(
        "ScaraCurrent-v0",
        sensor_mode="dq",
        command_observation=True,
        maintenance={"lead_time_s": 0.0},  # the stop at the flag
    )
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=True)
    env.reset(seed=2)
    commands, velocities, tops = [], [], {}
    for action in (0,) * 6 + (1,) * 6:
        obs, _, _, _, info = env.step(action)
        assert env.observation_space.contains(obs)
        assert obs["command_velocity"].shape == (240, 4)
        commands.append(obs["command_velocity"])
        velocities.append(info["joint_velocity"])
        tops[action] = np.abs(obs["command_velocity"]).max(axis=0)
    command, velocity = np.concatenate(commands), np.concatenate(velocities)
    for j in range(4):
        assert np.corrcoef(command[:, j], velocity[:, j])[0, 1] > 0.95
    assert np.all(tops[1] < tops[0])
    obs, *_ = env.step(2)  # a maintenance stop: the robot stands still
    assert not np.any(obs["command_velocity"])
    env.close()


def test_registration_and_metadata():
    env = gym.make("ScaraCurrent-v0")
    assert env.spec.max_episode_steps == MAX_EPISODE_STEPS
    assert env.unwrapped.metadata["render_fps"] == round(1.0 / env.unwrapped.decision_period)
    assert env.action_space == gym.spaces.Discrete(3)
    env.close()


def _rollout(seed: int, steps: int, **kwargs):
    env = ScaraCurrentEnv(**kwargs)
    obs, info = env.reset(seed=seed)
    frames = [obs["currents"].tobytes()]
    infos = [info["joint_torque"].tobytes()]
    actions = np.random.default_rng(seed).integers(0, 2, steps)
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(int(a))
        frames.append(obs["currents"].tobytes() + np.float64(reward).tobytes())
        infos.append(info["joint_torque"].tobytes() + info["health"].tobytes())
        if terminated:
            obs, info = env.reset()
    env.close()
    return frames, infos


def test_same_seed_same_bytes_for_a_thousand_steps():
    a = _rollout(7, 1000)
    b = _rollout(7, 1000)
    assert a == b


def test_different_seeds_differ():
    a, _ = _rollout(1, 5)
    b, _ = _rollout(2, 5)
    assert a != b


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"sensor_mode": "hall"}, "sensor_mode"),
        ({"adc_rate": 0.0}, "adc_rate"),
        ({"adc_rate": -240.0}, "adc_rate"),
        ({"physics_rate": -1.0}, "physics_rate"),
        ({"decision_period": 0.0}, "decision_period"),
        ({"physics_rate": 1000.0}, "physics_rate"),
        ({"payload_kg": 4.5}, "payload_kg"),
        ({"payload_kg": -0.1}, "payload_kg"),
        ({"sensor": "fluxgate"}, "sensor"),
        ({"render_mode": "ansi"}, "render_mode"),
        ({"command_observation": "yes"}, "command_observation"),
    ],
)
def test_bad_constructor_arguments_raise(kwargs, name):
    with pytest.raises(ValueError, match=name):
        ScaraCurrentEnv(**kwargs)


@pytest.mark.parametrize("speed", [0.0, -0.5, 1.5])
def test_speed_outside_unit_interval_raises(speed):
    with pytest.raises(ValueError, match=r"nominal_speed.*\(0, 1\]"):
        MaintenanceConfig(nominal_speed=speed)
    env = ScaraCurrentEnv()
    with pytest.raises(ValueError, match=r"speed.*\(0, 1\]"):
        env.reset(seed=0, options={"speed": speed})
    env.close()


@pytest.mark.parametrize("action", [3, -1, 1.5, "0", None])
def test_action_outside_space_raises(action):
    env = ScaraCurrentEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(action)
    env.close()


def test_payload_option_out_of_range_raises():
    env = ScaraCurrentEnv()
    with pytest.raises(ValueError, match=r"payload_kg.*\[0, 4\]"):
        env.reset(seed=0, options={"payload_kg": 5.0})
    env.close()
