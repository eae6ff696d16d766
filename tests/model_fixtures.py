"""Small synthetic current data sets for the model-side tests (no simulator needed)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from predictors.datasets import CurrentDataset, chronological_split


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """One torch thread per test module: on a shared, busy machine several threads per
    process slow small models down many times over (and the tests must stay fast)."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def synthetic_dataset(
    samples_per_state: int = 300,
    n_states: int = 3,
    n_channels: int = 4,
    seed: int = 0,
    rate_hz: float = 20.0,
    noise: float = 0.05,
) -> CurrentDataset:
    """States differ in the amplitude and period of a periodic 'current' per channel.

    Each state is its own segment; the last 20 % of each state is the test split.
    """
    rng = np.random.default_rng(seed)
    xs, ys, ts, segs = [], [], [], []
    clock = 0.0
    for k in range(n_states):
        n = samples_per_state
        t = clock + np.arange(1, n + 1) / rate_hz
        phase = rng.uniform(0, 2 * np.pi, n_channels)
        amp = 1.0 + 0.6 * k + 0.1 * np.arange(n_channels)
        period = 2.0 + 0.5 * k
        x = amp * np.sin(2 * np.pi * t[:, None] / period + phase) + 0.3 * k
        x = x + noise * rng.standard_normal((n, n_channels))
        xs.append(x.astype(np.float32))
        ys.append(np.full(n, k, dtype=np.int64))
        ts.append(t)
        segs.append(np.full(n, k, dtype=np.int64))
        clock = t[-1] + 1.0
    y = np.concatenate(ys)
    return CurrentDataset(
        x=np.concatenate(xs),
        y=y,
        t=np.concatenate(ts),
        segment=np.concatenate(segs),
        split=chronological_split(y, 0.2),
        channel_names=tuple(f"J{i + 1}" for i in range(n_channels)),
        label_names=tuple(f"S{i + 1}" for i in range(n_states)),
        sample_rate_hz=rate_hz,
        meta={
            "source": "synthetic",
            "filter": {"name": "anti_pulse_average", "n": 12},
            "env_config": {"sensor_mode": "rms"},
        },
    )


# --------------------------------------------------------------------------------------
# Worker processes on one study (shared by the SQLite/journal and PostgreSQL tests)
# --------------------------------------------------------------------------------------
REPO_ROOT = Path(__file__).resolve().parents[1]


def tune_command(
    data: Path, storage: str, study_name: str, out: Path, n_trials: int, *extra: str
) -> list[str]:
    """A ``scara-pdm tune`` worker command on the quick search space, one thread."""
    return [
        sys.executable,
        "-m",
        "agents.cli",
        "tune",
        "--data",
        str(data),
        "--model",
        "lstm",
        "--task",
        "classification",
        "--sampler",
        "random",
        "--n-trials",
        str(n_trials),
        "--storage",
        storage,
        "--study-name",
        study_name,
        "--out",
        str(out),
        "--space",
        "quick",
        "--threads",
        "1",
        "--no-estimator",
        "--no-progress",
        *extra,
    ]


def worker_env() -> dict[str, str]:
    """The environment of a worker subprocess: the repository importable."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO_ROOT), env.get("PYTHONPATH", "")])
    return env


def load_study(storage: str, study_name: str):
    """The study, opened through the toolkit's own storage factory."""
    import optuna

    from predictors.tuning import open_storage, resolve_storage

    store = open_storage(resolve_storage(storage, REPO_ROOT))
    return optuna.load_study(study_name=study_name, storage=store)


def load_trials(storage: str, study_name: str) -> list:
    """The study's trials."""
    return load_study(storage, study_name).get_trials(deepcopy=False)


def has_heartbeat(storage: str, trial_id: int) -> bool:
    """Whether the trial has recorded a heartbeat: Optuna never finds a RUNNING trial without
    one stale, so a worker killed before its trial's first beat leaves nothing to fail."""
    import sqlalchemy

    from predictors.tuning import open_storage, resolve_storage

    engine = open_storage(resolve_storage(storage, REPO_ROOT)).engine
    with engine.connect() as conn:
        query = sqlalchemy.text("SELECT COUNT(*) FROM trial_heartbeats WHERE trial_id = :t")
        return bool(conn.execute(query, {"t": trial_id}).scalar())


def check_two_workers(storage: str, study_name: str, data: Path, out: Path) -> None:
    """Two worker processes of 2 trials each on one study: 4 trials, unique numbers, and
    the best trial is the best of all."""
    from optuna.trial import TrialState

    procs = [
        subprocess.Popen(
            tune_command(data, storage, study_name, out / f"w{k}", 2),
            cwd=REPO_ROOT,
            env=worker_env(),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
        )
        for k in range(2)
    ]
    for p in procs:
        output, _ = p.communicate(timeout=240)
        assert p.returncode == 0, output.decode(errors="replace")[-3000:]
    trials = load_trials(storage, study_name)
    numbers = [t.number for t in trials]
    assert len(trials) == 4
    assert len(set(numbers)) == 4
    assert len({t.user_attrs.get("worker") for t in trials}) == 2
    done = [t for t in trials if t.state == TrialState.COMPLETE]
    assert done
    assert load_study(storage, study_name).best_value == min(t.value for t in done)


def check_sigkill_worker(
    storage: str, study_name: str, data: Path, out: Path, grace_period: int = 3
) -> None:
    """A worker killed by SIGKILL mid-trial: after the grace period the next worker marks its
    trial FAIL and re-runs it; completed trials are kept and nothing stays RUNNING."""
    from optuna.trial import TrialState

    hb = ["--heartbeat-interval", "1", "--grace-period", str(grace_period), "--patience", "50"]
    a = subprocess.Popen(
        tune_command(data, storage, study_name, out / "a", 50, *hb),
        cwd=REPO_ROOT,
        env=worker_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    killed = None
    completed_before: set[int] = set()
    deadline = time.monotonic() + 180
    try:
        while time.monotonic() < deadline and a.poll() is None:
            time.sleep(0.05)
            try:
                trials = load_trials(storage, study_name)
            except Exception:  # the study is not created yet
                continue
            running = [t for t in trials if t.state == TrialState.RUNNING]
            complete = [t for t in trials if t.state == TrialState.COMPLETE]
            # Kill only once the running trial has drawn all its parameters, i.e. it is
            # training, and has recorded its first heartbeat (its thread starts beside it).
            if (
                complete
                and running
                and set(running[0].params) >= set(complete[0].params)
                and has_heartbeat(storage, running[0]._trial_id)
            ):
                # Freeze the worker, then look again: the trial may have finished in between.
                os.kill(a.pid, signal.SIGSTOP)
                try:
                    frozen = {t.number: t.state for t in load_trials(storage, study_name)}
                except Exception:  # a write was under way when it froze
                    frozen = {}
                if frozen.get(running[0].number) == TrialState.RUNNING:
                    os.kill(a.pid, signal.SIGKILL)
                    killed = running[0].number
                    completed_before = {n for n, s in frozen.items() if s == TrialState.COMPLETE}
                    break
                os.kill(a.pid, signal.SIGCONT)
    finally:
        if a.poll() is None and killed is None:
            a.kill()
        a.wait(timeout=30)
    assert killed is not None, "the worker never had a RUNNING trial after a completed one"
    assert a.returncode == -signal.SIGKILL
    trials = {t.number: t for t in load_trials(storage, study_name)}
    assert trials[killed].state == TrialState.RUNNING  # nobody has noticed yet
    time.sleep(grace_period + 1.5)
    b = subprocess.run(
        tune_command(data, storage, study_name, out / "b", 1, *hb),
        cwd=REPO_ROOT,
        env=worker_env(),
        capture_output=True,
        timeout=240,
    )
    assert b.returncode == 0, (
        b.stdout.decode(errors="replace")[-3000:] + b.stderr.decode(errors="replace")[-3000:]
    )
    trials = {t.number: t for t in load_trials(storage, study_name)}
    assert trials[killed].state == TrialState.FAIL
    assert not [t for t in trials.values() if t.state == TrialState.RUNNING]
    assert all(trials[n].state == TrialState.COMPLETE for n in completed_before)
    retries = [t for t in trials.values() if t.system_attrs.get("failed_trial") == killed]
    assert len(retries) == 1 and retries[0].state == TrialState.COMPLETE
    assert retries[0].params == trials[killed].params
