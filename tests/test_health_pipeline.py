"""The pipeline on a health config: the health data set, the tuned health estimator, the agent
on its estimates and the evaluation with the health-threshold baseline, end to end."""

from __future__ import annotations

import json
import zipfile

import pytest

from agents.agent_io import ESTIMATOR_MEMBERS
from agents.config import CONFIG_DIR, load_config
from agents.pipeline import PipelinePreset, run_pipeline

TINY = PipelinePreset(
    name="tiny",
    dataset_episodes=4,
    dataset_max_steps=40,
    bo_trials=1,
    bo_max_windows=1_000,
    bo_space={},
    timesteps=256,
    ablation=False,
    eval_episodes=2,
    tuning_episodes=1,
    grids={
        "fixed_interval": (20,),
        "rms_threshold": (4.0,),
        "health_threshold": (0.8,),
        "oracle": (0.9,),
    },
    search_rounds=0,
    ppo={"n_steps": 128, "batch_size": 64, "n_epochs": 1},
    pretrain_episodes=2,
    eval_freq=0,
    record_steps=20,
    health_space={"epochs": (2, 2), "inner_hidden": (8, 8), "outer_hidden": (8, 8)},
)


@pytest.fixture
def health_config(tmp_path):
    text = (CONFIG_DIR / "ppo_health.toml").read_text()
    text = text.replace("max_episode_steps = 600", "max_episode_steps = 30")
    text = text.replace("n_envs = 2 ", "n_envs = 1 ").replace(
        "net_arch = [64, 64]", "net_arch = [8]"
    )
    path = tmp_path / "health.toml"
    path.write_text(text)
    assert load_config(path).estimator == "health"
    return path


def test_a_health_config_runs_the_pipeline_on_the_health_estimator(tmp_path, health_config):
    out = tmp_path / "run"
    summary = run_pipeline(
        TINY, out, config=str(health_config), workers=1, progress=False, record=False
    )
    paths = summary["paths"]
    assert paths["dataset"].endswith("health.npz") and "classifier" not in paths
    assert paths["health"].endswith(".safetensors")
    evaluation = json.loads((out / "evaluation" / "evaluation.json").read_text())
    policies = evaluation["policies"]
    assert {"ppo_estimator", "health_threshold", "oracle"} <= set(policies)
    assert "estimator_threshold" not in policies  # no classifier was built
    # the agent reads the health estimator, and only it
    with zipfile.ZipFile(paths["agent_ppo_estimator"]) as zf:
        members = set(zf.namelist())
    assert ESTIMATOR_MEMBERS["health"] in members
    assert ESTIMATOR_MEMBERS["classifier"] not in members
