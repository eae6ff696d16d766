"""``scara-pdm tune`` and ``scara-pdm study``: Bayesian optimisation and the study's comparison."""

from __future__ import annotations

import argparse
import dataclasses
import json
import os

from predictors.cli import integer_at_least, integer_in, positive_seconds
from predictors.dataset_cli import (
    add_log_options,
    add_split_options,
    log_options,
    split_options,
    window_range,
)
from predictors.limits import MAX_SAMPLES_PER_STATE
from predictors.tuning.settings import MAX_ENSEMBLE_SIZE

#: The most torch threads a command takes: the machine's CPUs (more only slow it down).
MAX_THREADS = os.cpu_count() or 1
THREADS_HELP = (
    f"torch threads, 1..{MAX_THREADS} (this machine's CPUs; default: the CPUs not busy, at most 8)"
)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``tune`` and ``study`` to ``scara-pdm``."""
    tune = subparsers.add_parser(
        "tune",
        help="Bayesian-optimise one estimator's hyper-parameters (Optuna) and save the best",
        description=(
            "Run trials of an Optuna study (created or resumed) and save the best estimator. "
            "Any number of processes, here (--workers) or on other machines, may work on one "
            "study: give them the same --storage URL and --study-name."
        ),
    )
    tune.add_argument(
        "--data",
        default="study",
        help="'study' (record the simulator's study protocol), 'ur3' (the UR3 "
        "CobotOps log), or a data set / log file (.npz, .csv, .parquet)",
    )
    tune.add_argument("--model", default="lstm", choices=("rnn", "lstm", "bilstm"))
    tune.add_argument(
        "--task",
        default="classification",
        choices=("classification", "regression", "health"),
        help="classification or regression (the study's estimators), or health: the health "
        "estimator (per-joint wear, RUL, obstruction) on a data set of "
        "'scara-pdm dataset --protocol maintenance' given as --data FILE.npz",
    )
    tune.add_argument("--sampler", default="gp", choices=("gp", "tpe", "random"))
    tune.add_argument(
        "--n-trials",
        "--trials",
        type=integer_at_least(0),
        default=20,
        help="trials to run in this call, shared among --workers (default 20); "
        "0: only save the best estimator of the study so far",
    )
    tune.add_argument(
        "--total-trials",
        type=integer_at_least(1),
        default=None,
        help="instead: run only what the study lacks to have this many finished",
    )
    tune.add_argument(
        "--storage",
        default=None,
        help="Optuna storage URL (sqlite:///f.db, postgresql://user@host/db) or a "
        ".db/.journal file; default: OUT/optuna.db",
    )
    tune.add_argument(
        "--journal",
        default=None,
        metavar="PATH",
        help="use Optuna's journal file at PATH as the storage",
    )
    tune.add_argument(
        "--study-name",
        default=None,
        help="default: MODEL-TASK-SAMPLER, e.g. lstm-classification-gp",
    )
    tune.add_argument(
        "--workers",
        type=integer_at_least(1),
        default=1,
        help="local worker processes (default 1)",
    )
    tune.add_argument("--out", default="runs/tune", help="output folder (default runs/tune)")
    tune.add_argument(
        "--space",
        default="full",
        choices=("quick", "full"),
        help="search space of that study preset (default full); with --task health: quick "
        "(a tiny one, for tests) or full (predictors.health.tuning.HealthSearchSpace)",
    )
    tune.add_argument(
        "--readouts",
        default=None,
        help="comma-separated readouts to search, of last,last_mean (default: "
        "the space's, last: the study's Eq. 4)",
    )
    tune.add_argument(
        "--input-diff",
        default=None,
        choices=("no", "yes", "search"),
        help="feed the cell each sample's change too: no, yes, or let BO choose "
        "(default: the space's, no)",
    )
    tune.add_argument("--seed", type=integer_at_least(0), default=0)
    tune.add_argument(
        "--patience", type=integer_at_least(0), default=5, help="early-stopping patience [epochs]"
    )
    tune.add_argument(
        "--max-windows",
        type=integer_at_least(16),
        default=None,
        help="evenly subsample the training windows to at most this many",
    )
    tune.add_argument(
        "--residual",
        action="store_true",
        help="regression: predict the change from the last sample",
    )
    tune.add_argument(
        "--balanced",
        action="store_true",
        help="classification: weight the loss by inverse class frequency",
    )
    tune.add_argument(
        "--heartbeat-interval", type=integer_at_least(1), default=10, help="RDB heartbeat [s]"
    )
    tune.add_argument(
        "--grace-period",
        type=integer_at_least(1),
        default=30,
        help="RDB: a RUNNING trial without heartbeat for this long fails [s]",
    )
    tune.add_argument(
        "--max-retry",
        type=integer_at_least(0),
        default=2,
        help="re-queue a dead worker's trial at most this often",
    )
    tune.add_argument(
        "--timeout", type=positive_seconds, default=None, help="stop after this many seconds"
    )
    tune.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"))
    tune.add_argument(
        "--threads",
        type=integer_in(1, MAX_THREADS),
        default=None,
        help=THREADS_HELP,
    )
    tune.add_argument(
        "--no-estimator",
        action="store_true",
        help="do not build and save the best estimator (for extra workers)",
    )
    tune.add_argument("--no-progress", action="store_true", help="no progress bars")
    tune.add_argument(
        "--windows",
        type=window_range,
        default=None,
        metavar="MIN-MAX",
        help="window lengths BO searches [samples] (default: the space's)",
    )
    tune.add_argument(
        "--fold",
        type=integer_at_least(0),
        default=0,
        help="with --cv leave-one-group-out or group-kfold:K: tune on this fold's training "
        "part (default 0)",
    )
    add_model_options(tune)
    add_ensemble_option(tune, "the best trial's final fit")
    add_log_options(tune)
    add_split_options(tune)
    tune.set_defaults(func=_run_tune)

    study = subparsers.add_parser(
        "study",
        help="the study: hand-tuned vs. Bayesian-optimised RNN / LSTM / BiLSTM, with baselines",
        description=(
            "Train the hand-tuned RNN, LSTM and BiLSTM and their BO versions on one split, "
            "with MiniRocket and the naive forecast as baselines; write results.json, report.md "
            "and figures into --out."
        ),
    )
    study.add_argument("--preset", default="quick", choices=("quick", "full"))
    study.add_argument(
        "--data",
        default="study",
        help="'study', 'ur3', or a data set / log file (.npz, .csv, .parquet)",
    )
    study.add_argument("--out", default="runs/study", help="output folder (default runs/study)")
    study.add_argument("--seed", type=integer_at_least(0), default=0)
    study.add_argument(
        "--layers", default="rnn,lstm,bilstm", help="comma-separated subset of rnn,lstm,bilstm"
    )
    study.add_argument(
        "--tasks",
        default="classification,regression",
        help="comma-separated subset of classification,regression",
    )
    study.add_argument(
        "--threads",
        type=integer_in(1, MAX_THREADS),
        default=None,
        help=THREADS_HELP,
    )
    study.add_argument(
        "--n-trials",
        "--trials",
        type=integer_at_least(1),
        default=None,
        help="override the preset's BO trials per model",
    )
    study.add_argument(
        "--max-windows",
        type=integer_at_least(16),
        default=None,
        help="override the preset's cap on training windows (an even subsample)",
    )
    study.add_argument(
        "--samples-per-state",
        type=integer_in(100, MAX_SAMPLES_PER_STATE),
        default=None,
        help=f"override the preset's filtered samples per state, 100..{MAX_SAMPLES_PER_STATE:,} "
        "(--data study only)",
    )
    study.add_argument(
        "--windows",
        type=window_range,
        default=None,
        metavar="MIN-MAX",
        help="window lengths BO searches [samples]; the hand-tuned window is clipped into it "
        "(default: the preset's, quick 10-30)",
    )
    study.add_argument("--no-figures", action="store_true")
    study.add_argument("--no-progress", action="store_true")
    add_model_options(study)
    add_ensemble_option(study, "each recurrent model (the hand-tuned twins and BO's)")
    add_log_options(study)
    add_split_options(study)
    study.set_defaults(func=_run_study)


def add_model_options(parser: argparse.ArgumentParser) -> None:
    """What BO may put in front of the recurrent cell (for logs whose windows must span
    several electrical periods): the front-end and the normalisation per recording; and the
    training-time augmentation that makes each training window look like another robot's."""
    parser.add_argument(
        "--front-end",
        choices=("off", "search"),
        default="off",
        help="strided 1-D convolutions before the cell: off (the study's Eq. 4), or searched by "
        "BO (off, 16 or 32 channels, stride 2-8, kernel 4-16, 1-2 layers); widen --windows "
        "with it (default off)",
    )
    parser.add_argument(
        "--recording-norm",
        choices=("none", "center", "standardize", "search"),
        default="none",
        help="causal normalisation per recording before the scaling (running mean, or mean "
        "and sd, of the recording so far), or searched by BO; it hurts where each recording "
        "holds one class, whose level it takes out (default none)",
    )
    parser.add_argument(
        "--augment",
        choices=("off", "search"),
        default="off",
        help="robot-to-robot variation of the training windows (per window and channel a "
        "random gain and offset; classification only): off, or its spreads searched by BO "
        "(log-gain sd 0-1, offset sd 0-0.5 training sds); nothing changes at inference "
        "(default off)",
    )


def add_ensemble_option(parser: argparse.ArgumentParser, what: str) -> None:
    """``--ensemble-seeds K``: fit ``what`` as a seed ensemble of K networks."""
    parser.add_argument(
        "--ensemble-seeds",
        default="1",
        metavar="K",
        help=f"fit {what} as K networks with seeds SEED, SEED+1, ... whose outputs are "
        f"averaged, in one estimator file; K times the final fit's time, 1..{MAX_ENSEMBLE_SIZE} "
        "(default 1: one network)",
    )
    parser.add_argument(
        "--trial-ensembles",
        action="store_true",
        help="with --ensemble-seeds K >= 2: every BO trial trains and scores the whole "
        "ensemble (the mean of its members' validation losses; K times a trial's time), and the "
        "best trial's members are the final fit",
    )


def trial_ensembles(args: argparse.Namespace) -> bool:
    """``--trial-ensembles``, refused in one line without ``--ensemble-seeds`` K >= 2."""
    if args.trial_ensembles and ensemble_seeds(args) < 2:
        raise ValueError(
            f"--trial-ensembles needs --ensemble-seeds >= 2 (the ensemble each trial trains), "
            f"got {args.ensemble_seeds!r}"
        )
    return bool(args.trial_ensembles)


def ensemble_seeds(args: argparse.Namespace) -> int:
    """The ``--ensemble-seeds`` count, refused in one line unless an integer in range (checked
    before anything is read or written)."""
    text = str(args.ensemble_seeds).strip()
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or not 1 <= value <= MAX_ENSEMBLE_SIZE:
        raise ValueError(
            f"--ensemble-seeds must be an integer in 1..{MAX_ENSEMBLE_SIZE}, got "
            f"{args.ensemble_seeds!r}"
        )
    return value


def with_model_options(space, args: argparse.Namespace):
    """``space`` with the --front-end, --recording-norm and --augment choices."""
    return space.with_model_options(args.front_end, args.recording_norm).with_augment(args.augment)


def _split(text: str) -> list[str]:
    return [t.strip() for t in text.split(",") if t.strip()]


def _run_tune(args: argparse.Namespace) -> int:
    n_members = ensemble_seeds(args)
    if args.task == "health":
        if trial_ensembles(args):
            raise ValueError(
                "--trial-ensembles applies to --task classification or regression; with --task "
                "health, --ensemble-seeds K fits the best trial's point K times"
            )
        return _run_health_tune(args, n_members)
    from predictors.study import PRESETS, load_data  # torch: loaded by the command, not --help
    from predictors.training import set_threads
    from predictors.tuning import TuneSettings, check_tune_inputs, tune

    if args.storage is not None and args.journal is not None:
        raise ValueError("give either --storage or --journal, not both")
    storage = f"journal:{args.journal}" if args.journal is not None else args.storage
    set_threads(args.threads)
    preset = PRESETS[args.space]
    space = preset.space
    if args.readouts is not None:
        space = dataclasses.replace(space, readouts=tuple(_split(args.readouts)))
    if args.input_diff is not None:
        diffs = {"no": (False,), "yes": (True,), "search": (False, True)}[args.input_diff]
        space = dataclasses.replace(space, input_diffs=diffs)
    if args.windows is not None:
        space = dataclasses.replace(space, window=args.windows)
    space = with_model_options(space, args)
    spec = split_options(args)
    settings = TuneSettings(
        layer=args.model,
        task=args.task,
        sampler=args.sampler,
        n_trials=args.n_trials,
        seed=args.seed,
        patience=args.patience,
        max_windows=args.max_windows,
        residual=args.residual,
        device=args.device,
        heartbeat_interval=args.heartbeat_interval,
        grace_period=args.grace_period,
        max_retry=args.max_retry,
        timeout_s=args.timeout,
        pruner_warmup_epochs=preset.pruner_warmup_epochs,
        balanced_classes=args.balanced,
        ensemble_size=n_members,
        trial_ensemble=trial_ensembles(args),
    )
    # a storage that cannot be used, or nothing to build from, fails before the data are read
    check_tune_inputs(
        settings,
        storage=storage,
        study_name=args.study_name,
        workers=args.workers,
        out_dir=args.out,
        total_trials=args.total_trials,
    )
    ds = load_data(
        args.data,
        seed=args.seed,
        samples_per_state=preset.samples_per_state,
        cache_dir=args.out,
        progress=not args.no_progress,
        log_options=log_options(args),
    )
    ds = _tuning_fold(ds, spec, args.fold)
    result = tune(
        ds,
        settings,
        space,
        storage=storage,
        study_name=args.study_name,
        workers=args.workers,
        out_dir=args.out,
        total_trials=args.total_trials,
        build_estimator=not args.no_estimator,
        progress=not args.no_progress,
    )
    summary = result.summary()
    summary.pop("history")
    print(json.dumps(summary, indent=2, default=str))
    return 0


def _run_health_tune(args: argparse.Namespace, n_members: int) -> int:
    """``tune --task health``: BO of the health estimator on a maintenance data set file; the
    saved estimator is a seed ensemble of ``n_members`` networks when it is above 1."""
    from predictors.health.dataset import HealthDataset
    from predictors.health.tuning import QUICK_SPACE, HealthSearchSpace, tune_health
    from predictors.training import set_threads

    if args.storage is not None and args.journal is not None:
        raise ValueError("give either --storage or --journal, not both")
    if args.n_trials < 1:
        raise ValueError("--task health needs --n-trials >= 1")
    if not str(args.data).endswith(".npz"):
        raise ValueError(
            "--task health needs --data FILE.npz, a data set of 'scara-pdm dataset --protocol "
            f"maintenance', got {args.data!r}"
        )
    storage = f"journal:{args.journal}" if args.journal is not None else args.storage
    set_threads(args.threads)
    space = QUICK_SPACE if args.space == "quick" else HealthSearchSpace()
    result = tune_health(
        HealthDataset.load(args.data),
        args.out,
        n_trials=args.n_trials,
        space=space,
        sampler=args.sampler,
        seed=args.seed,
        storage=storage,
        study_name=args.study_name or f"health-{args.sampler}",
        ensemble_size=n_members,
        progress=not args.no_progress,
    )
    summary = result.summary()
    summary.pop("trials")
    print(json.dumps(summary, indent=2, default=str))
    return 0


def _tuning_fold(ds, spec, fold: int):
    """The data set ``tune`` works on: one fold of the split (the data set's own split when
    none is given), refused when it leaves a class out of training."""
    from predictors.datasets.splits import fold_dataset, make_folds
    from predictors.study import resolve_spec

    spec = resolve_spec(spec, ds)
    folds = make_folds(ds, spec)
    if spec.kind == "holdout" and not spec.test_groups and spec.validation == "tail":
        return ds  # the data set's own split, as it is
    if fold >= len(folds):
        raise ValueError(f"--fold must be in 0..{len(folds) - 1} for --cv {spec.cv}, got {fold}")
    return fold_dataset(ds, folds[fold], spec)


def _run_study(args: argparse.Namespace) -> int:
    from predictors.study import get_preset, run_study  # torch: loaded by the command, not --help
    from predictors.study.report import members_text

    sizes = {
        "ensemble_size": ensemble_seeds(args),
        "trial_ensemble": trial_ensembles(args),
        "n_trials": args.n_trials,
        "max_train_windows": args.max_windows,
        "samples_per_state": args.samples_per_state,
    }
    preset = dataclasses.replace(
        get_preset(args.preset), **{k: v for k, v in sizes.items() if v is not None}
    )
    preset = preset.with_windows(args.windows)
    preset = dataclasses.replace(preset, space=with_model_options(preset.space, args))
    results = run_study(
        preset,
        args.data,
        args.out,
        args.seed,
        layers=_split(args.layers),
        tasks=_split(args.tasks),
        threads=args.threads,
        figures=not args.no_figures,
        progress=not args.no_progress,
        cv=split_options(args),
        log_options=log_options(args),
    )
    n_folds = results["cv"]["n_folds"]
    print(f"split: {results['cv']['rule']}")
    for name in results["meta"]["models"]:
        entry = results[name]
        cls = entry.get("classification")
        reg = entry.get("regression_mean")
        parts = [name]
        if cls:
            sd = f" ± {cls['accuracy_sd']:.4f} over {n_folds} folds" if n_folds > 1 else ""
            parts.append(f"accuracy {cls['accuracy']:.4f}{sd}{members_text(cls, 'accuracy')}")
        if reg:
            sd = f" ± {reg['r2_sd']:.4f}" if n_folds > 1 else ""
            parts.append(f"mean R² {reg['r2']:.4f}{sd}{members_text(reg, 'r2')}")
        print("  ".join(parts))
    print(f"results: {args.out}/results.json, report: {args.out}/report.md")
    return 0
