"""Fitting an estimator: data sets to a trained :class:`~predictors.inference.Estimator`,
with the scaling from the training rows, windows for the task, the chronological validation
split with a gap against overlapping windows, and the data sets' filter and sensor facts in
its spec; with ``hyperparams.recording_norm``, each recording is first normalised on its own
(:class:`~predictors.scaling.RecordingNorm`); with ``augment``, the training batches are seen
as other robots' (:mod:`predictors.augment`); :func:`fit_ensemble` trains one such estimator
per seed and averages them."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from predictors.augment import AugmentConfig, Augmenter
from predictors.datasets import CurrentDataset
from predictors.datasets.splits import validation_parts, validation_rotation_count
from predictors.ensemble import EnsembleEstimator, ensemble_of
from predictors.estimator_spec import EstimatorSpec
from predictors.hyperparams import HyperParams
from predictors.inference import Estimator
from predictors.models import ModelConfig, validate_layer, validate_task
from predictors.scaling import RecordingNorm, as_dataset_list, fit_scaling
from predictors.task_windows import build_windows, overlap_gap
from predictors.training import EpochCallback, TrainResult, train_model


def _dataset_facts(
    ds: CurrentDataset,
) -> tuple[int | None, str | None, int | None, tuple[str, ...]]:
    """Filter block length, sensor mode, self-calibration reference steps and the channels
    whose jitter follows the averaged ones, of a data set."""
    meta = ds.meta or {}
    filt = meta.get("filter")
    n = filt.get("n") if isinstance(filt, dict) else meta.get("filter_n")
    jitter = tuple(str(c) for c in filt.get("jitter") or ()) if isinstance(filt, dict) else ()
    env = meta.get("env_config") if isinstance(meta.get("env_config"), dict) else {}
    mode = env.get("sensor_mode", meta.get("sensor_mode"))
    calibration = meta.get("self_calibration")
    steps = calibration.get("reference_steps") if isinstance(calibration, dict) else None
    return (
        int(n) if isinstance(n, int | np.integer) else None,
        str(mode) if mode is not None else None,
        int(steps) if isinstance(steps, int | np.integer) else None,
        jitter,
    )


@dataclass
class FitResult:
    """A fitted estimator and its training record."""

    estimator: Estimator
    train: TrainResult


def fit_estimator(
    datasets: CurrentDataset | Sequence[CurrentDataset],
    layer: str,
    task: str,
    hyperparams: HyperParams,
    *,
    seed: int = 0,
    max_windows: int | None = None,
    train_overrides: dict[str, Any] | None = None,
    residual: bool = False,
    callback: EpochCallback | None = None,
    progress: bool = False,
    desc: str | None = None,
    augment: AugmentConfig | None = None,
) -> FitResult:
    """Train an estimator on the training part (split 0) of ``datasets``.

    The validation split is the chronological tail of each training segment, or the data
    sets' validation groups; scaling comes from the fitting rows (with rotated validation
    groups, from all training rows; after the normalisation per recording, whose prior is the
    raw training rows' statistics). ``max_windows`` subsamples the training windows evenly.
    ``augment`` (classification only) draws robot-to-robot variation for every training
    batch, seeded with ``seed``; off (None or all spreads 0), the fit is exactly as without.
    """
    layer = validate_layer(layer)
    task = validate_task(task)
    if augment is not None and not isinstance(augment, AugmentConfig):
        raise ValueError(f"augment must be None or an AugmentConfig, got {augment!r}")
    augmenting = augment is not None and augment.enabled
    if augmenting and task != "classification":
        raise ValueError(f"augment needs task='classification' (its targets), got task={task!r}")
    items = as_dataset_list(datasets)
    if task == "classification" and any(ds.y is None for ds in items):
        raise ValueError("task='classification' needs labelled data sets (y is None)")
    recording_norm = None
    if hyperparams.recording_norm != "none":
        recording_norm = RecordingNorm(hyperparams.recording_norm, fit_scaling(items))
        items = [recording_norm.apply_dataset(ds) for ds in items]
    parts = [validation_parts(ds) for ds in items]
    overrides = dict(train_overrides or {})
    if any(p is not None for p in parts):  # validation by whole groups of the training part
        fit_items = [ds if p is None else p[0] for ds, p in zip(items, parts, strict=True)]
        # with rotated validation groups, from the whole training part: one scaling whichever
        # rotation validates, so that the members of a seed ensemble share it
        scaling = fit_scaling(items if validation_rotation_count(items) > 1 else fit_items)
        X, y, _, keys = build_windows(
            fit_items, hyperparams.window, task, 0, max_windows=max_windows, return_keys=True
        )
        Xv, yv, _ = build_windows(
            [p[1] for p in parts if p is not None], hyperparams.window, task, 0
        )
        if X.shape[0] < 4 or Xv.shape[0] < 1:
            raise ValueError(
                f"{X.shape[0]} training and {Xv.shape[0]} validation windows of length "
                f"{hyperparams.window}: too few"
            )
        # one group whose tail is the validation windows: train_model's chronological split
        # then takes exactly them, with no gap (other recordings, no overlap)
        n_windows = X.shape[0]
        X, y = np.concatenate([X, Xv]), np.concatenate([y, yv])
        groups = np.zeros(X.shape[0], dtype=np.int64)
        gap = 0
        overrides["val_fraction"] = Xv.shape[0] / X.shape[0]
    else:
        scaling = fit_scaling(items)
        X, y, groups, keys = build_windows(
            items, hyperparams.window, task, 0, max_windows=max_windows, return_keys=True
        )
        if X.shape[0] < 4:
            raise ValueError(
                f"only {X.shape[0]} training windows of length {hyperparams.window}: too few"
            )
        n_windows = X.shape[0]
        val_fraction = hyperparams.train_config(seed=seed, **overrides).val_fraction
        gap = overlap_gap(groups, keys, X.shape[1], val_fraction)
    Xs = scaling.apply(X)
    ys = y if task == "classification" else scaling.apply(y)
    first = items[0]
    n_ch = first.n_channels
    model_cfg = ModelConfig(
        layer=layer,
        task=task,
        n_inputs=n_ch,
        n_outputs=len(first.label_names) if task == "classification" else n_ch,
        hidden_size=hyperparams.hidden_size,
        num_layers=hyperparams.num_layers,
        dropout=hyperparams.dropout,
        residual=residual,
        readout=hyperparams.readout,
        input_diff=hyperparams.input_diff,
        **hyperparams.front_end_kwargs(),
    )
    train_cfg = hyperparams.train_config(seed=seed, **overrides)
    extra: dict[str, Any] = {}
    if augmenting:  # passed only when on, so that a fit without is the same call as before
        center = [m / s for m, s in zip(scaling.mean, scaling.std, strict=True)]
        extra["augment"] = Augmenter(augment, center, seed=seed)
    result = train_model(
        model_cfg,
        Xs,
        ys,
        train_cfg,
        groups=groups,
        gap=gap,
        callback=callback,
        progress=progress,
        desc=desc or f"{layer} {task}",
        **extra,
    )
    filter_n, sensor_mode, reference_steps, jitter = _dataset_facts(first)
    spec = EstimatorSpec(
        model=model_cfg,
        hyperparams=hyperparams,
        scaling=scaling,
        channel_names=tuple(first.channel_names),
        label_names=tuple(first.label_names),
        sample_rate_hz=float(first.sample_rate_hz),
        filter_n=filter_n,
        sensor_mode=sensor_mode,
        reference_steps=reference_steps,
        jitter=jitter,
        recording_norm=recording_norm,
        info={
            "seed": seed,
            "best_epoch": result.best_epoch,
            "epochs_trained": result.epochs_trained,
            "best_val_loss": result.best_val_loss if math.isfinite(result.best_val_loss) else None,
            "n_train_windows": int(n_windows),
            "train_overrides": dict(train_overrides or {}),
            "source": (first.meta or {}).get("source"),
            **({"augment": augment.to_dict()} if augmenting else {}),
        },
    )
    return FitResult(Estimator(result.model, spec), result)


def fit_ensemble(
    datasets: CurrentDataset | Sequence[CurrentDataset],
    layer: str,
    task: str,
    hyperparams: HyperParams,
    *,
    seeds: Sequence[int] = (0, 1, 2),
    **kwargs: Any,
) -> tuple[EnsembleEstimator, list[FitResult]]:
    """One :func:`fit_estimator` per seed (``kwargs`` passed on), joined into an ensemble
    that averages their outputs; returns it with each member's fit."""
    seeds = tuple(seeds)
    if len(seeds) < 2 or len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds must be two or more distinct integers >= 0, got {seeds!r}")
    fits = [fit_estimator(datasets, layer, task, hyperparams, seed=s, **kwargs) for s in seeds]
    return ensemble_of([f.estimator for f in fits]), fits
