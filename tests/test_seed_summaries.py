"""Summaries over seeds: studies/warm_start_spread.py (warm starts recloned from other
seeds) and benchmarks/maintenance_agent_seeds.py (runs of several seeds pooled)."""

from __future__ import annotations

import dataclasses
import json
import zipfile

import numpy as np
import pytest
from agent_helpers import SHORT, tiny_config
from script_loader import load_script

from agents.agent_io import read_agent_meta
from agents.pretrain import PretrainConfig
from agents.training import train_agent


def test_the_warm_start_spread_reclones_a_run(tmp_path, capsys, classifier_file):
    """studies/warm_start_spread.py on a run folder: its clone 0 is the run's own warm
    start, which plays the held-out episodes as the run's file does; clone 1, from the next
    seed, is another draw; each row's gap_closed is against the run's baselines and oracle on
    the same episodes."""
    from agents.policy_specs import PolicySpec, run_specs

    spread_script = load_script("studies/warm_start_spread.py")

    pre = PretrainConfig(teacher="oracle", threshold=0.5, overshoot=(0.0, 0.3), episodes=2)
    cfg = tiny_config(total_timesteps=128, pretrain=pre)
    cfg = cfg.replace(features=dataclasses.replace(cfg.features, readout_quantiles=(0.5,)))
    run = tmp_path / "run"
    outcome = train_agent(
        cfg,
        run / "agents" / "ppo_estimator",
        estimator_files={"classifier": classifier_file},
        progress=False,
        tensorboard=False,
    )
    seeds = [5_000_000, 5_000_001]
    env = {"randomize": True, **cfg.env}
    [own] = run_specs(
        [PolicySpec("own", "agent", path=str(outcome.pretrained))],
        seeds,
        env,
        SHORT,
        workers=1,
        progress=False,
    )

    def played(returns):
        detail = [
            {**own[0].as_dict(), "seed": s, "episode_return": r}
            for s, r in zip(seeds, returns, strict=True)
        ]
        return {"mean_return": float(np.mean(returns)), "episodes_detail": detail}

    evaluation = {
        "format": "scara-pdm-evaluation",
        "settings": {"env": cfg.env, "max_episode_steps": SHORT},
        "seeds": {"held_out": seeds},
        "policies": {"fixed_interval": played([-10.0, -10.0]), "oracle": played([40.0, 40.0])},
    }
    (run / "evaluation").mkdir()
    (run / "evaluation" / "evaluation.json").write_text(json.dumps(evaluation))
    out = tmp_path / "spread"
    argv = [str(run), "--clones", "2", "--workers", "1", "--no-progress", "--out", str(out)]
    assert spread_script.main(argv) == 0
    text = capsys.readouterr().out
    assert "warning" not in text and "clone 0 is the run's warm start, bit for bit" in text
    result = json.loads((out / "spread.json").read_text())
    rows = {row["clone"]: row for row in result["clones"]}
    mean = float(np.mean([s.episode_return for s in own]))
    assert rows["clone_0"]["mean_return"] == pytest.approx(mean)
    assert rows["clone_0"]["gap_closed"] == pytest.approx((mean + 10.0) / 50.0)
    assert rows["clone_0"]["best_baseline"] == "fixed_interval"
    assert [e["seed"] for e in rows["clone_1"]["episodes_detail"]] == seeds
    with zipfile.ZipFile(out / "clone_0.zip") as a, zipfile.ZipFile(out / "clone_1.zip") as b:
        weights = [z.read("policy.pth") for z in (a, b)]
    with zipfile.ZipFile(outcome.pretrained) as original:
        assert weights[0] == original.read("policy.pth")  # bit for bit
    assert weights[1] != weights[0]
    assert text.strip().splitlines()[-1].startswith("gap_closed over 2 clones: ")
    with pytest.raises(SystemExit, match="--episodes must be at most the run's 2"):
        spread_script.main([str(run), "--episodes", "3"])
    more = tmp_path / "more"
    argv = [str(run), "--clones", "1", "--teacher-episodes", "3", "--workers", "1"]
    assert spread_script.main([*argv, "--no-progress", "--out", str(more)]) == 0
    assert "bit for bit" not in capsys.readouterr().out  # not the run's teacher runs
    assert read_agent_meta(more / "clone_0.zip")["config"]["pretrain"]["episodes"] == 3


def test_the_seed_summary_pools_the_runs(tmp_path, capsys):
    """benchmarks/maintenance_agent_seeds.py on two runs' evaluation files."""
    seeds_script = load_script("benchmarks/maintenance_agent_seeds.py")

    def policy(returns):
        detail = [{"seed": 7 + k, "episode_return": r} for k, r in enumerate(returns)]
        return {"mean_return": float(np.mean(returns)), "episodes_detail": detail}

    def run(name, gap, estimator, currents):
        policies = {"ppo_estimator": policy(estimator), "ppo_currents": policy(currents)}
        (tmp_path / name / "evaluation").mkdir(parents=True)
        body = {"format": "scara-pdm-evaluation", "policies": policies, "gap_closed": gap}
        (tmp_path / name / "evaluation" / "evaluation.json").write_text(json.dumps(body))
        return str(tmp_path / name)

    runs = [run("a", 0.9, [10.0, 12.0], [9.0, 11.0]), run("b", 0.7, [8.0, 8.0], [5.0, 8.0])]
    assert seeds_script.main(runs) == 0
    out = capsys.readouterr().out
    assert "gap_closed >= 0.8: 1 of 2" in out
    assert "over runs: +1.2 [-1.9, +4.4]" in out  # differences +1 and +1.5
    # both runs played seeds 7 and 8: each counts once, with its mean difference (+2, +0.5)
    assert "pooled over 2 held-out episodes (4 plays," in out
    assert out.count("+1.2 [-8.3, +10.8]") == 1
    assert out.strip().splitlines()[-1] == "mean gap_closed: 0.800 ± 0.141"
    with pytest.raises(FileNotFoundError, match="runs: .* holds no evaluation"):
        seeds_script.main([str(tmp_path / "missing")])
