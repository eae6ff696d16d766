"""Small agent configs and wear read-outs that several agent test files build (plain
helpers; their shared fixtures are in conftest.py)."""

from __future__ import annotations

from pathlib import Path

from agents.config import AgentConfig, load_config
from agents.pretrain import PretrainConfig
from agents.wear_readout import WearReadout

REPO_ROOT = Path(__file__).resolve().parents[1]
SHORT = 30  # periods per episode in these tests


def stump_readout(
    column: int = 4, threshold: float = 0.2, low: float = 0.0, high: float = 1.0
) -> WearReadout:
    """A read-out of six columns that reads ``high`` on every joint whose ``column`` exceeds
    ``threshold``, else ``low``: one tree of one split."""
    tree = {
        "baseline": low,
        "roots": [0],
        "feature": [column, 0, 0],
        "threshold": [threshold, None, None],
        "left": [1, 1, 2],
        "right": [2, 1, 2],
        "value": [0.0, 0.0, high - low],
        "depth": 1,
    }
    return WearReadout.from_dict({"n_columns": 6, "joints": [tree] * 4}, 4)


def tiny_config(**changes) -> AgentConfig:
    """A PPO config that trains in seconds: one env, short episodes, small batches."""
    base = load_config(
        "ppo",
        total_timesteps=256,
        n_envs=1,
        vec_env="dummy",
        max_episode_steps=SHORT,
        eval_freq=0,
        checkpoint_freq=0,
        net_arch=(16,),
    )
    hp = {**base.hyperparams, "n_steps": 128, "batch_size": 64, "n_epochs": 2}
    defaults = {"pretrain": PretrainConfig(), "env": {"randomize": True}}  # the env's lead time
    return base.replace(hyperparams=hp, **{**defaults, **changes})
