"""``benchmarks/health_agent_seeds.py``: trains the seeds it lacks, evaluates each run's final
agent and warm start on one held-out block, and prints the per-seed comparison and the goal
lines (a tiny real run)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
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


def test_the_ablation_trains_without_the_estimator_and_is_compared_on_the_same_robots(
    tmp_path, capsys, dq_health_file
):
    from agents.agent_io import read_agent_meta
    from agents.evaluation_stats import paired_difference

    config = _tiny_config(tmp_path / "tiny.toml")
    prefix, ablation = str(tmp_path / "run_s"), str(tmp_path / "plain_s")
    args = ["--health", str(dq_health_file), "--seeds", "0", "1", "--config", str(config)]
    args += ["--out-prefix", prefix, "--held-out-block", "8000000", "--episodes", "2"]
    args += ["--tuning-episodes", "1", "--workers", "1", "--no-warm-starts"]
    args += ["--ablation", "--ablation-prefix", ablation]
    assert health_agent_seeds.main(args) == 0
    out = capsys.readouterr().out
    for seed in (0, 1):
        meta = read_agent_meta(Path(f"{ablation}{seed}") / "agent.zip")
        assert meta["features"]["inputs"] == "current_summaries"
        assert meta["estimators"] == {}
        assert meta["config"]["seed"] == seed
        assert read_agent_meta(Path(f"{prefix}{seed}") / "agent.zip")["estimators"]
    result = json.loads((Path(f"{prefix}eval_8000000") / "evaluation.json").read_text())
    policies = result["policies"]
    assert {"final_s0", "final_s1", "ablation_s0", "ablation_s1"} <= set(policies)
    assert not any(name.startswith("warm_s") for name in policies)
    seeds = [[r["seed"] for r in policies[name]["episodes_detail"]] for name in policies]
    assert all(s == seeds[0] for s in seeds)  # every policy on the same held-out robots
    deltas = [paired_difference(result, f"final_s{s}", f"ablation_s{s}") for s in (0, 1)]
    for seed, delta in zip((0, 1), deltas, strict=True):
        assert f"| {seed} | " in out and f"{delta['difference']:+.1f} [" in out
    lines = out.strip().splitlines()
    assert not any(line.startswith("final_beats_warm_start_seeds") for line in lines)
    assert lines[-2].startswith("health_gap_closed: ")
    name, value = lines[-1].split(": ")
    assert name == "health_minus_ablation_return"
    mean = np.mean([d["difference"] for d in deltas])
    assert float(value) == pytest.approx(mean, abs=0.051)

    stamp = (Path(f"{ablation}0") / "agent.zip").stat().st_mtime_ns
    saved = Path(f"{ablation}1") / "config.json"
    text = saved.read_text()
    saved.write_text(text.replace('"total_timesteps": 64', '"total_timesteps": 128'))
    with pytest.raises(ValueError, match="seed 1: .* 64 timesteps .* 128"):
        health_agent_seeds.main(args)  # finished runs are kept, but not of another budget
    assert (Path(f"{ablation}0") / "agent.zip").stat().st_mtime_ns == stamp


def test_earlier_runs_are_compared_on_the_same_robots(tmp_path, capsys, dq_health_file):
    """``--compare-prefix`` evaluates finished runs of the same seeds beside the agents (an
    earlier config's, here the same tiny config) and prints the paired comparison last; a
    missing run is refused before any evaluation."""
    from agents.evaluation_stats import paired_difference

    config = _tiny_config(tmp_path / "tiny.toml")
    base = ["--health", str(dq_health_file), "--seeds", "0", "1", "--config", str(config)]
    base += ["--held-out-block", "8000000", "--episodes", "2", "--tuning-episodes", "1"]
    base += ["--workers", "1", "--no-warm-starts"]
    earlier, prefix = str(tmp_path / "old_s"), str(tmp_path / "new_s")
    assert health_agent_seeds.main([*base, "--out-prefix", earlier]) == 0
    capsys.readouterr()
    args = [*base, "--out-prefix", prefix, "--compare-prefix", earlier]
    assert health_agent_seeds.main(args) == 0
    out = capsys.readouterr().out
    result = json.loads((Path(f"{prefix}eval_8000000") / "evaluation.json").read_text())
    assert {"final_s0", "final_s1", "compared_s0", "compared_s1"} <= set(result["policies"])
    delta = paired_difference(result, "final_s1", "compared_s1")
    assert "| 1 | " in out and f"{delta['difference']:+.1f} [" in out
    name, value = out.strip().splitlines()[-1].split(": ")
    assert name == "health_minus_compared_return" and np.isfinite(float(value))
    with pytest.raises(FileNotFoundError, match="--compare-prefix .* seed 0"):
        health_agent_seeds.main([*args[:-1], str(tmp_path / "missing_s")])
