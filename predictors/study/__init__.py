"""The study as one function: hand-tuned RNN, LSTM and BiLSTM against their Bayesian-optimised
versions, on one data set, with a MiniRocket classifier and the naive next-step forecast as
baselines; results, a report and figures in one folder.

The split is the data set's own (chronological hold-out, the default) or grouped
cross-validation (:mod:`predictors.datasets.splits`): every model runs on every fold, and
the results give per-fold scores, their mean and sd. Within a fold every model is scored on
the same test targets: those whose window fits in the test part for every model's window.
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
from predictors.datasets.splits import Fold, SplitSpec, fold_dataset, make_folds, split_spec
from predictors.models import LAYER_TYPES, TASKS, validate_layer, validate_task
from predictors.study.data import UR3_CREDIT_LINE, describe_data, load_data
from predictors.study.figures import write_figures
from predictors.study.preset import PRESETS, StudyPreset, get_preset
from predictors.study.report import render_report
from predictors.study.results import (
    assemble_results,
    combine_folds,
    cv_section,
    write_results,
)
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

#: Class weights turn on when the rarest label has under this share of the commonest's rows.
IMBALANCE_RATIO = 0.2

__all__ = [
    "BASELINE_CLASSIFIER",
    "BASELINE_FORECASTER",
    "PRESETS",
    "UR3_CREDIT_LINE",
    "SplitSpec",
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
    cv: str | SplitSpec | None = None,
    log_options: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Run the study and write ``results.json``, ``report.md`` and the figures into ``out_dir``.

    Returns the results dict. BO studies live in ``out_dir/optuna.db`` (a fold's in
    ``out_dir/folds/fold-K``); a rerun into the same folder resumes them up to the preset's
    trial budget instead of starting over. ``baselines=False`` leaves out MiniRocket and the
    naive forecaster (a rerun of some models).

    ``cv``: ``"holdout"`` (the data set's own split), ``"leave-one-group-out"``,
    ``"group-kfold:K"`` or a :class:`SplitSpec` (fixed test groups, validation by groups);
    None takes the spec a data set saved with ``scara-pdm dataset --cv`` carries, else
    hold-out. A fold that leaves a class out of training is refused (ValueError) unless the
    spec allows it. ``log_options`` are :func:`load_current_log`'s column options for a log.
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
        data,
        seed=seed,
        samples_per_state=p.samples_per_state,
        cache_dir=out,
        progress=progress,
        log_options=log_options,
    )
    spec = resolve_spec(cv, ds)
    folds = make_folds(ds, spec)
    out.mkdir(parents=True, exist_ok=True)
    if ds.y is None and "classification" in tasks:
        tasks = [t for t in tasks if t != "classification"]
        if not tasks:
            raise ValueError("the data set is unlabelled: no classification possible")
    notes = list(p.notes)
    balanced = p.balanced_classes
    if balanced is None and ds.y is not None:
        rows = folds[0].split == 0 if len(folds) == 1 else slice(None)
        counts = np.bincount(ds.y[rows], minlength=len(ds.label_names))
        balanced = bool(counts.min() < IMBALANCE_RATIO * counts.max())
    balanced = bool(balanced)
    if balanced and "classification" in tasks:
        notes.append(
            "classification losses (and MiniRocket's ridge) weight each class by its "
            "inverse frequency: the labels are imbalanced"
        )
    p = dataclasses.replace(p, balanced_classes=balanced)
    plain = spec.kind == "holdout" and not spec.test_groups and spec.validation == "tail"
    single = len(folds) == 1
    fold_results: list[dict[str, Any]] = []
    first: tuple[CurrentDataset, list[ModelRun]] | None = None
    for fold in folds:
        fds = ds if plain else fold_dataset(ds, fold, spec)
        fold_out = out if single else out / "folds" / f"fold-{fold.index}"
        fold_start = time.perf_counter()
        runs = _fold_runs(
            fds,
            fold,
            len(folds),
            layers,
            tasks,
            p,
            seed,
            fold_out,
            save_estimators,
            baselines,
            progress,
            n_threads,
        )
        fold_results.append(
            assemble_results(
                fds, runs, p, seed, notes, layers, tasks, time.perf_counter() - fold_start
            )
        )
        if first is None:
            first = (fds, runs)
    results = combine_folds(fold_results)
    results["cv"] = cv_section(ds, spec, folds, fold_results)
    results["meta"]["wall_s"] = time.perf_counter() - start
    results["meta"]["machine"]["torch_threads"] = n_threads
    write_results(results, out)
    if figures and first is not None:
        results["meta"]["figures"] = write_figures(first[0], first[1], results, out, seed)
        write_results(results, out)
    return results


def resolve_spec(cv: str | SplitSpec | None, ds: CurrentDataset) -> SplitSpec:
    """The split spec of a run: the one given, else the data set's saved one, else hold-out."""
    if cv is not None:
        return split_spec(cv)
    saved = (ds.meta or {}).get("cv")
    if isinstance(saved, dict):
        fields = {f.name for f in dataclasses.fields(SplitSpec)}
        kwargs = {k: v for k, v in saved.items() if k in fields}
        kwargs["test_groups"] = tuple(kwargs.get("test_groups") or ())
        return SplitSpec(**kwargs)
    return SplitSpec()


def _fold_runs(
    ds: CurrentDataset,
    fold: Fold,
    n_folds: int,
    layers: Sequence[str],
    tasks: Sequence[str],
    p: StudyPreset,
    seed: int,
    out: Path,
    save_estimators: bool,
    baselines: bool,
    progress: bool,
    n_threads: int,
) -> list[ModelRun]:
    """Every model of the study trained and scored on one fold of ``ds``."""
    from tqdm.auto import tqdm

    runs: list[ModelRun] = []
    jobs = [(layer, task) for layer in layers for task in tasks]
    desc = "study models" if n_folds == 1 else f"fold {fold.index + 1}/{n_folds}"
    bar = tqdm(total=len(jobs) * 2, desc=desc, unit="model", disable=not progress)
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
    return runs
