"""The evaluation: evaluation.json, the baselines' parameter search, episode statistics and
their summary, paired differences, the report's table, and bad settings."""

from __future__ import annotations

import dataclasses
import json

import gymnasium as gym
import numpy as np
import pytest
from agent_helpers import SHORT

from agents import seeds as seed_blocks
from agents.evaluate import EvaluationSettings, evaluate_all
from agents.evaluation import evaluate
from agents.evaluation_report import markdown_table
from agents.evaluation_stats import paired_difference, summarise
from agents.policy_specs import PolicySpec, run_specs


def test_evaluation_json_structure(trained, classifier_file, tmp_path):
    grids = {
        "fixed_interval": (10, 20),
        "rms_threshold": (3.0,),
        "estimator_threshold": (0.5,),
        "oracle": (0.9,),
    }
    settings = EvaluationSettings(
        episodes=2,
        tuning_episodes=1,
        workers=1,
        max_episode_steps=SHORT,
        grids=grids,
        search_rounds=1,
        held_out_block=9_000_000,  # a block of the caller's choosing
    )
    result = evaluate_all(
        tmp_path,
        classifier=classifier_file,
        agents={"ppo_estimator": trained.final},
        settings=settings,
        progress=False,
    )
    saved = json.loads((tmp_path / "evaluation.json").read_text())
    assert saved["format"] == "scara-pdm-evaluation"
    assert saved["policies"].keys() == result["policies"].keys()
    assert list(saved["policies"]) == [
        "run_to_failure",
        "always_slow",
        "fixed_interval",
        "rms_threshold",
        "estimator_threshold",
        "oracle",
        "ppo_estimator",
    ]
    held, tuning = saved["seeds"]["held_out"], saved["seeds"]["tuning"]
    assert held == [9_000_000, 9_000_001] and not set(held) & set(tuning)
    assert saved["seeds"]["blocks"]["held_out"] == 9_000_000
    for name, entry in saved["policies"].items():
        for key in (
            "mean_return",
            "ci95",
            "failures",
            "false_alarms",
            "maintenances",
            "throughput_cycles",
            "downtime_s",
            "episodes_detail",
        ):
            assert key in entry, (name, key)
        lo, hi = entry["ci95"]
        assert lo <= entry["mean_return"] <= hi
        assert [e["seed"] for e in entry["episodes_detail"]] == held
    rows = saved["tuning"]["search"]["fixed_interval"]
    assert [r["value"] for r in rows] in ([5, 10, 20], [10, 20, 40])  # one step past an end
    assert (
        saved["tuning"]["chosen"]["fixed_interval"]
        == max(rows, key=lambda r: r["mean_return"])["value"]
    )
    assert [r["value"] for r in saved["tuning"]["search"]["oracle"]] == [0.9]  # no step known
    assert saved["best_baseline"] in (
        "run_to_failure",
        "always_slow",
        "fixed_interval",
        "rms_threshold",
        "estimator_threshold",
    )
    assert "gap_closed" in saved
    assert (tmp_path / "evaluation.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_search_parameters_searches_only_the_given_specs_with_default_grids_where_unset():
    """The evaluation's search as a function (the maintenance-problem benchmark uses it): a
    grid given for one kind, the default for another, rows sorted, the best chosen."""
    from agents.baseline_search import search_parameters
    from agents.policy_specs import DEFAULT_GRIDS

    specs = [PolicySpec("interval", "fixed_interval", 1), PolicySpec("oracle", "oracle", 0.9)]
    search, chosen = search_parameters(
        specs,
        [3],
        {"randomize": True},
        SHORT,
        grids={"fixed_interval": (10, 20)},
        search_rounds=0,
        workers=1,
        progress=False,
    )
    assert set(search) == {"interval", "oracle"}
    assert [r["value"] for r in search["interval"]] == [10, 20]
    assert [r["value"] for r in search["oracle"]] == sorted(DEFAULT_GRIDS["oracle"])
    for name, rows in search.items():
        assert chosen[name] == max(rows, key=lambda r: r["mean_return"])["value"]


def test_the_search_steps_past_a_grid_end_within_the_parameters_range():
    """Past an end, as far again as from its neighbour: on a log scale for the interval, of the
    excess over 1 for the RMS ratio, on a logit scale for thresholds in (0, 1)."""
    from agents.baseline_search import step_beyond

    assert step_beyond("fixed_interval", [40, 60, 80], 40) == 27
    assert step_beyond("fixed_interval", [160, 200], 200) == 250
    assert step_beyond("rms_threshold", [2.0, 3.0, 4.0, 6.0], 6.0) == pytest.approx(9.333)
    assert step_beyond("rms_threshold", [1.5, 2.0], 1.5) == pytest.approx(1.25)
    assert step_beyond("oracle", [0.6, 0.9, 0.95], 0.95) == pytest.approx(0.9757)
    assert step_beyond("oracle", [0.95, 0.9757], 0.9757) == pytest.approx(0.9884)
    assert step_beyond("estimator_threshold", [0.2, 0.35, 0.5], 0.2) == pytest.approx(0.104)
    assert step_beyond("oracle", [0.9, 0.95, 0.99], 0.95) is None  # inside: no step
    assert step_beyond("oracle", [0.9, 1.0], 1.0) is None  # on the range's bound
    assert step_beyond("oracle", [0.9], 0.9) is None  # no neighbour
    assert step_beyond("fixed_interval", [1, 2], 1) is None  # no interval below 1
    with pytest.raises(ValueError, match="search_rounds must be an integer >= 0"):
        EvaluationSettings(search_rounds=-1)


def test_the_wear_at_maintenance_is_the_wear_the_policy_saw():
    """Each maintenance an oracle calls is logged with the largest wear of the period it read,
    which lies at its threshold or above it, short of failure (1); summarise pools them."""
    from agents.baselines import Oracle
    from scara_gym.envs.maintenance import MaintenanceConfig
    from scara_gym.faults.config import FaultConfig
    from scara_gym.faults.wear import WearConfig

    fast_wear = FaultConfig(
        wear=WearConfig(life_work_j=(2600.0, 90.0, 240.0, 3.0), onset_fraction=(0.0, 0.0))
    )  # a tenth of the default lives: several wear cycles in 60 periods
    env = gym.make(
        "ScaraCurrent-v0",
        faults=fast_wear,
        maintenance=MaintenanceConfig(downtime_s=2.0, lead_time_s=0.0),
        max_episode_steps=60,
    )
    stats = evaluate(env, Oracle(0.5), [0, 1])
    env.close()
    for s in stats:
        assert s.maintenances >= 2 and len(s.maintenance_wear) == s.maintenances
        assert all(0.5 <= w < 1.0 for w in s.maintenance_wear), s.maintenance_wear
    pooled = [w for s in stats for w in s.maintenance_wear]
    summary = summarise(stats)
    assert summary["wear_at_maintenance"] == pytest.approx(float(np.mean(pooled)))
    never = dataclasses.replace(stats[0], maintenances=0, maintenance_wear=())
    assert summarise([never])["wear_at_maintenance"] is None
    row = {"policies": {"oracle": {**summary, "kind": "oracle", "parameter": 0.5}}}
    assert (
        markdown_table(row)
        .splitlines()[-1]
        .endswith(f"| {summary['wear_at_maintenance']:.2f} | {summary['slow_share']:.2f} |")
    )


def test_reports_in_a_log_file_keep_the_table_whole(capsys):
    """Where stdout is not a terminal (here pytest's capture, as a log file under nohup), the
    pipeline's console and the evaluation's report are wide enough that no cell wraps."""
    from agents.evaluation import EpisodeStats
    from agents.evaluation_report import LOG_WIDTH, print_evaluation, report_console
    from agents.pipeline import Stages

    assert report_console().width == LOG_WIDTH and Stages(1).console.width == LOG_WIDTH
    stats = [  # the widest cells a real table has: a long name, a searched threshold, a wide CI
        EpisodeStats(5_000_000 + k, r, 600, False, None, 3, 0, 297.4, 86.0, (0.7,) * 3)
        for k, r in enumerate((-104.7, -31.9, -68.3))
    ]
    policies = {
        name: {**summarise(stats), "kind": kind, "parameter": value}
        for name, kind, value in (
            ("warm_start_estimator", "agent", None),
            ("estimator_threshold", "estimator_threshold", 0.8069),
            ("fixed_interval", "fixed_interval", 100),
        )
    }
    print_evaluation({"policies": policies})
    out = capsys.readouterr().out
    lo, hi = summarise(stats)["ci95"]
    cells = (*policies, "threshold 0.8069", "every 100 steps", f"[{lo:.1f}, {hi:.1f}]")
    for cell in (*cells, "downtime [s]"):
        assert cell in out, cell
    assert "gap_closed" not in out  # no oracle, no gap


def test_the_evaluation_report_ends_in_the_gap_line(capsys):
    from agents.evaluation import EpisodeStats
    from agents.evaluation_report import print_evaluation

    def entry(ret: float) -> dict:
        stats = [
            EpisodeStats(k, ret, 600, False, None, 3, 0, 297.4, 86.0, (0.7,) * 3) for k in (0, 1)
        ]
        return {**summarise(stats), "kind": "agent", "parameter": None}

    names = ("fixed_interval", "oracle", "ppo_estimator")
    policies = {name: entry(ret) for name, ret in zip(names, (200.0, 260.0, 230.0), strict=True)}
    result = {"policies": policies, "best_baseline": "fixed_interval", "gap_closed": 0.5}
    print_evaluation(result)
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-2:] == ["best non-oracle baseline: fixed_interval", "gap_closed: 0.500"]


def test_paired_difference_pairs_episodes_by_seed():
    def policy(returns):
        return {"episodes_detail": [{"seed": s, "episode_return": r} for s, r in returns]}

    # a robot-to-robot spread of 100 that both policies share, and a steady lead of 3
    result = {
        "policies": {
            "a": policy([(1, 103.0), (2, 3.0), (3, 204.0)]),
            "b": policy([(3, 200.0), (1, 100.0), (2, 0.0), (9, 50.0)]),
        }
    }
    got = paired_difference(result, "a", "b")
    assert got["episodes"] == 3 and got["differences"] == [3.0, 3.0, 4.0]
    assert got["seeds"] == [1, 2, 3]
    assert got["difference"] == pytest.approx(10.0 / 3.0)
    lo, hi = got["ci95"]
    assert lo < got["difference"] < hi and hi - lo < 5.0  # unpaired, the spread would swamp it
    assert paired_difference(result, "a", "missing") is None


def test_same_seeds_give_the_same_episodes_in_workers():
    spec = PolicySpec("fixed_interval", "fixed_interval", 7)
    seeds = [5_000_000, 5_000_001]
    one = run_specs([spec], seeds, {"randomize": True}, 12, workers=1, progress=False)
    two = run_specs([spec], seeds, {"randomize": True}, 12, workers=2, chunk=1, progress=False)
    assert one == two


def test_a_policy_named_twice_plays_once(monkeypatch):
    """Specs that build the same policy under two names share one set of episodes."""
    import agents.policy_specs as policy_specs

    played = []
    run_task = policy_specs._run_task

    def counting(spec, *args):
        played.append(spec.name)
        return run_task(spec, *args)

    monkeypatch.setattr(policy_specs, "_run_task", counting)
    specs = [
        PolicySpec("fixed_interval", "fixed_interval", 7),
        PolicySpec("also_every_7", "fixed_interval", 7),
        PolicySpec("every_5", "fixed_interval", 5),
    ]
    seeds = [5_000_000, 5_000_001]
    env_kwargs = {"randomize": True, "maintenance": {"lead_time_s": 0.0}}  # stops in 12 periods
    got = run_specs(specs, seeds, env_kwargs, 12, workers=1, progress=False)
    assert played == ["fixed_interval", "every_5"]
    assert got[1] == got[0] and got[2] != got[0]


def test_evaluation_bad_input(tmp_path):
    with pytest.raises(ValueError, match="episodes must be an integer >= 2"):
        EvaluationSettings(episodes=1)
    with pytest.raises(ValueError, match="fits the pipeline"):
        EvaluationSettings(held_out_block=seed_blocks.TUNING)
    with pytest.raises(ValueError, match="multiple of 1,000,000"):
        EvaluationSettings(held_out_block=8_000_001)
    with pytest.warns(seed_blocks.RetiredBlockWarning, match="retired"):
        EvaluationSettings(held_out_block=5_000_000)
    assert EvaluationSettings().held_out_block not in (*seed_blocks.RETIRED, *seed_blocks.FITTING)
    with pytest.raises(ValueError, match="grids keys"):
        EvaluationSettings(grids={"nope": (1,)})
    with pytest.raises(ValueError, match="needs a value"):
        PolicySpec("o", "oracle")
    with pytest.raises(ValueError, match="kind must be one of"):
        PolicySpec("o", "magic")
    with pytest.raises(FileNotFoundError, match="classifier file not found"):
        evaluate_all(
            tmp_path,
            classifier=tmp_path / "none.safetensors",
            settings=EvaluationSettings(episodes=2),
        )
