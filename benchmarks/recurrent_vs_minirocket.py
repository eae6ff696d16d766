"""Recurrent estimators against MiniRocket on a log with several recordings per class,
leave-one-recording-out: does the BO-tuned recurrent model match MiniRocket on logs like a
user's own, and how much does it move from one training seed to the next?

The log is made from the simulator like a user's fast three-phase log: the study's six states
S1-S6, phase currents (``sensor_mode="abc"``, 12 channels) at a 1 kHz ADC, anti-pulse filter
N = 4 (250 Hz), and ``randomize=True``, so that every episode is another robot of the class
(payload, friction, motor constants, sensor gains and offsets). Recording ``r`` of every state
is ``record_study_dataset(seed=first_seed + r)``, and it is one group (``recording r``). Fold
``r`` tests on recording ``r`` of every state and trains on the others (sklearn's
``LeaveOneGroupOut`` over the recordings; ``--folds N`` runs the first N folds).

Each fold runs :func:`predictors.study.run_study` on its split (a fixed hold-out of that
recording) with the LSTM only and the classification task: the hand-tuned front-end LSTM
(strided convolutions, a 2 s window, trained on windows whose channels' gains are drawn
anew, :data:`HAND_AUGMENT`), its BO twin (:data:`SPACE`: the front-end's sizes, the window,
the normalisation per recording and the training sizes; the twin's configuration is its
first trial) and MiniRocket + ridge on windows as long as the longest LSTM's, all scored on
the same test targets. With
``--validation groups`` (the default) early stopping and BO score one whole training
recording (another robot) instead of the tail of each training recording.
``--val-rotations R`` scores every BO trial on R training recordings in turn and lets the
ensemble's members validate on them in turn.
``--ensemble-seeds K`` fits both LSTMs as seed ensembles of K networks (the study's
``ensemble_size``); training seed ``i`` is ``i * K``, so that no two ensembles share a member.
Each figure is the mean accuracy over folds, given as mean ± sd over ``--seeds`` training
seeds (MiniRocket: its kernels' seed).

The hand-tuned settings were chosen on recordings of seeds 100-102 (one fold, one seed: the
normalisation's mode, the front-end's stride, epochs and windows per fit) and 100-104 (all
five folds, three seeds, single networks: mean accuracy 0.604 ± 0.009 with a 1 s window
read at its last step, 0.616 ± 0.014 with 2 s read also by its mean, 0.610 ± 0.034 with the
1 s window and the gain augmentation, 0.771 ± 0.019 with both); BO's ranges on recordings
of seeds 100-104 (fold 0, seed 0). Reported figures take recordings that no design run has
seen (``--first-seed``; seeds 0-4 and 200-804 are seen, docs/benchmarks.md):

    python benchmarks/recurrent_vs_minirocket.py --threads 2 --first-seed 900 --ensemble-seeds 3

Last lines: ``bo_recurrent_minus_minirocket_accuracy: X`` (BO-LSTM's mean accuracy minus
MiniRocket's, on the same folds) and ``bo_recurrent_accuracy_sd: X`` (BO-LSTM's sd over seeds).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.evaluation_stats import mean_ci95  # noqa: E402
from predictors.augment import AugmentConfig  # noqa: E402
from predictors.datasets import CurrentDataset  # noqa: E402
from predictors.datasets.splits import VALIDATION_KINDS, SplitSpec, make_folds  # noqa: E402
from predictors.datasets.study_protocol import record_study_dataset  # noqa: E402
from predictors.estimator import HyperParams  # noqa: E402
from predictors.model_cli import add_ensemble_option, ensemble_seeds, trial_ensembles  # noqa: E402
from predictors.study import StudyPreset, run_study  # noqa: E402
from predictors.tuning import SearchSpace  # noqa: E402

#: The simulated sensor: phase currents at a fast ADC, every episode another robot.
ENV_KWARGS = {"randomize": True, "sensor_mode": "abc", "adc_rate": "plc_fast", "physics_rate": 4000}
#: Anti-pulse block length: 1 kHz ADC to 250 Hz samples.
FILTER_N = 4
#: Filtered samples per state and recording [samples] (6 s at 250 Hz).
SAMPLES_PER_RECORDING = 1500
#: The fewest samples per state and recording: the hand-tuned window and 100 targets.
MIN_SAMPLES = 600
#: Training windows per recurrent fit, evenly subsampled (bounds the CPU time of a fit).
MAX_RECURRENT_WINDOWS = 1200
#: MiniRocket's training windows (evenly subsampled) and feature budget.
MAX_TRAIN_WINDOWS = 2000
MINIROCKET_KERNELS = 10_000
#: The hand-tuned LSTM with the front-end: a 2 s window (every window holds part of a motion
#: at either speed), seen by the cell as 32 steps of 16 samples each, read at its last step and
#: by its mean over the window.
HAND = HyperParams(
    learning_rate=3e-3,
    hidden_size=64,
    dropout=0.1,
    batch_size=64,
    epochs=12,
    window=500,
    readout="last_mean",
    front_channels=32,
    front_kernel=8,
    front_stride=4,
    front_layers=2,
)
#: The hand-tuned twin's augmentation: per-channel log-gains of sd 0.7, so that a network
#: cannot tell the states by the current's amplitude, which varies as much between robots.
HAND_AUGMENT = AugmentConfig(gain=0.7)
#: What BO searches around :data:`HAND` (which lies inside it): the front-end's sizes, windows
#: of 1-2 s, the normalisation per recording, and the cell's and training's sizes, down to
#: slow learning rates and heavy dropout (on the design recordings the hand-tuned network's
#: validation loss on another robot is lowest after one or two epochs, then rises).
SPACE = SearchSpace(
    learning_rate=(3e-4, 1e-2),
    hidden_size=(16, 96),
    num_layers=(1, 1),
    dropout=(0.0, 0.5),
    batch_size=(64,),
    epochs=(4, 16),
    optimizers=("adam", "adamw"),
    window=(250, 500),
    readouts=("last_mean",),
    front_channels=(16, 32),
    front_stride=(2, 4),
    front_kernel=(4, 16),
    front_layers=(1, 2),
    recording_norms=("none", "center"),
)
#: The recordings' provenance that the merged log keeps (the first recording's).
SHARED_META = (
    "source",
    "protocol",
    "env_id",
    "env_kwargs",
    "env_config",
    "raw_sample_rate_hz",
    "sample_rate_hz",
    "filter",
    "samples_per_state",
    "scenarios",
)
#: The models of a fold, as the study names them.
MODELS = ("MiniRocket", "LSTM", "BO-LSTM")
#: What ``--augment`` may say (see :func:`bench_preset`).
AUGMENTS = ("fixed", "search", "off")


def bench_preset(
    n_trials: int, ensemble_size: int, augment: str = "fixed", trial_ensemble: bool = False
) -> StudyPreset:
    """The study's sizes for this log: :data:`HAND` and its BO twin over :data:`SPACE` with
    ``n_trials`` trials, each LSTM a seed ensemble of ``ensemble_size`` networks (with
    ``trial_ensemble``, every BO trial trains and scores that ensemble). ``augment``:
    both LSTMs train with :data:`HAND_AUGMENT` (``"fixed"``), BO searches
    the library's ranges from it (``"search"``), or neither augments (``"off"``)."""
    if augment not in AUGMENTS:
        raise ValueError(f"augment must be one of {AUGMENTS}, got {augment!r}")
    hand_augment = None if augment == "off" else HAND_AUGMENT
    space = SPACE.with_augment("search" if augment == "search" else "off")
    if augment == "fixed":
        space = dataclasses.replace(
            space, augment_gain=(HAND_AUGMENT.gain,) * 2, augment_offset=(HAND_AUGMENT.offset,) * 2
        )
    return StudyPreset(
        name="recordings",
        hand_tuned=HAND,
        hand_augment=hand_augment,
        space=space,
        n_trials=n_trials,
        bo_patience=4,
        pruner_warmup_epochs=2,
        max_train_windows=MAX_RECURRENT_WINDOWS,
        minirocket_kernels=MINIROCKET_KERNELS,
        minirocket_max_windows=MAX_TRAIN_WINDOWS,
        enqueue_hand_tuned=True,
        balanced_classes=False,
        ensemble_size=ensemble_size,
        trial_ensemble=trial_ensemble,
        notes=("benchmarks/recurrent_vs_minirocket.py: leave-one-recording-out",),
    )


def record_log(
    first_seed: int, n_recordings: int, samples: int = SAMPLES_PER_RECORDING
) -> CurrentDataset:
    """The log: every state once per recording (seeds ``first_seed``, ``first_seed + 1``,
    ...), all rows training rows, each recording one group (``recording r``)."""
    parts = [
        record_study_dataset(
            seed=first_seed + r,
            samples_per_state=samples,
            filter_n=FILTER_N,
            env_kwargs=ENV_KWARGS,
            progress=False,
            test_fraction=0.0,
        )
        for r in range(n_recordings)
    ]
    return merge(parts)


def merge(parts: list[CurrentDataset]) -> CurrentDataset:
    """The recordings as one data set: segments kept apart, group ``r`` = recording ``r``."""
    segs, ts, offset, clock = [], [], 0, 0.0
    for ds in parts:
        segs.append(ds.segment + offset)
        ts.append(ds.t + clock)
        offset += int(ds.segment.max()) + 1
        clock = float(ts[-1][-1]) + 1.0
    first = parts[0]
    return CurrentDataset(
        x=np.concatenate([d.x for d in parts]),
        y=np.concatenate([d.y for d in parts]),
        t=np.concatenate(ts),
        segment=np.concatenate(segs),
        split=np.zeros(sum(len(d) for d in parts), dtype=np.uint8),
        channel_names=first.channel_names,
        label_names=first.label_names,
        sample_rate_hz=first.sample_rate_hz,
        meta={
            **{k: v for k, v in first.meta.items() if k in SHARED_META},
            "recording_seeds": [d.meta.get("seed") for d in parts],
        },
        group=np.concatenate([np.full(len(d), r, dtype=np.int64) for r, d in enumerate(parts)]),
        group_names=tuple(f"recording {r}" for r in range(len(parts))),
    )


def fold_spec(ds: CurrentDataset, fold: int, validation: str, val_rotations: int = 1) -> SplitSpec:
    """Fold ``fold`` of leave-one-recording-out as the study's fixed hold-out of that
    recording, validating on ``val_rotations`` choices of one training recording in turn;
    with ``validation="groups"`` refused (ValueError) where no whole training recording can
    validate."""
    spec = SplitSpec(
        test_groups=(ds.group_names[fold],), validation=validation, val_rotations=val_rotations
    )
    if validation == "groups" and not make_folds(ds, spec)[0].validation_groups:
        raise ValueError(
            f"validation='groups' needs at least 2 training recordings, fold {fold} has "
            f"{len(ds.group_names) - 1}"
        )
    return spec


def run(
    ds: CurrentDataset,
    preset: StudyPreset,
    seeds: list[int],
    n_folds: int,
    validation: str = "groups",
    threads: int | None = 1,
    val_rotations: int = 1,
) -> dict[str, Any]:
    """One study per fold and seed: accuracy per (seed, fold) of every model (``acc``); for
    seed ensembles their members' accuracies per (seed, fold, member) (``members``) and
    seeds per training seed (``ensemble_seeds``); each fold's validation groups as the
    study used them (empty: the tails; with ``val_rotations`` > 1, every rotation's joined
    by ``|``)."""
    if not 1 <= n_folds <= len(ds.group_names):
        raise ValueError(f"n_folds must be in 1..{len(ds.group_names)}, got {n_folds!r}")
    k = preset.ensemble_size
    acc = {n: np.full((len(seeds), n_folds), np.nan) for n in MODELS}
    members = {n: np.full((len(seeds), n_folds, k), np.nan) for n in MODELS[1:]} if k > 1 else {}
    ensemble_seeds: dict[int, list[int]] = {}
    val_groups: list[list[str]] = []
    with tempfile.TemporaryDirectory(prefix="recurrent_vs_minirocket-") as tmp:
        for f in range(n_folds):
            spec = fold_spec(ds, f, validation, val_rotations)
            for s, seed in enumerate(seeds):
                t0 = time.perf_counter()
                res = run_study(
                    preset,
                    ds,
                    Path(tmp) / f"fold-{f}",
                    seed=seed,
                    layers=("lstm",),
                    tasks=("classification",),
                    threads=threads,
                    figures=False,
                    save_estimators=False,
                    progress=False,
                    cv=spec,
                )
                if s == 0:
                    cv_fold = res["cv"]["folds"][0]
                    rotations = cv_fold["validation_rotations"]
                    val_groups.append(
                        [" | ".join(", ".join(r) for r in rotations)]
                        if len(rotations) > 1
                        else cv_fold["validation_groups"]
                    )
                for n in MODELS:
                    cls = res[n]["classification"]
                    acc[n][s, f] = cls["accuracy"]
                    if n in members:
                        members[n][s, f] = cls["member_accuracy"]
                        ensemble_seeds[seed] = cls["ensemble_seeds"]
                print(
                    f"fold {f} seed {seed}: "
                    + " ".join(f"{n} {acc[n][s, f]:.3f}" for n in MODELS)
                    + f" (validation: {', '.join(val_groups[f]) or 'tails'}; "
                    f"{time.perf_counter() - t0:.0f} s)",
                    flush=True,
                )
    return {
        "acc": acc,
        "members": members,
        "ensemble_seeds": ensemble_seeds,
        "validation_groups": val_groups,
    }


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line, checked (a bad value exits with one line naming the option)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--first-seed", type=int, default=0, help="seed of recording 0")
    parser.add_argument(
        "--recordings",
        type=int,
        default=5,
        help="recordings per state (>= 3; >= 2 with --validation tail)",
    )
    parser.add_argument(
        "--folds",
        type=int,
        default=None,
        help="the first N folds (default: all, one per recording)",
    )
    parser.add_argument(
        "--samples",
        type=int,
        default=SAMPLES_PER_RECORDING,
        help=f"filtered samples per state and recording (>= {MIN_SAMPLES}; "
        f"default {SAMPLES_PER_RECORDING})",
    )
    parser.add_argument("--seeds", type=int, default=3, help="training seeds (>= 2)")
    parser.add_argument("--trials", type=int, default=6, help="BO trials per fold and seed")
    parser.add_argument(
        "--validation",
        default="groups",
        choices=VALIDATION_KINDS,
        help="early stopping and BO validate on a whole training recording (groups, the "
        "default) or on the tail of each training recording (tail)",
    )
    parser.add_argument(
        "--val-rotations",
        type=int,
        default=1,
        help="with --validation groups: BO scores each trial on this many training recordings "
        "in turn (the mean of their validation losses) and the ensemble's members validate on "
        "them in turn (default 1: one recording)",
    )
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    parser.add_argument(
        "--augment",
        choices=AUGMENTS,
        default="fixed",
        help="both LSTMs train with the robot-variation augmentation of the hand-tuned twin "
        "(fixed, the default), BO also searches its spreads (search), or neither augments (off)",
    )
    add_ensemble_option(parser, "both LSTMs (the hand-tuned one and BO's)")
    args = parser.parse_args(argv)
    try:
        args.ensemble_seeds = ensemble_seeds(args)
        args.trial_ensembles = trial_ensembles(args)
    except ValueError as err:
        parser.error(str(err))
    least = 3 if args.validation == "groups" else 2  # a training recording must validate
    if args.recordings < least:
        parser.error(
            f"--recordings must be >= {least} with --validation {args.validation}, "
            f"got {args.recordings}"
        )
    if args.samples < MIN_SAMPLES:  # the hand-tuned window and a few targets
        parser.error(f"--samples must be >= {MIN_SAMPLES}, got {args.samples}")
    if args.first_seed < 0:
        parser.error(f"--first-seed must be >= 0, got {args.first_seed}")
    if args.val_rotations < 1 or (args.val_rotations > 1 and args.validation != "groups"):
        parser.error(
            f"--val-rotations must be >= 1, and 1 unless --validation groups, got "
            f"{args.val_rotations}"
        )
    if args.val_rotations > args.recordings - 1:  # one training recording per rotation
        parser.error(
            f"--val-rotations must be <= {args.recordings - 1} (the training recordings), "
            f"got {args.val_rotations}"
        )
    if args.seeds < 2 or args.trials < 1 or args.threads < 1:
        parser.error("--seeds must be >= 2, --trials and --threads >= 1")
    if args.folds is None:
        args.folds = args.recordings
    if not 1 <= args.folds <= args.recordings:
        parser.error(f"--folds must be in 1..{args.recordings} (--recordings), got {args.folds}")
    return args


def mean_sd(values: np.ndarray) -> str:
    return f"{statistics.mean(values):.3f} ± {statistics.stdev(values):.3f}"


def paired_over_seeds(first: np.ndarray, second: np.ndarray) -> str:
    """Two models' per-seed differences (each a mean over the folds), their mean and its 95 %
    Student-t interval over the seeds."""
    diffs = np.asarray(first, dtype=np.float64) - np.asarray(second, dtype=np.float64)
    mean, _, half = mean_ci95(diffs)
    return (
        f"per seed [{', '.join(f'{d:+.3f}' for d in diffs)}], mean {mean:+.3f}, "
        f"95 % interval [{mean - half:+.3f}, {mean + half:+.3f}]"
    )


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    k = args.ensemble_seeds
    seeds = [i * k for i in range(args.seeds)]
    start = time.perf_counter()
    ds = record_log(args.first_seed, args.recordings, args.samples)
    preset = bench_preset(args.trials, k, args.augment, args.trial_ensembles)
    out = run(ds, preset, seeds, args.folds, args.validation, args.threads, args.val_rotations)
    acc = out["acc"]
    print(
        f"recordings per state: {args.recordings} (seeds {args.first_seed}..) of "
        f"{args.samples} samples, folds "
        f"{args.folds}, validation {args.validation} ({args.val_rotations} rotation(s)), "
        f"BO trials {args.trials}, ensemble of {k}"
        + (" (every trial trains it)" if args.trial_ensembles else "")
    )
    print("mean accuracy over leave-one-recording-out folds, mean ± sd over training seeds:")
    per_seed = {n: a.mean(axis=1) for n, a in acc.items()}
    for n, a in acc.items():
        line = f"  {n:10s} {mean_sd(per_seed[n])}  folds {np.round(a.mean(axis=0), 3).tolist()}"
        if n in out["members"]:  # each member's mean over folds, pooled over the seeds
            line += f"  (members {mean_sd(out['members'][n].mean(axis=1).ravel())})"
        print(line)
    print(
        "BO-LSTM - MiniRocket, paired over the seeds: "
        + paired_over_seeds(per_seed["BO-LSTM"], per_seed["MiniRocket"])
    )
    print(f"wall_s: {time.perf_counter() - start:.0f}")
    rocket = statistics.mean(per_seed["MiniRocket"])
    print(f"front_lstm_minus_minirocket_accuracy: {statistics.mean(per_seed['LSTM']) - rocket:.3f}")
    print(
        f"bo_recurrent_minus_minirocket_accuracy: {statistics.mean(per_seed['BO-LSTM']) - rocket:.3f}"
    )
    print(f"bo_recurrent_accuracy_sd: {statistics.stdev(per_seed['BO-LSTM']):.3f}")


if __name__ == "__main__":
    main()
