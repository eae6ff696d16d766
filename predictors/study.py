"""The study as one function: hand-tuned RNN, LSTM and BiLSTM against their Bayesian-optimised
versions, on one data set and one chronological split, with a MiniRocket classifier and the
naive next-step forecast as baselines; results, a report and figures in one folder.

Every model is scored on the same test targets: those whose window fits in the test part for
every model's window length (models may tune their window).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import platform
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from predictors.baselines import MiniRocketRidge, NaiveForecaster
from predictors.datasets import CurrentDataset
from predictors.datasets.atomic import atomic_write
from predictors.estimator import Estimator, HyperParams, build_windows, fit_estimator
from predictors.metrics import classification_report, regression_report
from predictors.models import LAYER_TYPES, TASKS, validate_layer, validate_task
from predictors.training import set_threads
from predictors.tuning import SearchSpace, TuneSettings, model_display_name, tune

#: Data set credit required wherever results on the UR3 log appear.
UR3_CREDIT_LINE = (
    "UR3 CobotOps, Tyrovolas et al., UCI ML Repository 2024, doi:10.24432/C5J891, CC BY 4.0"
)
BASELINE_CLASSIFIER = "MiniRocket"
BASELINE_FORECASTER = "Naive"


@dataclass(frozen=True)
class StudyPreset:
    """Sizes of one run of the study.

    ``hand_tuned`` is the fixed configuration of the hand-tuned twins, trained for its full
    ``epochs`` (``hand_patience=0``, as the study) with the best validation epoch kept;
    BO trials stop early after ``bo_patience`` epochs without improvement;
    ``enqueue_hand_tuned`` makes BO's first trials the hand-tuned configuration, once with
    each readout of the search space.
    ``max_train_windows`` subsamples the training windows evenly (None: all);
    ``samples_per_state`` applies when the data are recorded from the simulator.
    ``balanced_classes`` weights the classification loss by inverse class frequency; None
    turns it on when the rarest training label has under a fifth of the commonest's samples
    (a fault log such as the UR3's protective stops).
    """

    name: str
    hand_tuned: HyperParams
    space: SearchSpace
    n_trials: int
    sampler: str = "gp"
    bo_patience: int = 5
    hand_patience: int = 0
    pruner_warmup_epochs: int = 2
    max_train_windows: int | None = None
    samples_per_state: int = 10_000
    minirocket_kernels: int = 10_000
    minirocket_max_windows: int = 8_000
    residual_regression: bool = False
    enqueue_hand_tuned: bool = False
    balanced_classes: bool | None = None
    notes: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if (
            isinstance(self.n_trials, bool)
            or not isinstance(self.n_trials, int)
            or (self.n_trials < 1)
        ):
            raise ValueError(f"n_trials must be an integer >= 1, got {self.n_trials!r}")
        if self.max_train_windows is not None and self.max_train_windows < 16:
            raise ValueError(
                f"max_train_windows must be None or >= 16, got {self.max_train_windows}"
            )
        if self.samples_per_state < 100:
            raise ValueError(f"samples_per_state must be >= 100, got {self.samples_per_state}")
        if self.minirocket_max_windows < 16:
            raise ValueError(
                f"minirocket_max_windows must be >= 16, got {self.minirocket_max_windows}"
            )

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        d = dataclasses.asdict(self)
        d["space"] = self.space.to_dict()
        d["notes"] = list(self.notes)
        return d


PRESETS: dict[str, StudyPreset] = {
    "quick": StudyPreset(
        name="quick",
        hand_tuned=HyperParams(
            learning_rate=3e-3,
            hidden_size=32,
            num_layers=1,
            dropout=0.1,
            batch_size=64,
            epochs=8,
            optimizer="adam",
            window=20,
        ),
        space=SearchSpace(
            learning_rate=(1e-3, 2e-2),
            hidden_size=(8, 64),
            num_layers=(1, 2),
            dropout=(0.0, 0.3),
            batch_size=(32, 64, 128),
            epochs=(3, 8),
            optimizers=("adam", "adamw", "rmsprop"),
            window=(10, 30),
        ),
        n_trials=5,
        bo_patience=3,
        pruner_warmup_epochs=1,
        max_train_windows=2_000,
        samples_per_state=2_000,
        minirocket_kernels=2_000,
        minirocket_max_windows=2_000,
        notes=(
            "quick preset: hidden sizes 8-64 instead of up to 256, at most 8 epochs, 5 BO "
            "trials per model, and an even subsample of at most 2,000 training windows; "
            "simulator recordings are 2,000 samples per state instead of 10,000",
        ),
    ),
    "full": StudyPreset(
        name="full",
        hand_tuned=HyperParams(
            learning_rate=1e-3,
            hidden_size=256,
            num_layers=1,
            dropout=0.2,
            batch_size=64,
            epochs=40,
            optimizer="adam",
            window=20,
        ),
        space=SearchSpace(
            learning_rate=(1e-4, 1e-2),
            hidden_size=(16, 256),
            num_layers=(1, 3),
            dropout=(0.0, 0.5),
            batch_size=(32, 64, 128, 256),
            epochs=(10, 40),
            optimizers=("adam", "adamw", "rmsprop", "sgd"),
            window=(10, 60),
        ),
        n_trials=30,
        bo_patience=6,
        pruner_warmup_epochs=3,
        notes=("full preset: the study's hand-tuned size (hidden 256, 40 epochs), 30 BO trials",),
    ),
}


def get_preset(preset: str | StudyPreset) -> StudyPreset:
    """A preset by name (``"quick"`` or ``"full"``) or the given object."""
    if isinstance(preset, StudyPreset):
        return preset
    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {sorted(PRESETS)}, got {preset!r}")
    return PRESETS[preset]


# --------------------------------------------------------------------------------------
# Data
# --------------------------------------------------------------------------------------
def load_data(
    data: str | os.PathLike | CurrentDataset,
    *,
    seed: int = 0,
    samples_per_state: int = 10_000,
    cache_dir: str | os.PathLike | None = None,
    progress: bool = True,
) -> CurrentDataset:
    """``"study"`` records the study protocol from the simulator (cached as
    ``cache_dir/dataset.npz`` when given), ``"ur3"`` loads the UR3 CobotOps log, anything else
    is a log file (CSV, Parquet, NPZ) or a saved data set."""
    from predictors.datasets import load_current_log, load_ur3_cobotops, record_study_dataset

    if isinstance(data, CurrentDataset):
        return data
    text = os.fspath(data)
    if text == "ur3":
        return load_ur3_cobotops()
    if text == "study":
        cache = Path(cache_dir) / "dataset.npz" if cache_dir is not None else None
        if cache is not None and cache.is_file():
            ds = CurrentDataset.load(cache)
            meta = ds.meta
            if meta.get("seed") == seed and meta.get("samples_per_state") == samples_per_state:
                return ds
        ds = record_study_dataset(seed=seed, samples_per_state=samples_per_state, progress=progress)
        if cache is not None:
            ds.save(cache)
        return ds
    return load_current_log(text)


def describe_data(ds: CurrentDataset) -> dict[str, Any]:
    """Provenance of a data set for results.json (sizes, rates, names, source, credit)."""
    meta = ds.meta or {}
    out = {
        "source": meta.get("source"),
        "n_samples": len(ds),
        "n_train": int((ds.split == 0).sum()),
        "n_test": int((ds.split == 1).sum()),
        "sample_rate_hz": ds.sample_rate_hz,
        "channel_names": list(ds.channel_names),
        "label_names": list(ds.label_names),
        "n_segments": ds.n_segments,
        "labelled": ds.y is not None,
    }
    for key in (
        "seed",
        "samples_per_state",
        "filter",
        "env_config",
        "path",
        "sha256",
        "dropped_rows",
        "label_column",
    ):
        if key in meta:
            out[key] = meta[key]
    if _is_ur3(ds):
        out["credit"] = UR3_CREDIT_LINE
    return out


def _is_ur3(ds: CurrentDataset) -> bool:
    meta = ds.meta or {}
    text = " ".join(str(meta.get(k, "")) for k in ("source", "credit", "path")).lower()
    return "ur3" in text or "cobotops" in text


# --------------------------------------------------------------------------------------
# Scoring on common targets
# --------------------------------------------------------------------------------------
@dataclass
class _Scored:
    """Outputs of one model on its own test windows, keyed by target sample."""

    keys: np.ndarray
    outputs: np.ndarray  # probabilities (N, K) or predicted currents (N, C)
    targets: np.ndarray  # labels (N,) or next currents (N, C)


def _score_estimator(est: Estimator, ds: CurrentDataset) -> _Scored:
    X, y, _, keys = build_windows(ds, est.window, est.task, 1, return_keys=True)
    if X.shape[0] == 0:
        raise ValueError(f"the test part has no window of length {est.window}")
    out = est.predict_proba(X) if est.task == "classification" else est.predict(X)
    return _Scored(keys, out, y)


def _restrict(scored: _Scored, common: np.ndarray) -> _Scored:
    idx = np.searchsorted(scored.keys, common)
    return _Scored(common, scored.outputs[idx], scored.targets[idx])


def _common_keys(items: Sequence[_Scored]) -> np.ndarray:
    common = items[0].keys
    for s in items[1:]:
        common = np.intersect1d(common, s.keys, assume_unique=True)
    return common


@dataclass
class _ModelRun:
    name: str
    task: str
    scored: _Scored
    info: dict[str, Any] = field(default_factory=dict)
    bo: dict[str, Any] | None = None
    estimator: Estimator | None = None


# --------------------------------------------------------------------------------------
# The study
# --------------------------------------------------------------------------------------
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
    runs: list[_ModelRun] = []
    from tqdm.auto import tqdm

    jobs = [(layer, task) for layer in layers for task in tasks]
    bar = tqdm(total=len(jobs) * 2, desc="study models", unit="model", disable=not progress)
    with bar:
        for layer, task in jobs:
            runs.append(_hand_tuned(ds, layer, task, p, seed, out, save_estimators))
            bar.update(1)
            runs.append(
                _bayes_opt(ds, layer, task, p, seed, out, save_estimators, runs[-1], progress)
            )
            bar.update(1)
    if baselines and "classification" in tasks:
        deep_windows = [
            r.estimator.window
            for r in runs
            if r.task == "classification" and r.estimator is not None
        ]
        runs.append(_minirocket(ds, p, seed, max(deep_windows)))
        set_threads(n_threads)  # scikit-learn's thread-pool limits may have changed torch's
    if baselines and "regression" in tasks:
        runs.append(_naive(ds))

    results = _assemble(ds, runs, p, seed, notes, layers, tasks, time.perf_counter() - start)
    results["meta"]["machine"]["torch_threads"] = n_threads
    _write_results(results, out)
    if figures:
        results["meta"]["figures"] = _figures(ds, runs, results, out, seed)
        _write_results(results, out)
    return results


def _write_results(results: dict[str, Any], out: Path) -> None:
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


def _hand_tuned(
    ds: CurrentDataset, layer: str, task: str, p: StudyPreset, seed: int, out: Path, save: bool
) -> _ModelRun:
    fit = fit_estimator(
        ds,
        layer,
        task,
        p.hand_tuned,
        seed=seed,
        max_windows=p.max_train_windows,
        train_overrides={
            "patience": p.hand_patience,
            "balanced_classes": bool(p.balanced_classes) and task == "classification",
        },
        residual=p.residual_regression and task == "regression",
        desc=f"{model_display_name(layer, False)} {task}",
    )
    name = model_display_name(layer, False)
    if save:
        fit.estimator.save(out / "estimators" / f"{name}-{task}.safetensors")
    info = {
        "epochs": p.hand_tuned.epochs,
        "epochs_trained": fit.train.epochs_trained,
        "best_epoch": fit.train.best_epoch,
        "val_loss": _finite(fit.train.best_val_loss),
        "wall_s": fit.train.wall_s,
        "hyperparams": p.hand_tuned.to_dict(),
    }
    return _ModelRun(name, task, _score_estimator(fit.estimator, ds), info, estimator=fit.estimator)


def _bayes_opt(
    ds: CurrentDataset,
    layer: str,
    task: str,
    p: StudyPreset,
    seed: int,
    out: Path,
    save: bool,
    hand: _ModelRun,
    progress: bool,
) -> _ModelRun:
    enqueue: tuple[dict[str, Any], ...] = ()
    if p.enqueue_hand_tuned:  # once per readout the space offers, the twin's own first
        readouts = sorted(p.space.readouts, key=lambda r: r != p.hand_tuned.readout)
        enqueue = tuple({**p.hand_tuned.to_dict(), "readout": r} for r in readouts)
    settings = TuneSettings(
        layer=layer,
        task=task,
        sampler=p.sampler,
        n_trials=p.n_trials,
        seed=seed,
        patience=p.bo_patience,
        pruner_warmup_epochs=p.pruner_warmup_epochs,
        max_windows=p.max_train_windows,
        residual=p.residual_regression and task == "regression",
        balanced_classes=bool(p.balanced_classes) and task == "classification",
        enqueue=enqueue,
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
    return _ModelRun(name, task, _score_estimator(est, ds), info, bo=bo, estimator=est)


def _minirocket(ds: CurrentDataset, p: StudyPreset, seed: int, window: int) -> _ModelRun:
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
    return _ModelRun(BASELINE_CLASSIFIER, "classification", _Scored(keys, probs, yt), info)


def _naive(ds: CurrentDataset) -> _ModelRun:
    Xt, yt, _, keys = build_windows(ds, 1, "regression", 1, return_keys=True)
    return _ModelRun(
        BASELINE_FORECASTER,
        "regression",
        _Scored(keys, NaiveForecaster().predict(Xt), yt),
        {"window": 1},
    )


def _finite(v: float) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


def _assemble(
    ds: CurrentDataset,
    runs: list[_ModelRun],
    p: StudyPreset,
    seed: int,
    notes: list[str],
    layers: Sequence[str],
    tasks: Sequence[str],
    wall_s: float,
) -> dict[str, Any]:
    results: dict[str, Any] = {}
    names = []
    for r in runs:
        if r.name not in names:
            names.append(r.name)
    n_targets = {}
    for task in tasks:
        task_runs = [r for r in runs if r.task == task]
        common = _common_keys([r.scored for r in task_runs])
        if common.size == 0:
            raise ValueError(f"no test target is shared by every {task} model")
        n_targets[task] = int(common.size)
        for r in task_runs:
            s = _restrict(r.scored, common)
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


# --------------------------------------------------------------------------------------
# Figures and report
# --------------------------------------------------------------------------------------
def _figures(
    ds: CurrentDataset, runs: list[_ModelRun], results: dict[str, Any], out: Path, seed: int
) -> list[str]:
    from predictors import figures_models as fm

    written: list[str] = []
    fig_dir = out / "figures"
    reg = [r for r in runs if r.task == "regression"]
    if reg:
        actual = reg[0].scored.targets
        preds = {
            r.name: r.scored.outputs
            for r in reg
            if r.name.startswith("BO-") or r.name == BASELINE_FORECASTER
        }
        written.append(
            str(
                fm.plot_prediction_vs_actual(
                    actual,
                    preds,
                    ds.channel_names,
                    fig_dir / "fig5_prediction_vs_actual.png",
                    sample_rate_hz=ds.sample_rate_hz,
                    title="Next-step current on the test part (Fig. 5)" + _credit_suffix(ds),
                )
            )
        )
    cls = [r for r in runs if r.task == "classification"]
    if cls:
        hand = {
            r.name: results[r.name]["classification"]["confusion"]
            for r in cls
            if not r.name.startswith("BO-")
        }
        bo = {
            r.name: results[r.name]["classification"]["confusion"]
            for r in cls
            if r.name.startswith("BO-")
        }
        if hand:
            written.append(
                str(
                    fm.plot_confusion_matrices(
                        hand,
                        ds.label_names,
                        fig_dir / "fig6_confusion_hand_tuned.png",
                        title="Hand-tuned models and MiniRocket (Fig. 6)" + _credit_suffix(ds),
                    )
                )
            )
        if bo:
            written.append(
                str(
                    fm.plot_confusion_matrices(
                        bo,
                        ds.label_names,
                        fig_dir / "fig7_confusion_bo.png",
                        title="Bayesian-optimised models (Fig. 7)" + _credit_suffix(ds),
                    )
                )
            )
    histories = {f"{r.name} {r.task}": r.bo["history"] for r in runs if r.bo}
    if histories:
        ref = {f"{r.name} {r.task}": r.bo["hand_tuned_val_loss"] for r in runs if r.bo}
        written.append(
            str(fm.plot_bo_history(histories, fig_dir / "bo_history.png", reference=ref))
        )
    fig4 = _figure4(ds, fig_dir / "fig4_raw_vs_filtered.png", seed)
    if fig4:
        written.append(fig4)
    return written


def _credit_suffix(ds: CurrentDataset) -> str:
    return "\nData: " + UR3_CREDIT_LINE if _is_ur3(ds) else ""


def _figure4(ds: CurrentDataset, path: Path, seed: int) -> str | None:
    """Raw vs. filtered currents (Fig. 4): only for simulator data, where raw samples exist."""
    if (ds.meta or {}).get("source") != "simulator":
        return None
    try:
        from predictors.datasets import record_raw_currents
        from predictors.figures_data import plot_raw_vs_filtered
    except ImportError:
        return None
    env_kwargs = ds.meta.get("env_kwargs") or None
    try:
        raw, rate, channels = record_raw_currents("S2", n_steps=3, seed=seed, env_kwargs=env_kwargs)
    except (RuntimeError, ValueError) as err:  # the figure must not cost the results
        print(f"fig. 4 skipped: cannot record raw currents ({err})")
        return None
    return str(plot_raw_vs_filtered(raw, rate, (4, 8, 12), path, channel_names=channels))


def _fmt(v: Any, digits: int = 4) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def render_report(results: dict[str, Any]) -> str:
    """The Markdown report of a results dict."""
    meta = results["meta"]
    data = meta["data"]
    names = meta["models"]
    lines = [
        f"# Study report: preset `{meta['preset']['name']}`, seed {meta['seed']}",
        "",
        f"Data: {data.get('source')} - {data['n_samples']} samples x "
        f"{len(data['channel_names'])} channels at {data['sample_rate_hz']:.4g} Hz "
        f"(train {data['n_train']}, test {data['n_test']}, {data['n_segments']} segments).",
    ]
    if data.get("credit"):
        lines += ["", f"Data set credit: {data['credit']}."]
    lines += [
        "",
        f"Scoring: {meta['scoring']}; test targets: {meta['n_test_targets']}.",
        f"Wall time: {meta['wall_s']:.0f} s with {meta['machine'].get('torch_threads')} torch "
        f"thread(s) on {meta['machine']['cpus']} CPUs.",
        "",
    ]
    for note in meta["notes"]:
        lines.append(f"- {note}")
    if "classification" in meta["tasks"]:
        lines += [
            "",
            "## State classification (test part)",
            "",
            "| model | accuracy | incorrect | balanced acc. | macro F1 | ECE |",
            "|---|---|---|---|---|---|",
        ]
        for n in names:
            c = results[n].get("classification")
            if c:
                lines.append(
                    f"| {n} | {_fmt(c['accuracy'])} | {c['n_incorrect']} | "
                    f"{_fmt(c['balanced_accuracy'])} | {_fmt(c['macro_f1'])} | "
                    f"{_fmt(c['ece'])} |"
                )
    if "regression" in meta["tasks"]:
        chans = data["channel_names"]
        lines += [
            "",
            "## Next-step current regression (test part)",
            "",
            "RMSE and MAE in the currents' unit; R² per joint.",
            "",
            "| model | "
            + " | ".join(f"{c} RMSE / MAE / R²" for c in chans)
            + " | mean R² | mean R² - naive |",
            "|---|" + "---|" * (len(chans) + 2),
        ]
        for n in names:
            r = results[n].get("regression")
            if r:
                cells = [
                    f"{_fmt(r[c]['rmse'])} / {_fmt(r[c]['mae'])} / {_fmt(r[c]['r2'])}"
                    for c in chans
                ]
                lines.append(
                    f"| {n} | " + " | ".join(cells) + f" | "
                    f"{_fmt(results[n]['regression_mean']['r2'])} | "
                    f"{_fmt(results[n].get('r2_over_naive'))} |"
                )
    bo_rows = [
        (n, t, results[n]["bo"]["per_task"][t])
        for n in names
        if "bo" in results[n]
        for t in results[n]["bo"]["per_task"]
    ]
    if bo_rows:
        lines += [
            "",
            "## Bayesian optimisation",
            "",
            "Final epochs: epochs the selected model trained (early stopping); the "
            "hand-tuned twin trains its fixed epochs. Total epochs: over all trials.",
            "",
            "| model | task | trials (done / pruned / failed) | best val. loss | "
            "hand-tuned val. loss | final epochs | hand-tuned epochs | epoch cut | "
            "total epochs | wall s | best parameters |",
            "|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for n, t, b in bo_rows:
            params = ", ".join(
                f"{k}={_fmt(v, 3) if isinstance(v, float) else v}"
                for k, v in b["best_params"].items()
            )
            lines.append(
                f"| {n} | {t} | {b['n_complete']} / {b['n_pruned']} / {b['n_failed']} | "
                f"{_fmt(b['best_val_loss'])} | {_fmt(b['hand_tuned_val_loss'])} | "
                f"{b['final_epochs']} | {b['hand_tuned_epochs']} | "
                f"{100 * b['epoch_reduction']:.1f} % | {b['epochs_trained_total']} | "
                f"{b['wall_s']:.0f} | {params} |"
            )
    figs = meta.get("figures") or []
    if figs:
        lines += ["", "## Figures", ""]
        for f in figs:
            rel = Path(f).name
            lines.append(f"- ![{rel}](figures/{rel})")
    lines.append("")
    return "\n".join(lines)
