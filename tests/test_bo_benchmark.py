"""The measure of benchmarks/bo_vs_random.py on synthetic trial histories: the seed's target
is within 2 % of the best loss any sampler reached, misses count as budget + 1, pruned
trials count with their last reported loss."""

from __future__ import annotations

import math

import numpy as np
import pytest
from script_loader import load_script


@pytest.fixture(scope="module")
def bench():
    return load_script("benchmarks/bo_vs_random.py")


def history(values, pruned_last=None):
    """Trial rows as :func:`predictors.tuning.trial_history` writes them; ``None`` is a failed
    trial, and ``pruned_last`` maps a trial number to the last loss it reported."""
    pruned_last = pruned_last or {}
    rows = []
    for n, v in enumerate(values):
        rows.append(
            {
                "number": n,
                "value": None if n in pruned_last else v,
                "pruned": n in pruned_last,
                "last_intermediate": pruned_last.get(n),
            }
        )
    return rows[::-1]  # out of order on purpose: the measure sorts by trial number


def test_the_target_is_two_percent_above_the_best_of_any_sampler(bench) -> None:
    assert bench.TARGET_REL_TOL == 0.02
    assert bench.seed_target([0.5, 0.4]) == pytest.approx(0.408)
    assert bench.seed_target([-1.0, 2.0]) == pytest.approx(-0.98)  # a negative loss too
    with pytest.raises(ValueError, match="final_bests"):
        bench.seed_target([])
    with pytest.raises(ValueError, match="rel_tol"):
        bench.seed_target([1.0], rel_tol=1.5)


def test_trials_to_reach_counts_the_first_trial_within_the_target(bench) -> None:
    h = history([1.0, 0.9, None, 0.41, 0.5, 0.40])
    assert bench.best_so_far(h) == [1.0, 0.9, 0.9, 0.41, 0.41, 0.40]
    assert bench.trials_to_reach(h, 0.408, budget=6) == 6
    assert bench.trials_to_reach(h, 0.42, budget=6) == 4  # 0.41 is within 0.42
    assert bench.trials_to_reach(h, 0.41, budget=6) == 4  # at the target counts
    # a miss is budget + 1, and trials past the budget do not count
    assert bench.trials_to_reach(h, 0.1, budget=6) == 7
    assert bench.trials_to_reach(h, 0.408, budget=5) == 6
    with pytest.raises(ValueError, match="budget"):
        bench.trials_to_reach(h, 0.4, budget=0)


def test_a_pruned_trial_counts_with_its_last_reported_loss(bench) -> None:
    h = history([1.0, 0.3, 0.8], pruned_last={1: 0.6})
    assert bench.best_so_far(h) == [1.0, 0.6, 0.6]
    assert bench.best_so_far(history([None])) == [math.inf]


def test_compare_seed_gives_the_better_sampler_a_hit_and_the_other_a_miss(bench) -> None:
    bo = history([0.9, 0.5, 0.295, 0.29])
    rnd = history([0.9, 0.8, 0.5, 0.45])
    cmp = bench.compare_seed({"gp": bo, "random": rnd}, budget=4)
    assert cmp["target"] == pytest.approx(0.29 * 1.02)
    assert cmp["samplers"]["gp"] == {"final_best": 0.29, "trials": 3, "reached": True}
    assert cmp["samplers"]["random"] == {"final_best": 0.45, "trials": 5, "reached": False}


def test_the_paired_interval_holds_the_mean_difference(bench) -> None:
    """The benchmark's paired interval is the shared Student-t one (agents.evaluation_stats)."""
    mean, sd, half = bench.mean_ci95(np.array([-0.1, -0.2, -0.15, -0.05, -0.12]))
    assert mean == pytest.approx(-0.124) and sd > 0
    assert mean + half < 0  # every seed favours BO: the interval < 0
    mean, _, half = bench.mean_ci95(np.array([0.1, -0.1]))
    assert mean - half < 0 < mean + half


def test_startup_trials_reach_the_model_based_sampler_only(bench) -> None:
    import argparse

    from predictors.study import PRESETS

    args = argparse.Namespace(
        model="lstm",
        task="regression",
        n_trials=30,
        startup_trials=4,
        ensemble_size=3,
        trial_ensemble=True,
    )
    gp = bench.sampler_settings(args, PRESETS["quick"], "gp", seed=0)
    random = bench.sampler_settings(args, PRESETS["quick"], "random", seed=0)
    assert (gp.sampler, gp.startup_trials) == ("gp", 4)
    assert random.n_startup_trials is None
    assert (gp.ensemble_size, gp.trial_ensemble) == (random.ensemble_size, True) == (3, True)
    args.startup_trials = None
    assert bench.sampler_settings(args, PRESETS["quick"], "gp", seed=0).startup_trials == 10


def test_startup_trials_beyond_the_budget_are_refused(bench, monkeypatch, capsys) -> None:
    argv = ["bo_vs_random.py", "--n-trials", "30", "--startup-trials", "31"]
    monkeypatch.setattr("sys.argv", argv)
    with pytest.raises(SystemExit):
        bench.main()
    assert "--startup-trials must be in 0..30" in capsys.readouterr().err


def test_trial_ensembles_without_an_ensemble_are_refused(bench, monkeypatch, capsys) -> None:
    monkeypatch.setattr("sys.argv", ["bo_vs_random.py", "--trial-ensembles"])
    with pytest.raises(SystemExit):
        bench.main()
    assert "--trial-ensembles needs --ensemble-seeds >= 2" in capsys.readouterr().err
