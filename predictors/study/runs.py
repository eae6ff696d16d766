"""The study's models, each trained and run on its own test windows: a hand-tuned recurrent
estimator, its Bayesian-optimised twin, MiniRocket and the naive next-step forecast. With the
preset's ``ensemble_size`` > 1 both recurrent models are seed ensembles, fitted by the tuning's
:func:`~predictors.tuning.final_fit.fit_final`, and every member is scored too."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from predictors.baselines import MiniRocketRidge, NaiveForecaster
from predictors.datasets import CurrentDataset
from predictors.estimator import EnsembleEstimator, Estimator, build_windows
from predictors.study.preset import StudyPreset
from predictors.tuning import TuneSettings, model_display_name, tune
from predictors.tuning.final_fit import fit_final
from predictors.tuning.space import AUGMENT_DIMENSIONS

BASELINE_CLASSIFIER = "MiniRocket"
BASELINE_FORECASTER = "Naive"


@dataclass
class Scored:
    """Outputs of one model on its own test windows, keyed by target sample."""

    keys: np.ndarray
    outputs: np.ndarray  # probabilities (N, K) or predicted currents (N, C)
    targets: np.ndarray  # labels (N,) or next currents (N, C)


def score_estimator(est: Estimator | EnsembleEstimator, ds: CurrentDataset) -> Scored:
    """The estimator's outputs on every test window of its length, each recording normalised
    as the estimator was trained (where its spec has a normalisation per recording)."""
    if est.spec.recording_norm is not None:
        ds = est.spec.recording_norm.apply_dataset(ds)
    X, y, _, keys = build_windows(ds, est.window, est.task, 1, return_keys=True)
    if X.shape[0] == 0:
        raise ValueError(f"the test part has no window of length {est.window}")
    out = est.predict_proba(X) if est.task == "classification" else est.predict(X)
    return Scored(keys, out, y)


@dataclass
class ModelRun:
    """One trained model of the study: its test outputs, training facts and BO summary;
    for a seed ensemble also each member's test outputs and the members' seeds."""

    name: str
    task: str
    scored: Scored
    info: dict[str, Any] = field(default_factory=dict)
    bo: dict[str, Any] | None = None
    estimator: Estimator | EnsembleEstimator | None = None
    members: list[Scored] = field(default_factory=list)
    member_seeds: tuple[int, ...] = ()


def fit_settings(p: StudyPreset, layer: str, task: str, seed: int, **extra: Any) -> TuneSettings:
    """How the study fits one of its recurrent models: the preset's window cap, class
    weights, residual regression and seed ensemble; ``extra`` for the BO study's own."""
    return TuneSettings(
        layer=layer,
        task=task,
        seed=seed,
        max_windows=p.max_train_windows,
        residual=p.residual_regression and task == "regression",
        balanced_classes=bool(p.balanced_classes) and task == "classification",
        ensemble_size=p.ensemble_size,
        **extra,
    )


def _scored_run(
    name: str,
    task: str,
    est: Estimator | EnsembleEstimator,
    ds: CurrentDataset,
    info: dict[str, Any],
    bo: dict[str, Any] | None = None,
) -> ModelRun:
    """The run of a trained model: its test outputs and, for an ensemble, its members'."""
    run = ModelRun(name, task, score_estimator(est, ds), info, bo=bo, estimator=est)
    if isinstance(est, EnsembleEstimator):
        run.members = [score_estimator(m, ds) for m in est.members]
        run.member_seeds = est.spec.ensemble_seeds
        info["ensemble_seeds"] = list(run.member_seeds)
    return run


def hand_tuned_run(
    ds: CurrentDataset, layer: str, task: str, p: StudyPreset, seed: int, out: Path, save: bool
) -> ModelRun:
    """The hand-tuned configuration of the preset, trained once (once per seed for an
    ensemble)."""
    start = time.perf_counter()
    settings = fit_settings(p, layer, task, seed, patience=p.hand_patience)
    augment = p.hand_augment if task == "classification" else None
    est = fit_final(ds, settings, p.hand_tuned, augment=augment)
    name = model_display_name(layer, False)
    if save:
        est.save(out / "estimators" / f"{name}-{task}.safetensors")
    facts = est.spec.info
    info = {
        "epochs": p.hand_tuned.epochs,
        "epochs_trained": facts["epochs_trained"],
        "best_epoch": facts["best_epoch"],
        "val_loss": _finite(facts["best_val_loss"]),
        "wall_s": time.perf_counter() - start,
        "hyperparams": p.hand_tuned.to_dict(),
    }
    if augment is not None and augment.enabled:
        info["augment"] = augment.to_dict()
    return _scored_run(name, task, est, ds, info)


def _hand_spreads(p: StudyPreset, task: str) -> dict[str, float]:
    """The hand-tuned augmentation's spreads as BO's parameters, for the dimensions that the
    space searches and whose range holds them (the others BO draws itself)."""
    if p.hand_augment is None or task != "classification":
        return {}
    out = {}
    for name in AUGMENT_DIMENSIONS:
        lo, hi = getattr(p.space, name)
        value = getattr(p.hand_augment, name.removeprefix("augment_"))
        if lo < hi and lo <= value <= hi:
            out[name] = float(value)
    return out


def bayes_opt_run(
    ds: CurrentDataset,
    layer: str,
    task: str,
    p: StudyPreset,
    seed: int,
    out: Path,
    save: bool,
    hand: ModelRun,
    progress: bool,
) -> ModelRun:
    """The BO twin of ``hand``: a study (resumed up to the preset's trial budget) and its
    best estimator."""
    enqueue: tuple[dict[str, Any], ...] = ()
    if p.enqueue_hand_tuned:  # once per readout the space offers, the twin's own first
        readouts = sorted(p.space.readouts, key=lambda r: r != p.hand_tuned.readout)
        point = {**p.hand_tuned.to_dict(), **_hand_spreads(p, task)}
        enqueue = tuple({**point, "readout": r} for r in readouts)
    settings = fit_settings(
        p,
        layer,
        task,
        seed,
        sampler=p.sampler,
        n_trials=p.n_trials,
        patience=p.bo_patience,
        pruner_warmup_epochs=p.pruner_warmup_epochs,
        enqueue=enqueue,
        trial_ensemble=p.trial_ensemble,
    )
    result = tune(
        ds,
        settings,
        p.space,
        storage=None,
        study_name=f"{layer}-{task}-{p.sampler}-seed{seed}",
        out_dir=out,
        total_trials=p.n_trials,
        save=False,
        progress=False,
    )
    est = result.estimator
    assert est is not None
    name = model_display_name(layer, True)
    if save:
        est.save(out / "estimators" / f"{name}-{task}.safetensors")
    final_epochs = int(est.spec.info.get("epochs_trained", est.spec.hyperparams.epochs))
    hand_epochs = int(hand.info["epochs"])
    bo = {
        "n_trials": result.n_trials,
        "n_complete": result.n_complete,
        "n_pruned": result.n_pruned,
        "n_failed": result.n_failed,
        "best_params": result.best_params,
        "best_hyperparams": result.best_hyperparams.to_dict(),
        "best_val_loss": result.best_value,
        "epochs_trained_total": result.epochs_trained_total,
        "final_epochs": final_epochs,
        "hand_tuned_epochs": hand_epochs,
        "epoch_reduction": 1.0 - final_epochs / hand_epochs,
        "hand_tuned_val_loss": hand.info["val_loss"],
        "wall_s": result.wall_s,
        "sampler": p.sampler,
        "history": result.history,
    }
    info = {
        "epochs": result.best_hyperparams.epochs,
        "epochs_trained": final_epochs,
        "val_loss": result.best_value,
        "hyperparams": result.best_hyperparams.to_dict(),
    }
    return _scored_run(name, task, est, ds, info, bo=bo)


def minirocket_run(ds: CurrentDataset, p: StudyPreset, seed: int, window: int) -> ModelRun:
    """MiniRocket on windows as long as the longest any deep classifier uses (at least 9)."""
    window = max(window, 9)
    t0 = time.perf_counter()
    X, y, _ = build_windows(ds, window, "classification", 0, max_windows=p.minirocket_max_windows)
    clf = MiniRocketRidge(
        n_kernels=p.minirocket_kernels, seed=seed, balanced=bool(p.balanced_classes)
    ).fit(X, y, len(ds.label_names))
    Xt, yt, _, keys = build_windows(ds, window, "classification", 1, return_keys=True)
    probs = clf.predict_proba(Xt)
    info = {
        "window": window,
        "n_kernels": p.minirocket_kernels,
        "n_train_windows": int(X.shape[0]),
        "wall_s": time.perf_counter() - t0,
        "note": "probabilities are the softmax of ridge scores (not calibrated by ridge)",
    }
    return ModelRun(BASELINE_CLASSIFIER, "classification", Scored(keys, probs, yt), info)


def naive_run(ds: CurrentDataset) -> ModelRun:
    """The naive forecast: the next current equals the last."""
    Xt, yt, _, keys = build_windows(ds, 1, "regression", 1, return_keys=True)
    return ModelRun(
        BASELINE_FORECASTER,
        "regression",
        Scored(keys, NaiveForecaster().predict(Xt), yt),
        {"window": 1},
    )


def _finite(v: float) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None
