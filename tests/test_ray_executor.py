"""The Ray executor against a real Ray head: a tiny evaluation (and a recorded data set) on Ray
equals the local one, a Ray worker killed in the middle of a task has the task retried (its
episodes counted once), and an address where no head answers is refused before any work.

The head is ``SCARA_PDM_TEST_RAY_ADDRESS`` (``.ci/run`` starts one on loopback and sets it;
then these tests must run, and a head that does not answer fails them), else one running on
this machine (``ray start --head``); without either they skip."""

from __future__ import annotations

import os

import pytest
from agent_helpers import SHORT
from test_executors import (
    ENV,
    RECORDING,
    SEEDS,
    SPECS,
    STEPS,
    in_process,
    kill_first_call,
    same_dataset,
)

from agents import executors
from agents.cli import main
from agents.evaluate import EvaluationSettings, evaluate_all
from agents.executors import LocalExecutor, RayExecutor, active, ray_available
from agents.maintenance_data import record_maintenance_dataset
from agents.policy_specs import run_specs

pytestmark = pytest.mark.ray

ADDRESS = os.environ.get("SCARA_PDM_TEST_RAY_ADDRESS")
#: A port on loopback where nothing listens.
NOWHERE = "127.0.0.1:9"


@pytest.fixture(scope="module")
def ray_head():
    """The address of a Ray head to test against, or a skip that says why there is none; the
    test process leaves the cluster after this file's tests."""
    if ADDRESS:
        yield ADDRESS  # CI started one: a missing Ray or a silent head fails the tests
    else:
        if not ray_available():
            pytest.skip("Ray is not installed (pip install 'scara-pdm[ray]')")
        import ray

        try:
            ray.init(address="auto", log_to_driver=False)
        except ConnectionError:
            pytest.skip(
                "no Ray head on this machine: start one with `ray start --head --port 6379` "
                "or set SCARA_PDM_TEST_RAY_ADDRESS=host:port"
            )
        yield "auto"
    if ray_available():
        import ray

        if ray.is_initialized():
            ray.shutdown()
    executors._JOINED.clear()


@pytest.fixture
def shipped_helpers():
    """This folder's helpers sent to the Ray workers by value: a head started elsewhere has
    no ``tests/`` on its workers' path."""
    import ray.cloudpickle
    import test_executors

    ray.cloudpickle.register_pickle_by_value(test_executors)
    yield
    ray.cloudpickle.unregister_pickle_by_value(test_executors)


def test_a_tiny_evaluation_on_ray_equals_the_local_one(ray_head, tmp_path):
    settings = EvaluationSettings(
        episodes=2,
        tuning_episodes=1,
        workers=1,
        max_episode_steps=SHORT // 3,
        grids={"fixed_interval": (4, 8), "rms_threshold": (2.0,), "oracle": (0.8,)},
        search_rounds=0,
    )
    local = evaluate_all(tmp_path / "local", settings=settings, progress=False)
    cluster = RayExecutor(ray_head)
    with active(cluster):
        on_ray = evaluate_all(tmp_path / "ray", settings=settings, progress=False)
    for result in (local, on_ray):
        result.pop("wall_s")
    assert on_ray == local
    played = sum(p["episodes"] for p in on_ray["policies"].values())
    tuned = sum(len(rows) for rows in on_ray["tuning"]["search"].values())
    assert sum(cluster.report.nodes.values()) == played + tuned * settings.tuning_episodes
    assert cluster.report.reruns == 0


def test_a_killed_ray_worker_has_its_task_retried(
    ray_head, shipped_helpers, monkeypatch, tmp_path, capsys
):
    expected = in_process()
    kill_first_call(monkeypatch, tmp_path / "killed")
    cluster = RayExecutor(ray_head)
    got = run_specs(SPECS, SEEDS, ENV, STEPS, chunk=1, progress=False, executor=cluster)
    assert (tmp_path / "killed").exists()  # a worker was killed
    assert got == expected
    assert cluster.report.reruns == 1
    assert sum(cluster.report.nodes.values()) == len(SPECS) * len(SEEDS)  # none twice
    assert "a Ray worker died" in capsys.readouterr().err
    assert "no episode lost or counted twice" in cluster.report.summary()


def test_the_local_and_the_ray_executor_count_the_same_episodes(ray_head):
    local, cluster = LocalExecutor(1), RayExecutor(ray_head)
    one = run_specs(SPECS, SEEDS, ENV, STEPS, progress=False, executor=local)
    two = run_specs(SPECS, SEEDS, ENV, STEPS, progress=False, executor=cluster)
    assert one == two
    assert sum(local.report.nodes.values()) == sum(cluster.report.nodes.values())


def test_a_data_set_recorded_on_ray_is_the_one_recorded_here(ray_head):
    cluster = RayExecutor(ray_head)
    on_ray = record_maintenance_dataset(**RECORDING, executor=cluster)
    assert same_dataset(on_ray, record_maintenance_dataset(**RECORDING))
    assert sum(cluster.report.nodes.values()) == len(on_ray.meta["episodes"])


@pytest.mark.skipif(
    not ray_available(), reason="Ray is not installed (pip install 'scara-pdm[ray]')"
)
def test_an_address_where_no_head_answers_is_refused(capsys):
    with pytest.raises(ConnectionError, match=f"no Ray cluster answers at ray_address '{NOWHERE}'"):
        RayExecutor(NOWHERE)
    code = main(["evaluate", "--executor", "ray", "--ray-address", NOWHERE, "--episodes", "2"])
    assert code == 2
    err = capsys.readouterr().err
    assert "scara-pdm evaluate: error: no Ray cluster answers" in err and "ray start" in err
