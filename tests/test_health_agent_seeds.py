"""``benchmarks/health_agent_seeds.py``: trains the seeds it lacks, evaluates each run's final
agent and warm start on one held-out block, and prints the per-seed comparison and the goal
lines (a tiny real run)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import health_agent_seeds  # noqa: E402

CONFIG = Path(__file__).resolve().parents[1] / "agents" / "configs" / "ppo_health.toml"
TINY = {
    "total_timesteps = 153600": "total_timesteps = 64",
    "n_envs = 2 ": "n_envs = 1 ",
    "max_episode_steps = 600": "max_episode_steps = 16",
    "eval_freq = 25000": "eval_freq = 0",
    "checkpoint_freq = 50000": "checkpoint_freq = 0",
    "episodes = 30": "episodes = 2",
    "n_steps = 512": "n_steps = 32",
    "batch_size = 256": "batch_size = 32",
}


def _tiny_config(path: Path) -> Path:
    text = CONFIG.read_text()
    for old, new in TINY.items():
        assert old in text, old
        text = text.replace(old, new)
    path.write_text(text)
    return path


def test_two_seeds_are_trained_evaluated_and_compared(tmp_path, capsys, dq_health_file):
    health = dq_health_file
    config = _tiny_config(tmp_path / "tiny.toml")
    prefix = str(tmp_path / "run_s")
    args = ["--health", str(health), "--seeds", "0", "1", "--config", str(config)]
    args += ["--out-prefix", prefix, "--held-out-block", "8000000", "--episodes", "2"]
    args += ["--tuning-episodes", "1", "--workers", "1"]
    assert health_agent_seeds.main(args) == 0
    out = capsys.readouterr().out
    for seed in (0, 1):
        assert (Path(f"{prefix}{seed}") / "pretrained.zip").is_file()
        assert f"| {seed} |" in out
    lines = out.strip().splitlines()
    assert lines[-2].startswith("final_beats_warm_start_seeds: ") and lines[-2].endswith(" of 2")
    assert lines[-1].startswith("health_gap_closed: ")
    assert (Path(f"{prefix}eval_8000000") / "evaluation.json").is_file()
    with pytest.raises(SystemExit):
        health_agent_seeds.main(["--health", str(health), "--seeds", "0", "--held-out-block", "1"])
