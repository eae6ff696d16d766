"""Agent configs and training: config files and their validation, real (small) PPO and DQN
runs, the files a run writes, and the validation that picks the best checkpoint."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
from agent_helpers import SHORT, stump_readout, tiny_config

from agents.agent_io import load_policy, read_agent_meta
from agents.config import AgentConfig, load_config
from agents.environments import make_env as make_config_env
from agents.environments import validation_workers
from agents.evaluation import evaluate
from agents.feature_config import FeatureConfig
from agents.observation_stack import observation_wrappers
from agents.training import train_agent
from agents.training_callbacks import beats


def test_configs_load_and_validate(tmp_path):
    ppo = load_config("ppo")
    assert ppo.algorithm == "ppo" and ppo.hyperparams["gamma"] == 0.995
    drag = load_config("ppo_drag")
    assert drag.env["sensor_mode"] == "dq" and drag.env["command_observation"] is True
    assert drag.features.drag and not ppo.features.drag
    assert drag.hyperparams == ppo.hyperparams
    ripple = load_config("engineered_features")
    assert ripple.env == drag.env and ripple.features.drag and ripple.features.ripple
    assert not drag.features.ripple and ripple.hyperparams == ppo.hyperparams
    assert ppo.selection_margin == 0.0 and ripple.selection_margin == 2.0
    assert not ppo.estimator_jitter and ripple.estimator_jitter
    assert ppo.pretrain.lead_periods == 0.0 and ripple.pretrain.lead_periods == 8.0
    assert not ppo.pretrain.obstruction_lead and ripple.pretrain.obstruction_lead
    assert not load_config("engineered_features", estimator_jitter=False).estimator_jitter
    assert ppo.estimator_obstructed_fraction == 0.0
    assert ripple.estimator_obstructed_fraction == 1.0
    dqn = load_config("dqn")
    assert dqn.algorithm == "dqn" and "exploration_fraction" in dqn.hyperparams
    assert load_config("ppo", algorithm="dqn").hyperparams == dqn.hyperparams
    assert AgentConfig.from_dict(ppo.to_dict()) == ppo
    with pytest.raises(ValueError, match="n_envs must be an integer >= 1"):
        load_config("ppo", n_envs=0)
    with pytest.raises(ValueError, match="reward_scale"):
        load_config("ppo", reward_scale=-1.0)
    with pytest.raises(ValueError, match="seed must be an integer in 0..999"):
        load_config("ppo", seed=1000)
    with pytest.raises(ValueError, match=r"selection_margin must be a number in \[0, 10\]"):
        load_config("ppo", selection_margin=-1.0)
    with pytest.raises(ValueError, match="estimator_jitter must be true or false"):
        load_config("ppo", estimator_jitter="yes")
    with pytest.raises(
        ValueError, match=r"estimator_obstructed_fraction must be a number in \[0, 1\]"
    ):
        load_config("ppo", estimator_obstructed_fraction=2)
    bad = tmp_path / "bad.toml"
    bad.write_text('algorithm = "ppo"\n[ppo]\nnot_an_argument = 3\n')
    with pytest.raises(ValueError, match=r"unknown or reserved settings \['not_an_argument'\]"):
        load_config(bad)
    bad.write_text('algorithm = "ppo"\n[ppo]\nseed = 3\n')
    with pytest.raises(ValueError, match="reserved"):
        load_config(bad)
    bad.write_text('algorithm = "a2c"\n')
    with pytest.raises(ValueError, match="algorithm must be one of"):
        load_config(bad)
    bad.write_text("total_timesteps = [\n")
    with pytest.raises(ValueError, match="not valid TOML"):
        load_config(bad)
    with pytest.raises(FileNotFoundError, match="no config 'nope'"):
        load_config("nope")
    with pytest.raises(ValueError, match="unknown feature settings"):
        FeatureConfig.from_dict({"ema": 3})
    with pytest.raises(ValueError, match="ema_steps"):
        FeatureConfig(ema_steps=0.5)
    with pytest.raises(ValueError, match="fast_ema_steps"):
        FeatureConfig(fast_ema_steps=True)
    with pytest.raises(ValueError, match=r"peak_quantile must be a number in \[0.5, 1\]"):
        FeatureConfig(peak_quantile=0.2)
    with pytest.raises(ValueError, match="peak_sensitivity must be 4 finite numbers >= 0"):
        FeatureConfig(peak_sensitivity=(0.1, 0.2, -0.1, 1.0))
    with pytest.raises(ValueError, match="peak_sensitivity must be 4 finite numbers"):
        FeatureConfig(peak_sensitivity=(0.1, 0.2))
    with pytest.raises(ValueError, match="rise_quantiles must be distinct increasing numbers"):
        FeatureConfig(rise_quantiles=(0.5, 0.25))
    with pytest.raises(ValueError, match=r"rise_quantiles .* in \[0, 1\]"):
        FeatureConfig(rise_quantiles=(0.5, 1.5))
    with pytest.raises(ValueError, match="reference_skip must be an integer >= 0"):
        FeatureConfig(reference_skip=-1)
    with pytest.raises(ValueError, match="readout_quantiles must be distinct increasing"):
        FeatureConfig(readout_quantiles=(0.5, 0.5))
    with pytest.raises(ValueError, match="a readout needs readout_quantiles"):
        FeatureConfig(readout=stump_readout())
    with pytest.raises(ValueError, match=r"reads 6 columns per joint, but readout_quantiles=\[\]"):
        FeatureConfig(readout_quantiles=(), readout=stump_readout())
    with pytest.raises(ValueError, match="must be a dict with 'n_columns' and 'joints'"):
        FeatureConfig(readout_quantiles=(0.5,), readout=[[0.1] * 6] * 4)
    broken = stump_readout().to_dict()
    broken["joints"][1]["left"][0] = 7
    with pytest.raises(ValueError, match="link outside their 3 nodes"):
        FeatureConfig(readout_quantiles=(0.5,), readout=broken)
    fitted = FeatureConfig(
        peak_sensitivity=[0.2, 0.1, 0.0, 1.5],
        rise_quantiles=[0.1, 0.5],
        readout_quantiles=[0.5],
        readout=stump_readout().to_dict(),
    )
    assert fitted.rise_quantiles == (0.1, 0.5) and fitted.readout_columns == 6
    again = FeatureConfig.from_dict(json.loads(json.dumps(fitted.to_dict(), allow_nan=False)))
    assert again.to_dict() == fitted.to_dict()
    assert FeatureConfig.from_dict(FeatureConfig().to_dict()) == FeatureConfig()


def _sampled_return(model, seeds, env_kwargs, sample_seed=0) -> float:
    """Mean return of the model's stochastic policy on the given episodes."""
    import torch

    env = observation_wrappers(gym.make("ScaraCurrent-v0", max_episode_steps=SHORT, **env_kwargs))[
        -1
    ]
    torch.manual_seed(sample_seed)
    total = 0.0
    for s in seeds:
        obs, _ = env.reset(seed=s)
        done = False
        while not done:
            action, _ = model.predict(obs, deterministic=False)
            obs, r, term, trunc, _ = env.step(int(action))
            total += r
            done = term or trunc
    env.close()
    return total / len(seeds)


def test_ppo_training_improves_the_return(tmp_path):
    """A real PPO run (currents only, 1,024 steps of 30-period episodes, 2 s maintenance
    stops): it learns that flagging maintenance on a healthy robot costs, so its return beats
    the untrained policy's on the same episodes."""
    from stable_baselines3 import PPO

    from scara_gym.envs.maintenance import MaintenanceConfig

    env_kwargs = {"maintenance": MaintenanceConfig(downtime_s=2.0, lead_time_s=0.0)}
    cfg = tiny_config(total_timesteps=1024, reward_scale=0.05, env=env_kwargs)
    hp = {"learning_rate": 3e-3, "n_steps": 256, "n_epochs": 5, "ent_coef": 0.0, "clip_range": 0.2}
    cfg = cfg.replace(hyperparams={**cfg.hyperparams, **hp})
    env = observation_wrappers(gym.make("ScaraCurrent-v0", max_episode_steps=SHORT, **env_kwargs))[
        -1
    ]
    untrained = PPO("MultiInputPolicy", env, seed=0, policy_kwargs={"net_arch": [16]})
    seeds = [2_500_000 + k for k in range(4)]
    before = _sampled_return(untrained, seeds, env_kwargs)
    outcome = train_agent(cfg, tmp_path, progress=False, tensorboard=False)
    trained_env = gym.make("ScaraCurrent-v0", max_episode_steps=SHORT, **env_kwargs)
    after = _sampled_return(load_policy(outcome.final, trained_env).model, seeds, env_kwargs)
    assert after > before + 20.0, (before, after)


def test_training_writes_its_files(trained):
    out = trained.out_dir
    assert trained.final == out / "agent.zip" and trained.final.is_file()
    assert trained.best is not None and trained.agent == trained.best
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == [
        "agent_128.zip",
        "agent_256.zip",
    ]
    assert [h["timesteps"] for h in trained.validation] == [128, 256]
    history = json.loads((out / "validation.json").read_text())["history"]
    assert history == trained.validation
    assert [len(h["returns"]) for h in history] == [1, 1] and history[0]["best"]
    assert not [p for p in out.rglob(".*") if p.is_file()]  # no temporary files left
    meta = read_agent_meta(trained.final)
    assert meta["algorithm"] == "ppo" and meta["estimators"] == {
        "classifier": "estimator_classifier.safetensors"
    }
    assert meta["timesteps"] == 256


def test_subprocess_validation_plays_what_the_saved_agent_plays(tmp_path):
    """With environments in subprocesses the validation episodes play in worker processes,
    from the saved agent: their returns are the file's in-process ones, and only complete
    agent files are left behind."""
    cfg = tiny_config(
        n_envs=2, vec_env="subproc", eval_freq=256, eval_episodes=2, total_timesteps=256
    )
    assert validation_workers(cfg) == 2 and validation_workers(tiny_config()) == 1
    outcome = train_agent(cfg, tmp_path, progress=False, tensorboard=False)
    history = outcome.validation
    assert [h["timesteps"] for h in history] == [256] and history[0]["best"]
    assert sorted(p.name for p in tmp_path.glob("*.zip")) == ["agent.zip", "best.zip"]
    env = make_config_env(cfg.env, cfg.max_episode_steps)
    seeds = json.loads((tmp_path / "validation.json").read_text())["seeds"]
    stats = evaluate(env, load_policy(outcome.best, env), seeds)
    assert [s.episode_return for s in stats] == history[0]["returns"]


def test_a_checkpoint_replaces_the_best_only_by_a_clear_margin():
    incumbent = np.array([280.0, 270.0, 290.0, 260.0, 285.0, 275.0])
    noisy = incumbent + np.array([20.0, -15.0, 10.0, -5.0, 12.0, 2.0])  # +4 on average
    steady = incumbent + np.array([4.0, 5.0, 3.0, 4.0, 5.0, 3.0])
    assert beats(noisy, incumbent, 0.0) and not beats(noisy, incumbent, 2.0)
    assert beats(steady, incumbent, 2.0)
    assert not beats(incumbent, incumbent, 0.0)  # a tie keeps the incumbent
    assert not beats(incumbent - 1.0, incumbent, 0.0)
    assert beats(incumbent[:1] + 1.0, incumbent[:1], 2.0)  # one episode: any gain


def test_dqn_trains_and_loads(tmp_path, make_env):
    cfg = load_config(
        "dqn",
        total_timesteps=200,
        n_envs=1,
        vec_env="dummy",
        eval_freq=0,
        checkpoint_freq=0,
        max_episode_steps=SHORT,
        net_arch=(16,),
    )
    hp = {"learning_starts": 50, "buffer_size": 1000, "batch_size": 32}
    cfg = cfg.replace(hyperparams={**cfg.hyperparams, **hp})
    outcome = train_agent(cfg, tmp_path, progress=False, tensorboard=False)
    env = make_env(max_episode_steps=SHORT, **cfg.env)  # the config's, without a lead time
    policy = load_policy(outcome.final, env)
    obs, info = env.reset(seed=0)
    policy.reset()
    assert policy.act(obs, info) in (0, 1, 2)
