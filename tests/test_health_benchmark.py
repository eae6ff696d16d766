"""benchmarks/health_estimator.py with several estimator files: each is scored on the same
robots, and the others are compared with the first per robot (a paired interval)."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from script_loader import REPO_ROOT, load_script
from test_health_estimator import synthetic


@pytest.fixture(scope="module")
def bench():
    return load_script("benchmarks/health_estimator.py")


def test_per_robot_errors_and_the_paired_line(bench):
    ds = synthetic(4, 60, seed=1)  # every robot's most worn joint passes 0.8
    truth = {"wear": ds.wear.copy()}
    off = {"wear": np.clip(ds.wear + 0.1, 0, 1)}
    exact, shifted = bench.per_robot_high_rmse(ds, truth), bench.per_robot_high_rmse(ds, off)
    assert sorted(exact) == [int(e) for e in ds.episodes]
    assert all(v == 0.0 for v in exact.values())
    assert all(0.0 < v <= 0.1 + 1e-6 for v in shifted.values())
    (line,) = bench.paired_lines(["a", "b"], [exact, shifted])
    assert "paired over 4 robots" in line and "b - a: +0.0" in line and "a lower on 4 of 4" in line
    (none,) = bench.paired_lines(["a", "b"], [exact, {}])
    assert "no held-out robot" in none


def test_the_benchmark_scores_two_files_on_the_same_robots(tmp_path):
    from predictors.health.estimator import (
        health_ensemble,
        save_health_estimator,
        untrained_estimator,
    )

    joints = [f"J{i}" for i in range(1, 5)]  # what the maintenance recording records
    raw = tuple(f"{j}_{axis}" for j in joints for axis in ("d", "q"))
    kw = {"jitter": tuple(f"{j}_q" for j in joints), "sensor_mode": "dq", "command": True}
    pair = [untrained_estimator(raw, seed=s, **kw) for s in (0, 1)]
    files = [
        save_health_estimator(tmp_path / "ens.safetensors", health_ensemble(pair, seeds=[0, 1])),
        save_health_estimator(tmp_path / "one.safetensors", pair[0]),
    ]
    args = ["--estimator", *map(str, files), "--held-out-block", "19000000", "--max-steps", "4"]
    args += ["--held-out-episodes", "1", "--out-of-range-episodes", "1", "--out", str(tmp_path)]
    run = subprocess.run(
        [sys.executable, str(REPO_ROOT / "benchmarks" / "health_estimator.py"), *args],
        cwd=REPO_ROOT,
        env=dict(os.environ, PYTHONPATH=str(REPO_ROOT)),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    assert "(2 network(s))" in run.stdout and "(1 network(s))" in run.stdout
    assert run.stdout.count("== held-out robots, ") == 2
    assert "paired: no held-out robot reaches wear 0.8" in run.stdout  # 4 periods: no wear
    assert run.stdout.rstrip().splitlines()[-4].startswith("wear_rmse_high: ")
