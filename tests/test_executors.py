"""The local executor: the same episodes (the same recorded data set, the same teacher runs)
in one process or in several, a worker process that dies is replaced and its calls run again (each result taken
once), errors of the calls themselves stop the run, and the report counts the episodes per
node."""

from __future__ import annotations

import os
import signal
from functools import partial
from pathlib import Path

import numpy as np
import pytest

import agents.policy_specs as policy_specs
from agents.executors import (
    ExecutorReport,
    LocalExecutor,
    active,
    check_executor,
    check_ray_address,
    make_executor,
)
from agents.maintenance_data import record_maintenance_dataset
from agents.policy_specs import PolicySpec, run_specs
from agents.pretrain import PretrainConfig, collect

SPECS = [
    PolicySpec("fixed_interval", "fixed_interval", 7),
    PolicySpec("rms_threshold", "rms_threshold", 2.0),
]
SEEDS = [5_000_000, 5_000_001, 5_000_002]
ENV = {"randomize": True}
STEPS = 8
#: The evaluation's own call, taken before any test replaces it (a worker imports it afresh).
RUN_TASK = policy_specs._run_task


def die(*args) -> None:
    """Kill the calling process with SIGKILL, as the kernel's out-of-memory killer would."""
    os.kill(os.getpid(), signal.SIGKILL)


def kill_once(marker: str, *args):
    """The evaluation's call, except that the first call to find no ``marker`` file makes it
    and kills its own worker process."""
    path = Path(marker)
    if not path.exists():
        path.touch()
        die()
    return RUN_TASK(*args)


def kill_first_call(monkeypatch, marker: Path) -> None:
    """The evaluation's call replaced by :func:`kill_once` (in worker processes only: this
    process would kill itself)."""
    monkeypatch.setattr(policy_specs, "_run_task", partial(kill_once, str(marker)))


def in_process():
    return run_specs(SPECS, SEEDS, ENV, STEPS, workers=1, chunk=1, progress=False)


def test_worker_processes_play_the_episodes_of_one_process_and_count_them():
    pool = LocalExecutor(2)
    got = run_specs(SPECS, SEEDS, ENV, STEPS, chunk=1, progress=False, executor=pool)
    assert got == in_process()
    assert sum(pool.report.nodes.values()) == len(SPECS) * len(SEEDS)
    assert pool.report.reruns == 0
    assert "100%" in pool.report.summary()


def test_the_active_executor_plays_the_episodes():
    pool = LocalExecutor(1)
    with active(pool):
        run_specs(SPECS[:1], SEEDS[:2], ENV, STEPS, progress=False)
    assert sum(pool.report.nodes.values()) == 2


def test_a_killed_worker_process_is_replaced_and_its_calls_run_once(monkeypatch, tmp_path, capsys):
    expected = in_process()
    kill_first_call(monkeypatch, tmp_path / "killed")
    pool = LocalExecutor(2)
    got = run_specs(SPECS, SEEDS, ENV, STEPS, chunk=1, progress=False, executor=pool)
    assert (tmp_path / "killed").exists()  # a worker was killed
    assert got == expected
    assert pool.report.reruns >= 1
    assert sum(pool.report.nodes.values()) == len(SPECS) * len(SEEDS)  # none counted twice
    assert "worker process died" in capsys.readouterr().err
    assert "no episode lost or counted twice" in pool.report.summary()


def test_a_worker_that_dies_every_time_ends_the_run_after_the_retries(capsys):
    pool = LocalExecutor(2, retries=1)
    with pytest.raises(RuntimeError, match="died 2 times; 2 call"):
        list(pool.run(die, [(1,), (2,)]))
    assert pool.report.events and "attempt 2 of 2" in capsys.readouterr().err


def test_an_error_of_a_call_stops_the_run_unretried():
    pool = LocalExecutor(2)
    with pytest.raises(ValueError, match="threshold must lie in"):
        run_specs(
            [PolicySpec("bad", "oracle", 1.5)],
            SEEDS[:2],
            ENV,
            STEPS,
            chunk=1,
            progress=False,
            executor=pool,
        )
    assert pool.report.reruns == 0


def test_report_shares_and_json():
    report = ExecutorReport("ray")
    report.nodes.update({"10.0.0.1": 30, "10.0.0.2": 10})
    assert report.shares() == {"10.0.0.1": 0.75, "10.0.0.2": 0.25}
    assert report.to_dict()["episodes_per_node"] == {"10.0.0.1": 30, "10.0.0.2": 10}
    assert "10.0.0.1 75% (30), 10.0.0.2 25% (10)" in report.summary()


def test_bad_executor_settings_are_refused():
    with pytest.raises(ValueError, match="executor must be one of"):
        check_executor("dask")
    with pytest.raises(ValueError, match="executor must be one of"):
        make_executor("threads")
    with pytest.raises(ValueError, match="retries must be an integer >= 0"):
        LocalExecutor(2, retries=-1)
    with pytest.raises(ValueError, match="workers must be an integer"):
        LocalExecutor(0)
    with pytest.raises(ValueError, match="ray_address must be 'auto' or host:port"):
        check_ray_address("nowhere")
    with pytest.raises(ValueError, match="weights must have one entry per call"):
        list(LocalExecutor(1).run(abs, [(1,)], weights=[1, 2]))


RECORDING = {
    "n_episodes": 3,
    "first_seed": 1_000_000,
    "max_steps": 6,
    "segment_steps": 3,
    "obstructed_fraction": 0.34,  # one more episode, with a forced obstruction
    "progress": False,
}


def same_dataset(one, two) -> bool:
    arrays = ("x", "y", "t", "segment", "split")
    return all(np.array_equal(getattr(one, a), getattr(two, a)) for a in arrays) and (
        one.meta == two.meta
    )


def test_a_data_set_recorded_in_worker_processes_is_the_one_recorded_in_process():
    one = record_maintenance_dataset(**RECORDING)
    pool = LocalExecutor(2)
    two = record_maintenance_dataset(**RECORDING, executor=pool)
    assert same_dataset(one, two)
    assert len(one.meta["episodes"]) == 4 and sum(pool.report.nodes.values()) == 4


def test_a_recorded_episode_is_its_seeds_whatever_else_is_recorded():
    three = record_maintenance_dataset(**{**RECORDING, "obstructed_fraction": 0.0})
    four = record_maintenance_dataset(**{**RECORDING, "n_episodes": 4, "obstructed_fraction": 0.0})
    by_seed = {e["reset_seed"]: e for e in four.meta["episodes"]}
    for episode in three.meta["episodes"]:
        mate = by_seed[episode["reset_seed"]]
        assert (episode["slow_share"], episode["maintain_wear"]) == (
            mate["slow_share"],
            mate["maintain_wear"],
        )
    first = 6 * 20  # the first episode's samples: 6 periods of 20 filtered samples
    np.testing.assert_array_equal(three.x[:first], four.x[:first])


def teacher_env():
    """The observation stack of an agent on the currents, with short episodes."""
    import gymnasium as gym

    from agents.engineered_features import PolicyFeatures
    from agents.feature_config import FeatureConfig

    return PolicyFeatures(
        gym.make("ScaraCurrent-v0", max_episode_steps=8, randomize=True), FeatureConfig()
    )


def test_teacher_runs_in_worker_processes_are_those_of_this_process():
    config = PretrainConfig(teacher="oracle", threshold=0.5, overshoot=(0.0, 0.3))
    env = teacher_env()
    runs = {"seeds": [3, 4], "gamma": 0.99, "reward_scale": 0.02, "obstructed_seeds": [5]}
    try:
        here = collect(env, config, **runs)
        pool = LocalExecutor(2)
        there = collect(env, config, **runs, make_env=teacher_env, executor=pool)
    finally:
        env.close()
    assert sum(pool.report.nodes.values()) == 3
    assert here.keys() == there.keys() and here["obs"].keys() == there["obs"].keys()
    for key in here["obs"]:
        np.testing.assert_array_equal(here["obs"][key], there["obs"][key])
    for key in ("actions", "returns", "wear"):
        np.testing.assert_array_equal(here[key], there[key])
    assert here["actions"].shape == (3 * 8,)
