"""The health agent's ablation: a policy on generic summaries of the health estimator's input
streams (no estimator), its inputs on a real environment, and a real PPO run that saves and
reloads."""

from __future__ import annotations

import json
import zipfile

import gymnasium as gym
import numpy as np
import pytest
from agent_helpers import tiny_config

import scara_gym  # noqa: F401
from agents.agent_io import ESTIMATOR_MEMBERS, check_agent_file, load_policy
from agents.current_inputs import SUMMARY_KEYS, CurrentSummaryInputs
from agents.evaluation import evaluate
from agents.feature_config import FeatureConfig
from agents.observation_stack import ObservationPipeline, observation_wrappers
from agents.pretrain import PretrainConfig
from agents.teacher_runs import current_summaries, teacher_runs
from agents.training import train_agent
from predictors.filters import estimator_inputs
from predictors.health.estimator import save_health_estimator, untrained_estimator
from predictors.health.inputs import command_inputs, recorded_inputs
from predictors.health.model import HealthConfig
from predictors.reference import channel_levels

DQ = tuple(f"J{j}_{axis}" for j in range(1, 5) for axis in ("d", "q"))
STATUS = {"speed", "maintenance", "maintenance_call", "operating"}
SUMMARIES = FeatureConfig(inputs="current_summaries")
#: a dq robot with the commanded motion (the health configs' environment), a short lead time
ENV_KWARGS = {
    "randomize": True,
    "sensor_mode": "dq",
    "command_observation": True,
    "maintenance": {"lead_time_s": 3.0, "downtime_s": 2.0},
}
#: four working periods, a call, its 3 s lead time, the 2 s stop, then work again
ACTIONS = (0, 0, 0, 1, 2, 0, 0, 0, 0, 0, 0, 0, 0)


def _env(steps: int = 20) -> gym.Env:
    return gym.make("ScaraCurrent-v0", max_episode_steps=steps, **ENV_KWARGS)


def _estimator(**kwargs):
    jitter = tuple(c for c in DQ if c.endswith("_q"))
    config = HealthConfig(inner_hidden=8, outer_hidden=8)
    return untrained_estimator(
        DQ, jitter=jitter, sensor_mode="dq", command=True, config=config, **kwargs
    )


def _raw_episode(seed: int) -> list[dict[str, np.ndarray]]:
    """The raw observations of one episode under :data:`ACTIONS`, the reset's first."""
    env = _env()
    obs, _ = env.reset(seed=seed)
    seen = [obs]
    for action in ACTIONS:
        obs, *_ = env.step(action)
        seen.append(obs)
    env.close()
    return seen


def test_the_inputs_summarise_exactly_the_health_estimators_streams():
    """The channels are the estimator's own (with the q currents' jitter and the commanded
    velocity), and each period's ``level_ratio`` is the RMS of the self-calibrated input the
    estimator would read, computed as a recording computes it (the references restart after
    the stop); the reset's and the stop's periods read no summary, the status counts on."""
    stack = observation_wrappers(_env(), None, SUMMARIES)
    assert len(stack) == 1 and isinstance(stack[0], CurrentSummaryInputs)
    inputs = stack[0]
    assert inputs.channel_names == _estimator().spec.channel_names
    c = len(inputs.channel_names)
    assert c == 16
    assert set(inputs.observation_space.spaces) == set(SUMMARY_KEYS) | STATUS
    raw = _raw_episode(seed=4)
    pipeline = ObservationPipeline(stack)
    pipeline.reset()
    out = [pipeline(obs) for obs in raw]
    for obs in out:
        assert inputs.observation_space.contains(obs), obs
    periods = raw[1:]  # the estimator never reads the reset's observation
    x = np.stack(
        [
            np.concatenate(
                [
                    estimator_inputs(o["currents"], 12, inputs.jitter),
                    command_inputs(o["command_velocity"], 12),
                ],
                axis=1,
            )
            for o in periods
        ]
    )
    speed = np.array([float(o["speed"][0]) for o in periods])
    stop = np.array([float(o["maintenance"][0]) > 0.0 for o in periods])
    z = recorded_inputs(x, speed, stop, np.zeros(len(periods)), 5)
    working = (speed > 0.0) & ~stop
    assert stop.any() and working[-1] and (~working).sum() >= 2
    for i, obs in enumerate(out[1:]):
        if working[i]:
            expected = np.minimum(channel_levels(z[i][:, c:]), 10.0)
            np.testing.assert_allclose(obs["level_ratio"], expected, rtol=1e-5, atol=1e-6)
        else:
            assert all(not obs[k].any() for k in SUMMARY_KEYS)
    assert all(not out[0][k].any() for k in SUMMARY_KEYS)
    # the first period after the stop is its own reference again, as the first of the episode
    after = int(np.flatnonzero(~working)[-1]) + 2
    q = [inputs.channel_names.index(f"J{j}_q") for j in range(1, 5)]
    for obs in (out[1], out[after]):
        assert np.all(np.abs(obs["level_ratio"][q] - 1.0) < 0.05), obs["level_ratio"]
        np.testing.assert_allclose(obs["level_ratio_ema"], obs["level_ratio"], rtol=1e-6)
    assert out[after]["operating"][0] == pytest.approx(2 / 600)  # the standstill period counts
    # the summaries of a working period: levels on [0, 1] by channel, a mean within its RMS
    assert 0.2 < out[2]["level"][q].min() and out[2]["level"].max() < 1.0
    assert np.abs(out[2]["mean"]).max() <= 1.0 and np.abs(out[2]["mean"]).max() > 0.1


def test_a_reset_forgets_the_episode():
    """Two episodes of one seed read alike though another episode ran between them: the
    references, the average and the operating count restart with every reset."""
    env = observation_wrappers(_env(), None, SUMMARIES)[-1]

    def episode(seed: int) -> list[dict[str, np.ndarray]]:
        obs, _ = env.reset(seed=seed)
        seen = [obs]
        for action in ACTIONS[:6]:
            seen.append(env.step(action)[0])
        return seen

    first, _, again = episode(7), episode(8), episode(7)
    for a, b in zip(first, again, strict=True):
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
    assert first[3]["level_ratio_ema"].any()
    env.close()


def test_a_health_config_trains_without_its_estimator_and_reloads(tmp_path):
    """A real PPO run (256 steps, warm start from the lead-aware oracle on 2 short episodes) of
    a health config without an estimator file: it reads the current summaries, the agent file
    holds no estimator, and ``load_policy`` rebuilds the same observation in a fresh
    environment; runs collected with the health estimator cannot serve it."""
    teacher = PretrainConfig(teacher="oracle", threshold=0.05, episodes=2, epochs=2)
    cfg = tiny_config(env=ENV_KWARGS, pretrain=teacher, estimator="health")
    outcome = train_agent(cfg, tmp_path / "run", progress=False, tensorboard=False)
    stored = json.loads((tmp_path / "run" / "config.json").read_text())
    assert stored["config"]["features"]["inputs"] == "current_summaries"
    assert stored["estimator_files"] == {} and outcome.pretrained.is_file()
    with zipfile.ZipFile(outcome.final) as zf:
        assert not set(ESTIMATOR_MEMBERS.values()) & set(zf.namelist())
    check_agent_file(outcome.final)
    env = _env(steps=10)
    policy = load_policy(outcome.final, env)
    assert isinstance(policy.pipeline.wrappers[-1], CurrentSummaryInputs)
    assert policy.pipeline.observation_space == policy.model.observation_space
    assert set(policy.pipeline.observation_space.spaces) == set(SUMMARY_KEYS) | STATUS
    stats = evaluate(env, policy, [2_600_000])
    assert stats[0].steps == 10 and np.isfinite(stats[0].episode_return)
    env.close()
    health = save_health_estimator(tmp_path / "h.safetensors", _estimator())
    shared = teacher_runs(cfg, {"health": health})
    with pytest.raises(ValueError, match="current summaries"):
        shared.for_agent(cfg, {})
    own = teacher_runs(cfg)
    config, data = own.for_agent(cfg, {})
    assert config.features.inputs == "current_summaries" and "level_ratio" in data["obs"]
    assert current_summaries(cfg).to_dict() == own.source.to_dict()


@pytest.mark.parametrize(
    "kwargs, name",
    [
        ({"filter_n": 2}, "filter_n"),
        ({"filter_n": 7}, "filter_n"),  # does not divide a period's 240 samples
        ({"reference_steps": 0}, "reference_steps"),
        ({"ema_steps": 0.5}, "ema_steps"),
        ({"ema_steps": True}, "ema_steps"),
        ({"horizon_steps": 0}, "horizon_steps"),
    ],
)
def test_bad_settings_are_refused_by_name(kwargs, name):
    env = _env()
    with pytest.raises(ValueError, match=name):
        CurrentSummaryInputs(env, **kwargs)
    env.close()


def test_the_summaries_are_a_policys_without_an_estimator(tmp_path):
    with pytest.raises(ValueError, match="inputs must be one of"):
        FeatureConfig(inputs="raw")
    health = save_health_estimator(tmp_path / "h.safetensors", _estimator())
    env = _env()
    with pytest.raises(ValueError, match="current_summaries"):
        observation_wrappers(env, {"health": health}, SUMMARIES)
    env.close()


def test_the_health_pipelines_ablation_trains_on_the_current_summaries(tmp_path):
    """``run_pipeline`` on a health config with the ablation: ``ppo_currents`` warm-starts from
    the teacher in its own observation (the current summaries), holds no estimator and is
    evaluated beside the agent on the health estimator."""
    import dataclasses

    from test_health_pipeline import TINY

    from agents.config import CONFIG_DIR
    from agents.pipeline import run_pipeline

    text = (CONFIG_DIR / "ppo_health.toml").read_text()
    for old, new in (
        ("max_episode_steps = 600", "max_episode_steps = 30"),
        ("n_envs = 2 ", "n_envs = 1 "),
        ("net_arch = [64, 64]", "net_arch = [8]"),
    ):
        assert old in text
        text = text.replace(old, new)
    config = tmp_path / "health.toml"
    config.write_text(text)
    preset = dataclasses.replace(TINY, ablation=True)
    summary = run_pipeline(
        preset, tmp_path / "run", config=str(config), workers=1, progress=False, record=False
    )
    paths = summary["paths"]
    assert {"ppo_estimator", "ppo_currents"} <= set(summary["mean_returns"])
    ablation = paths["agent_ppo_currents"]
    with zipfile.ZipFile(ablation) as zf:
        assert not set(ESTIMATOR_MEMBERS.values()) & set(zf.namelist())
        meta = json.loads(zf.read("scara_pdm_agent.json"))
    assert meta["features"]["inputs"] == "current_summaries"
    report = json.loads(
        (tmp_path / "run" / "agents" / "ppo_currents" / "pretrain.json").read_text()
    )
    assert report["samples"] > 0
    env = gym.make("ScaraCurrent-v0", **meta["env_kwargs"])
    policy = load_policy(ablation, env)
    assert isinstance(policy.pipeline.wrappers[-1], CurrentSummaryInputs)
    env.close()
