"""The results dict of the study: every model scored on the test targets they all reach, the
BO summaries and the run's provenance, written as ``results.json`` and ``report.md``."""

from __future__ import annotations

import json
import os
import platform
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from predictors.datasets import CurrentDataset
from predictors.datasets.atomic import atomic_write
from predictors.metrics import classification_report, regression_report
from predictors.study.data import describe_data
from predictors.study.preset import StudyPreset
from predictors.study.report import render_report
from predictors.study.runs import BASELINE_FORECASTER, ModelRun, Scored


def restrict(scored: Scored, common: np.ndarray) -> Scored:
    """The outputs and targets of ``common`` target samples only."""
    idx = np.searchsorted(scored.keys, common)
    return Scored(common, scored.outputs[idx], scored.targets[idx])


def common_keys(items: Sequence[Scored]) -> np.ndarray:
    """The target samples every model has a window for."""
    common = items[0].keys
    for s in items[1:]:
        common = np.intersect1d(common, s.keys, assume_unique=True)
    return common


def write_results(results: dict[str, Any], out: Path) -> None:
    """``results.json`` and ``report.md`` into ``out``, each written whole or not at all."""
    with atomic_write(out / "results.json") as handle:
        handle.write(json.dumps(results, indent=2, allow_nan=False, default=_json_default).encode())
    with atomic_write(out / "report.md") as handle:
        handle.write(render_report(results).encode())


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


def assemble_results(
    ds: CurrentDataset,
    runs: list[ModelRun],
    p: StudyPreset,
    seed: int,
    notes: list[str],
    layers: Sequence[str],
    tasks: Sequence[str],
    wall_s: float,
) -> dict[str, Any]:
    """The results dict: per model its reports on the common test targets, BO summaries,
    scores relative to the naive forecast, and ``meta`` (preset, data, notes, machine)."""
    results: dict[str, Any] = {}
    names = []
    for r in runs:
        if r.name not in names:
            names.append(r.name)
    n_targets = {}
    for task in tasks:
        task_runs = [r for r in runs if r.task == task]
        common = common_keys([r.scored for r in task_runs])
        if common.size == 0:
            raise ValueError(f"no test target is shared by every {task} model")
        n_targets[task] = int(common.size)
        for r in task_runs:
            s = restrict(r.scored, common)
            if task == "classification":
                rep = classification_report(s.targets, s.outputs, ds.label_names)
            else:
                rep = regression_report(s.targets, s.outputs, ds.channel_names)
            r.scored = s
            entry = results.setdefault(r.name, {"classification": None, "regression": None})
            entry[task] = rep
            entry[f"{task}_training"] = r.info
            if r.bo is not None:
                bo = entry.setdefault(
                    "bo",
                    {
                        "n_trials": 0,
                        "best_params": {},
                        "epochs_trained_total": 0,
                        "wall_s": 0.0,
                        "per_task": {},
                    },
                )
                bo["n_trials"] += r.bo["n_trials"]
                bo["best_params"][task] = r.bo["best_params"]
                bo["epochs_trained_total"] += r.bo["epochs_trained_total"]
                bo["wall_s"] += r.bo["wall_s"]
                bo["per_task"][task] = r.bo
                bo.setdefault("hand_tuned_epochs", {})[task] = r.bo["hand_tuned_epochs"]
                bo.setdefault("final_epochs", {})[task] = r.bo["final_epochs"]
    for name in names:
        entry = results[name]
        if entry.get("regression"):
            r2s = [v["r2"] for v in entry["regression"].values()]
            rmses = [v["rmse"] for v in entry["regression"].values()]
            entry["regression_mean"] = {"r2": float(np.mean(r2s)), "rmse": float(np.mean(rmses))}
    naive = results.get(BASELINE_FORECASTER, {}).get("regression")
    if naive:
        for name in names:
            reg = results[name].get("regression")
            if reg and name != BASELINE_FORECASTER:
                results[name]["r2_over_naive"] = float(
                    np.mean([reg[ch]["r2"] - naive[ch]["r2"] for ch in reg])
                )
                results[name]["rmse_ratio_to_naive"] = float(
                    np.mean([reg[ch]["rmse"] / max(naive[ch]["rmse"], 1e-12) for ch in reg])
                )
    results["meta"] = {
        "preset": p.to_dict(),
        "seed": seed,
        "layers": list(layers),
        "tasks": list(tasks),
        "data": describe_data(ds),
        "n_test_targets": n_targets,
        "scoring": "every model on the same test targets (those every model's window reaches)",
        "notes": notes,
        "wall_s": wall_s,
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count()},
        "models": names,
    }
    return results
