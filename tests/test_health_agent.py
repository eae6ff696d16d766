"""A policy on the health estimator: its inputs, and a real PPO run that saves and reloads."""

from __future__ import annotations

import json
import zipfile

import gymnasium as gym
import numpy as np
import pytest
from agent_helpers import tiny_config

import scara_gym  # noqa: F401
from agents.agent_io import ESTIMATOR_MEMBERS, load_policy
from agents.evaluation import evaluate
from agents.health_inputs import HealthPolicyInputs
from agents.observation_stack import observation_wrappers
from agents.training import train_agent
from predictors.health.estimator import save_health_estimator, untrained_estimator
from predictors.health.model import HealthConfig
from predictors.health.wrapper import HealthObservation

CHANNELS = ("J1_rms", "J2_rms", "J3_rms", "J4_rms")
INPUTS = {
    "wear",
    "rul",
    "rul_interval",
    "obstruction_probs",
    "speed",
    "maintenance",
    "operating",
}


@pytest.fixture(scope="module")
def health_file(tmp_path_factory):
    estimator = untrained_estimator(
        CHANNELS, jitter=(), config=HealthConfig(inner_hidden=8, outer_hidden=8)
    )
    return save_health_estimator(tmp_path_factory.mktemp("health") / "h.safetensors", estimator)


def _env(lead_time_s: float, steps: int = 12) -> gym.Env:
    return gym.make(
        "ScaraCurrent-v0",
        randomize=True,
        maintenance={"lead_time_s": lead_time_s, "downtime_s": 2.0},
        max_episode_steps=steps,
    )


def test_the_inputs_are_the_estimate_and_the_operating_status(health_file):
    stack = observation_wrappers(_env(3.0), {"health": health_file})
    assert isinstance(stack[0], HealthObservation) and isinstance(stack[-1], HealthPolicyInputs)
    env = stack[-1]
    assert set(env.observation_space.spaces) == INPUTS | {"maintenance_call"}
    obs, _ = env.reset(seed=3)
    seen = []
    for action in (0, 0, 2, 1, 0, 0, 0, 0):
        obs, *_ = env.step(action)
        assert env.observation_space.contains(obs), obs
        seen.append(
            (float(obs["operating"][0]), float(obs["maintenance_call"][0]), obs["maintenance"][0])
        )
    horizon = 600
    # four working periods, a call counting down over the 3 s lead time, then the 2 s stop
    assert [round(o * horizon) for o, _, _ in seen[:5]] == [1, 2, 3, 4, 5]
    assert [round(c * 3.0) for _, c, _ in seen[2:6]] == [2, 1, 0, 0]
    assert seen[5][2] > 0.0 and seen[5][0] == 0.0  # the stop: operating restarts
    assert seen[6][0] == pytest.approx(1 / horizon)
    env.close()


def _health_obs(inputs: HealthPolicyInputs, wear: float, downtime: float = 0.0) -> dict:
    """A HealthObservation-like observation of ``inputs``' inner space, every joint at ``wear``."""
    obs = {k: np.zeros(s.shape, np.float32) for k, s in inputs.env.observation_space.spaces.items()}
    obs["wear"][:] = wear
    obs["speed"][0] = 1.0
    obs["maintenance"][0] = downtime
    return obs


def test_the_wear_trend_is_the_growth_over_the_recent_periods_of_a_life(health_file):
    """With ``trend_steps`` the policy also reads how fast the estimated wear grows: the slope
    over the last ``trend_steps`` running periods times ``trend_steps``; a stop starts afresh,
    and the reset's period at rest is not a running period."""
    from agents.feature_config import FeatureConfig

    stack = observation_wrappers(_env(3.0), {"health": health_file}, FeatureConfig(trend_steps=4))
    inputs = stack[-1]
    assert inputs.observation_space["wear_trend"].shape == (4,)
    inputs.reset_state()
    trends = [inputs.observation(_health_obs(inputs, w))["wear_trend"] for w in (0.5, 0.0, 0.1)]
    assert np.allclose(trends[0], 0.0) and np.allclose(trends[1], 0.0)  # the reset, one period
    assert np.allclose(trends[2], 0.4)  # 0.1 a period, over 4 periods
    for w in (0.3, 0.6):  # the window: 0.0, 0.1, 0.3, 0.6, slope 0.2 a period
        trend = inputs.observation(_health_obs(inputs, w))["wear_trend"]
    assert np.allclose(trend, 0.8)
    trend = inputs.observation(_health_obs(inputs, 0.9))["wear_trend"]  # 0.1 .. 0.9: 0.27
    assert np.allclose(trend, 1.0)  # 1.08 over 4 periods, clipped
    assert np.allclose(inputs.observation(_health_obs(inputs, 0.4, downtime=2.0))["wear_trend"], 0)
    assert np.allclose(inputs.observation(_health_obs(inputs, 0.0))["wear_trend"], 0.0)
    assert np.allclose(inputs.observation(_health_obs(inputs, 0.05))["wear_trend"], 0.2)
    env = stack[-1]
    obs, _ = env.reset(seed=3)
    for action in (0, 0, 2, 1, 0, 0):
        obs, *_ = env.step(action)
        assert env.observation_space.contains(obs), obs
    env.close()
    with pytest.raises(ValueError, match="trend_steps"):
        FeatureConfig(trend_steps=-1)


def test_a_health_estimator_is_the_policys_only_estimator(health_file):
    with pytest.raises(ValueError, match="only estimator"):
        observation_wrappers(_env(0.0), {"health": health_file, "classifier": health_file})


def test_ppo_trains_on_the_health_estimate_and_reloads_without_current_features(
    health_file, tmp_path
):
    """A real PPO run (256 steps) on the health inputs: the agent file carries the health
    estimator, and the reloaded policy acts in a fresh environment of its own kind."""
    env_kwargs = {"randomize": True, "maintenance": {"lead_time_s": 5.0, "downtime_s": 2.0}}
    cfg = tiny_config(env=env_kwargs)
    outcome = train_agent(
        cfg, tmp_path, estimator_files={"health": health_file}, progress=False, tensorboard=False
    )
    with zipfile.ZipFile(outcome.final) as zf:
        assert ESTIMATOR_MEMBERS["health"] in zf.namelist()
    env = gym.make("ScaraCurrent-v0", max_episode_steps=10, **env_kwargs)
    policy = load_policy(outcome.final, env)
    stats = evaluate(env, policy, [2_600_000])
    assert stats[0].steps == 10 and np.isfinite(stats[0].episode_return)
    assert set(policy.pipeline.wrappers[-1].observation_space.spaces) == INPUTS | {
        "maintenance_call"
    }
    env.close()


def test_a_health_agent_warm_starts_from_the_lead_aware_teacher(health_file, tmp_path):
    """The warm start works on the health inputs: the teacher (the lead-aware oracle at this
    lead time) labels the health stack's observations, which carry no engineered feature to
    calibrate, and the cloned policy is written before RL."""
    from agents.pretrain import PretrainConfig

    env_kwargs = {"randomize": True, "maintenance": {"lead_time_s": 5.0, "downtime_s": 2.0}}
    teacher = PretrainConfig(teacher="oracle", threshold=0.05, episodes=2, epochs=2)
    cfg = tiny_config(env=env_kwargs, pretrain=teacher)
    outcome = train_agent(
        cfg, tmp_path, estimator_files={"health": health_file}, progress=False, tensorboard=False
    )
    assert outcome.pretrained is not None and outcome.pretrained.is_file()
    report = json.loads((tmp_path / "pretrain.json").read_text())
    assert report["peak_sensitivity"] == [] and report["samples"] > 0
    policy = load_policy(outcome.pretrained, _env(5.0))
    assert "wear_index" not in policy.pipeline.observation_space.spaces


def test_scara_pdm_train_takes_the_shipped_health_config_and_a_health_file(
    tmp_path, capsys, dq_health_file
):
    """``scara-pdm train --config ppo_health --health FILE`` trains on the health inputs of a
    dq robot with the commanded motion (the config's environment); a health file that does not
    fit the environment is refused in one line before any training."""
    from agents.cli import main

    path = dq_health_file
    out = tmp_path / "run"
    args = ["train", "--config", "ppo_health", "--health", str(path), "--timesteps", "256"]
    args += ["--n-envs", "1", "--eval-episodes", "1", "--max-episode-steps", "16"]
    args += ["--teacher-episodes", "2"]
    assert main([*args, "--out", str(out), "--no-progress", "--no-tensorboard"]) == 0
    env = gym.make("ScaraCurrent-v0", sensor_mode="dq", command_observation=True)
    policy = load_policy(out / "agent.zip", env)
    assert "maintenance_call" in policy.pipeline.observation_space.spaces
    env.close()
    capsys.readouterr()
    assert (
        main(["train", "--config", "ppo", "--health", str(path), "--out", str(tmp_path / "x")]) == 2
    )
    err = capsys.readouterr().err
    assert str(path) in err and "channels" in err and not (tmp_path / "x").exists()


def test_scara_pdm_train_defaults_to_ppo_health_and_without_a_file_trains_the_ablation(
    tmp_path, capsys
):
    """``scara-pdm train`` takes the recommended ``ppo_health`` by default; without ``--health``
    it trains, and says so, the ablation on the summaries of the currents the estimator reads
    (its agent file rebuilds that observation); a state estimator instead of a health one is
    refused in one line, before any work."""
    from agents.agent_io import read_agent_meta
    from agents.cli import main

    out = tmp_path / "ablation"
    args = ["train", "--timesteps", "256", "--n-envs", "1", "--eval-episodes", "1"]
    args += ["--max-episode-steps", "16", "--teacher-episodes", "2"]
    assert main([*args, "--out", str(out), "--no-progress", "--no-tensorboard"]) == 0
    assert "training the ablation" in capsys.readouterr().err
    meta = read_agent_meta(out / "agent.zip")
    assert meta["config"]["estimator"] == "health"
    assert meta["features"]["inputs"] == "current_summaries"
    env = gym.make("ScaraCurrent-v0", sensor_mode="dq", command_observation=True)
    policy = load_policy(out / "agent.zip", env)
    assert "wear" not in policy.pipeline.observation_space.spaces
    env.close()
    bad = ["train", "--classifier", str(tmp_path / "est.safetensors"), "--out", str(tmp_path / "x")]
    assert main(bad) == 2
    assert "--classifier" in capsys.readouterr().err and not (tmp_path / "x").exists()


def test_the_health_threshold_baseline_is_searched_and_evaluated(health_file, tmp_path):
    """``evaluate_all(health=FILE)`` searches the health estimator's threshold on the tuning
    episodes and plays it on the held-out ones beside the other baselines, with its slow
    share; a health file that does not fit the environment is refused before any episode."""
    from agents.evaluate import EvaluationSettings, evaluate_all

    settings = EvaluationSettings(
        episodes=2,
        tuning_episodes=1,
        workers=1,
        max_episode_steps=12,
        grids={
            "fixed_interval": (6,),
            "rms_threshold": (3.0,),
            "health_threshold": (0.5, 0.9),
            "oracle": (0.9,),
        },
        search_rounds=0,
        env={"randomize": True, "maintenance": {"lead_time_s": 3.0, "downtime_s": 2.0}},
    )
    result = evaluate_all(tmp_path / "ev", health=health_file, settings=settings, progress=False)
    entry = result["policies"]["health_threshold"]
    assert entry["kind"] == "health_threshold" and entry["parameter"] in (0.5, 0.9)
    assert entry["episodes"] == 2 and "slow_share" in entry
    assert [r["value"] for r in result["tuning"]["search"]["health_threshold"]] == [0.5, 0.9]
    with pytest.raises(ValueError, match="channels"):
        evaluate_all(
            tmp_path / "bad",
            health=health_file,
            settings=EvaluationSettings(episodes=2, env={"sensor_mode": "dq"}),
            progress=False,
        )
    assert not (tmp_path / "bad").exists()
