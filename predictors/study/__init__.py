"""The study as one function: hand-tuned RNN, LSTM and BiLSTM against their Bayesian-optimised
versions, on one data set and one chronological split, with a MiniRocket classifier and the
naive next-step forecast as baselines; results, a report and figures in one folder.

Every model is scored on the same test targets: those whose window fits in the test part for
every model's window length (models may tune their window).
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from predictors.datasets import CurrentDataset
from predictors.models import LAYER_TYPES, TASKS, validate_layer, validate_task
from predictors.study.data import UR3_CREDIT_LINE, describe_data, load_data
from predictors.study.figures import write_figures
from predictors.study.preset import PRESETS, StudyPreset, get_preset
from predictors.study.report import render_report
from predictors.study.results import assemble_results, write_results
from predictors.study.runs import (
    BASELINE_CLASSIFIER,
    BASELINE_FORECASTER,
    ModelRun,
    bayes_opt_run,
    hand_tuned_run,
    minirocket_run,
    naive_run,
)
from predictors.training import set_threads

__all__ = [
    "BASELINE_CLASSIFIER",
    "BASELINE_FORECASTER",
    "PRESETS",
    "UR3_CREDIT_LINE",
    "StudyPreset",
    "describe_data",
    "get_preset",
    "load_data",
    "render_report",
    "run_study",
]


def run_study(
    preset: str | StudyPreset = "quick",
    data: str | os.PathLike | CurrentDataset = "study",
    out_dir: str | os.PathLike = "runs/study",
    seed: int = 0,
    *,
    layers: Sequence[str] = LAYER_TYPES,
    tasks: Sequence[str] = TASKS,
    threads: int | None = None,
    figures: bool = True,
    save_estimators: bool = True,
    baselines: bool = True,
    progress: bool = True,
) -> dict[str, Any]:
    """Run the study and write ``results.json``, ``report.md`` and the figures into ``out_dir``.

    Returns the results dict. BO studies live in ``out_dir/optuna.db``; a rerun into the same
    folder resumes them up to the preset's trial budget instead of starting over.
    ``baselines=False`` leaves out MiniRocket and the naive forecaster (a rerun of some models).
    """
    p = get_preset(preset)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    layers = [validate_layer(x) for x in layers]
    tasks = [validate_task(t) for t in tasks]
    if not layers or not tasks:
        raise ValueError("layers and tasks must each name at least one entry")
    out = Path(out_dir)
    n_threads = set_threads(threads)
    start = time.perf_counter()
    ds = load_data(
        data, seed=seed, samples_per_state=p.samples_per_state, cache_dir=out, progress=progress
    )
    out.mkdir(parents=True, exist_ok=True)
    if ds.y is None and "classification" in tasks:
        tasks = [t for t in tasks if t != "classification"]
        if not tasks:
            raise ValueError("the data set is unlabelled: no classification possible")
    notes = list(p.notes)
    balanced = p.balanced_classes
    if balanced is None and ds.y is not None:
        counts = np.bincount(ds.y[ds.split == 0], minlength=len(ds.label_names))
        balanced = bool(counts.min() < 0.2 * counts.max())
    balanced = bool(balanced)
    if balanced and "classification" in tasks:
        notes.append(
            "classification losses (and MiniRocket's ridge) weight each class by its "
            "inverse frequency: the labels are imbalanced"
        )
    p = dataclasses.replace(p, balanced_classes=balanced)
    runs: list[ModelRun] = []
    from tqdm.auto import tqdm

    jobs = [(layer, task) for layer in layers for task in tasks]
    bar = tqdm(total=len(jobs) * 2, desc="study models", unit="model", disable=not progress)
    with bar:
        for layer, task in jobs:
            runs.append(hand_tuned_run(ds, layer, task, p, seed, out, save_estimators))
            bar.update(1)
            runs.append(
                bayes_opt_run(ds, layer, task, p, seed, out, save_estimators, runs[-1], progress)
            )
            bar.update(1)
    if baselines and "classification" in tasks:
        deep_windows = [
            r.estimator.window
            for r in runs
            if r.task == "classification" and r.estimator is not None
        ]
        runs.append(minirocket_run(ds, p, seed, max(deep_windows)))
        set_threads(n_threads)  # scikit-learn's thread-pool limits may have changed torch's
    if baselines and "regression" in tasks:
        runs.append(naive_run(ds))

    results = assemble_results(ds, runs, p, seed, notes, layers, tasks, time.perf_counter() - start)
    results["meta"]["machine"]["torch_threads"] = n_threads
    write_results(results, out)
    if figures:
        results["meta"]["figures"] = write_figures(ds, runs, results, out, seed)
        write_results(results, out)
    return results
