"""Running trials: one worker in this process, or several spawned processes on one study
(the trials shared out, progress read from the storage)."""

from __future__ import annotations

import multiprocessing as mp
import time
import warnings
from collections.abc import Sequence
from typing import Any

from predictors.datasets import CurrentDataset
from predictors.training import set_threads
from predictors.tuning.objective import BestKeeper, make_objective
from predictors.tuning.optuna_study import open_study
from predictors.tuning.settings import TuneSettings
from predictors.tuning.space import SearchSpace

#: How often the progress of worker processes is read from the storage [s].
_POLL_S = 1.0


def run_worker(
    datasets: CurrentDataset | Sequence[CurrentDataset],
    settings: TuneSettings,
    space: SearchSpace,
    storage: str,
    study_name: str,
    n_trials: int,
    *,
    worker: int = 0,
    progress: bool = False,
    keeper: BestKeeper | None = None,
) -> Any:
    """Run ``n_trials`` trials of the study in this process; returns the study."""
    import optuna

    study = open_study(settings, storage, study_name, worker=worker)
    objective = make_objective(datasets, settings, space, keeper)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        study.optimize(
            objective,
            n_trials=n_trials,
            timeout=settings.timeout_s,
            catch=(ValueError,),
            show_progress_bar=progress,
        )
    return study


def worker_entry(payload: dict[str, Any]) -> None:
    """Child-process entry of :func:`tune` with ``workers > 1``."""
    set_threads(payload["threads"])
    run_worker(
        payload["datasets"],
        payload["settings"],
        payload["space"],
        payload["storage"],
        payload["study_name"],
        payload["n_trials"],
        worker=payload["worker"],
    )


def split_trials(n_trials: int, workers: int) -> list[int]:
    """Share ``n_trials`` among ``workers`` (the first ones get the remainder)."""
    if workers < 1 or n_trials < 1:
        raise ValueError(f"workers and n_trials must be >= 1, got {workers} and {n_trials}")
    base, rest = divmod(n_trials, workers)
    return [base + (1 if k < rest else 0) for k in range(workers) if base + (k < rest) > 0]


def run_worker_processes(
    datasets: CurrentDataset | Sequence[CurrentDataset],
    settings: TuneSettings,
    space: SearchSpace,
    storage: str,
    study_name: str,
    n_trials: int,
    workers: int,
    study: Any,
    progress: bool,
) -> None:
    """Run ``n_trials`` trials of ``study`` in ``workers`` spawned processes (the CPU threads
    shared among them) and wait for them; a worker that fails raises RuntimeError."""
    total_threads = set_threads()
    ctx = mp.get_context("spawn")
    procs = []
    for k, n in enumerate(split_trials(n_trials, workers)):
        payload = {
            "datasets": datasets,
            "settings": settings,
            "space": space,
            "storage": storage,
            "study_name": study_name,
            "n_trials": n,
            "worker": k,
            "threads": max(1, total_threads // workers),
        }
        p = ctx.Process(target=worker_entry, args=(payload,), name=f"tune-worker-{k}")
        p.start()
        procs.append(p)
    wait_workers(procs, study, n_trials, progress)
    bad = [p.exitcode for p in procs if p.exitcode != 0]
    if bad:
        raise RuntimeError(f"{len(bad)} tuning worker(s) exited with codes {bad}")


def wait_workers(procs: list, study: Any, n_new: int, progress: bool) -> None:
    """Show the study's progress (finished trials, read from the storage) until every worker
    process has ended."""
    from optuna.trial import TrialState
    from tqdm.auto import tqdm

    done_states = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL)
    before = len(study.get_trials(deepcopy=False, states=done_states))
    with tqdm(total=n_new, desc="trials", unit="trial", disable=not progress) as bar:
        while any(p.is_alive() for p in procs):
            time.sleep(_POLL_S)
            done = len(study.get_trials(deepcopy=False, states=done_states)) - before
            bar.update(max(0, min(done, n_new) - bar.n))
        for p in procs:
            p.join()
