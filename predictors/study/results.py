"""The results dict of the study: every model scored on the test targets they all reach, the
BO summaries and the run's provenance, combined over cross-validation folds (means, sds and
per-fold lists) with the split's ``cv`` section, written as ``results.json`` and
``report.md``. A seed ensemble's entry adds its members' scores on the same targets
(``member_accuracy``, ``member_r2``) with their mean and sd over seeds."""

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
from predictors.datasets.splits import Fold, SplitSpec, fold_dataset, split_counts
from predictors.metrics import classification_report, regression_report
from predictors.study.data import describe_data
from predictors.study.preset import StudyPreset
from predictors.study.report import render_report
from predictors.study.runs import BASELINE_FORECASTER, ModelRun, Scored
from predictors.training import TrainConfig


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
    if p.ensemble_size > 1:
        notes = [
            *notes,
            f"the recurrent models are seed ensembles of {p.ensemble_size} networks (seeds "
            f"{seed}..{seed + p.ensemble_size - 1}; the mean of their outputs); member_accuracy "
            "and member_r2 give each member's score on the same test targets",
        ]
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
            if r.members:
                scores = [_member_score(restrict(m, common), task, ds) for m in r.members]
                entry[f"{task}_members"] = {"seeds": list(r.member_seeds), "scores": scores}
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
        for task, target, key in (
            ("classification", "classification", "accuracy"),
            ("regression", "regression_mean", "r2"),
        ):
            members = entry.pop(f"{task}_members", None)
            if members is not None:
                entry[target].update(member_fields(members["seeds"], members["scores"], key))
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


def _member_score(scored: Scored, task: str, ds: CurrentDataset) -> float:
    """One ensemble member's accuracy, or mean R² over channels, on the common targets."""
    if task == "classification":
        return float(
            classification_report(scored.targets, scored.outputs, ds.label_names)["accuracy"]
        )
    rep = regression_report(scored.targets, scored.outputs, ds.channel_names)
    return float(np.mean([v["r2"] for v in rep.values()]))


def member_fields(seeds: Sequence[int], scores: Sequence[float], key: str) -> dict[str, Any]:
    """``ensemble_seeds``, ``member_<key>`` (one score per seed) and its mean and sd over
    the seeds (sd with ddof 1)."""
    mean, sd = _mean_sd(scores)
    return {
        "ensemble_seeds": list(seeds),
        f"member_{key}": [float(v) for v in scores],
        f"member_{key}_mean": mean,
        f"member_{key}_sd": sd,
    }


def _combine_members(reps: list[dict[str, Any]], key: str) -> dict[str, Any]:
    """Members' scores over folds: each member's mean over the folds (a seed's
    cross-validated score), its mean and sd over seeds, and the per-fold lists."""
    if f"member_{key}" not in reps[0]:
        return {}
    per_fold = [r[f"member_{key}"] for r in reps]
    scores = np.mean(np.asarray(per_fold, dtype=np.float64), axis=0).tolist()
    return {
        **member_fields(reps[0]["ensemble_seeds"], scores, key),
        f"fold_member_{key}": per_fold,
    }


#: Classification scores averaged over folds (with a per-fold list and an sd).
FOLD_MEAN_METRICS = ("accuracy", "balanced_accuracy", "macro_f1", "ece")
#: Classification counts summed over folds.
FOLD_SUM_METRICS = ("n_incorrect", "n_samples")


def _mean_sd(values: Sequence[float]) -> tuple[float, float]:
    arr = np.asarray(values, dtype=np.float64)
    return float(arr.mean()), float(arr.std(ddof=1)) if arr.size > 1 else 0.0


def _combine_classification(reps: list[dict[str, Any]]) -> dict[str, Any]:
    out = dict(reps[0])
    for key in FOLD_MEAN_METRICS:
        values = [r[key] for r in reps]
        out[key], out[f"{key}_sd"] = _mean_sd(values)
        out[f"fold_{key}"] = values
    for key in FOLD_SUM_METRICS:
        out[key] = int(sum(r[key] for r in reps))
    out["confusion"] = np.sum([r["confusion"] for r in reps], axis=0).tolist()
    out.update(_combine_members(reps, "accuracy"))
    return out


def _combine_regression(reps: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        ch: {m: float(np.mean([r[ch][m] for r in reps])) for m in reps[0][ch]} for ch in reps[0]
    }


def combine_folds(fold_results: list[dict[str, Any]]) -> dict[str, Any]:
    """One results dict over the folds: per model the mean of each score over folds, with
    ``fold_<score>`` lists and ``<score>_sd`` (classification), ``regression_mean``'s
    ``fold_r2`` and ``r2_sd``, confusion matrices and counts summed; BO summaries and
    training facts of the first fold, each fold's in ``folds``. One fold gives its own
    scores unchanged, with one-element lists and sd 0."""
    first = fold_results[0]
    results: dict[str, Any] = {}
    names = first["meta"]["models"]
    for name in names:
        entries = [f[name] for f in fold_results]
        entry = dict(entries[0])
        if entry.get("classification"):
            entry["classification"] = _combine_classification(
                [e["classification"] for e in entries]
            )
        if entry.get("regression"):
            entry["regression"] = _combine_regression([e["regression"] for e in entries])
            fold_r2 = [e["regression_mean"]["r2"] for e in entries]
            r2, sd = _mean_sd(fold_r2)
            entry["regression_mean"] = {
                "r2": r2,
                "rmse": float(np.mean([e["regression_mean"]["rmse"] for e in entries])),
                "r2_sd": sd,
                "fold_r2": fold_r2,
                **_combine_members([e["regression_mean"] for e in entries], "r2"),
            }
        for key in ("r2_over_naive", "rmse_ratio_to_naive"):
            if key in entry:
                entry[key] = float(np.mean([e[key] for e in entries]))
        if "bo" in entry and len(entries) > 1:
            entry["bo"] = {
                **entry["bo"],
                "n_trials_all_folds": sum(e["bo"]["n_trials"] for e in entries),
            }
        results[name] = entry
    meta = dict(first["meta"])
    meta["n_test_targets"] = {
        task: int(sum(f["meta"]["n_test_targets"][task] for f in fold_results))
        for task in first["meta"]["n_test_targets"]
    }
    if len(fold_results) > 1:
        meta["scoring"] = (
            "per fold, every model on the same test targets (those every model's window "
            "reaches); scores are means over folds, counts and confusion sums"
        )
    results["meta"] = meta
    results["folds"] = [_fold_summary(f) for f in fold_results]
    return results


def _fold_summary(fold: dict[str, Any]) -> dict[str, Any]:
    """A fold's scores per model, compact: classification accuracy and balanced accuracy,
    mean R², BO's best validation loss per task."""
    out: dict[str, Any] = {"n_test_targets": fold["meta"]["n_test_targets"]}
    for name in fold["meta"]["models"]:
        e = fold[name]
        row: dict[str, Any] = {}
        if e.get("classification"):
            row["accuracy"] = e["classification"]["accuracy"]
            row["balanced_accuracy"] = e["classification"]["balanced_accuracy"]
        if e.get("regression_mean"):
            row["r2"] = e["regression_mean"]["r2"]
        if "bo" in e:
            row["bo_best_val_loss"] = {
                t: b["best_val_loss"] for t, b in e["bo"]["per_task"].items()
            }
            row["bo_best_params"] = e["bo"]["best_params"]
        out[name] = row
    return out


def cv_section(
    ds: CurrentDataset,
    spec: SplitSpec,
    folds: Sequence[Fold],
    fold_results: list[dict[str, Any]],
) -> dict[str, Any]:
    """The ``cv`` section of results.json: the split kind and rule, the group column, and
    per fold its train / validation / test groups and samples per label in each part."""
    group_column = (ds.meta or {}).get("columns", {}).get("group_column")
    tail = TrainConfig().val_fraction
    section_folds = []
    for fold, res in zip(folds, fold_results, strict=True):
        fds = fold_dataset(ds, fold, spec)
        section_folds.append(
            {
                **fold.to_dict(),
                "counts": split_counts(fds, tail),
                "n_test_targets": res["meta"]["n_test_targets"],
            }
        )
    rule = spec.rule(group_column)
    if spec.kind == "holdout" and not spec.test_groups:
        rule = f"{rule} ({(ds.meta or {}).get('split_rule', 'as saved')})"
    return {
        "kind": spec.kind,
        "cv": spec.cv,
        "spec": spec.to_dict(),
        "rule": rule,
        "group_column": group_column,
        "n_folds": len(folds),
        "validation_tail_fraction": tail if spec.validation == "tail" else None,
        "folds": section_folds,
    }
