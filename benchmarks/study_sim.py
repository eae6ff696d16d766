"""The study on the simulator: hand-tuned vs. Bayesian-optimised RNN / LSTM / BiLSTM on the six
states S1-S6 (default, non-ideal sensors), then BO-LSTM across randomised robots.

Prints the study's table and, across robots, the accuracy on robots whose seeds were never
seen in training or tuning. Last line: ``bo_lstm_accuracy: X`` (test accuracy over S1-S6).

    python benchmarks/study_sim.py                 # the benchmark presets (2-core CPU: hours)
    python benchmarks/study_sim.py --preset full   # the study's sizes (hours on a CPU)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from predictors.datasets.atomic import atomic_write  # noqa: E402
from predictors.estimator import HyperParams  # noqa: E402
from predictors.study import PRESETS, StudyPreset, run_study  # noqa: E402
from predictors.training import set_threads  # noqa: E402
from predictors.tuning import SearchSpace  # noqa: E402

#: State classification, sized for a 2-core CPU. The speed setting (V = 3 % vs. 6 %) shows in
#: the motion's ripple and timing over several seconds, so windows are long; an LSTM needs a
#: few thousand optimiser steps before it separates the two speeds (its validation loss sits
#: on a plateau meanwhile), so trials train 15-35 epochs, stop early only after 10 epochs
#: without progress and are not pruned in their first 12. BO's first trial is the hand-tuned
#: configuration (Optuna's enqueue_trial), the expert's guess it sets out to improve on, and
#: the second the same with the ``last_mean`` readout: the study's last-step readout leaves a
#: causal cell blind to how the window began. BO's models also read the samples' changes
#: (``input_diff``), the slope that the speed sets.
BENCH_CLASSIFICATION = dataclasses.replace(
    PRESETS["quick"],
    name="bench-classification",
    hand_tuned=HyperParams(
        learning_rate=5e-3,
        hidden_size=64,
        num_layers=1,
        dropout=0.1,
        batch_size=32,
        epochs=30,
        optimizer="adam",
        window=60,
    ),
    space=SearchSpace(
        learning_rate=(2e-3, 2e-2),
        hidden_size=(16, 96),
        num_layers=(1, 2),
        dropout=(0.0, 0.3),
        batch_size=(32, 64),
        epochs=(15, 35),
        optimizers=("adam", "adamw", "rmsprop"),
        window=(30, 120),
        readouts=("last", "last_mean"),
        input_diffs=(True,),
    ),
    n_trials=6,
    enqueue_hand_tuned=True,
    bo_patience=10,
    pruner_warmup_epochs=12,
    max_train_windows=8_000,
    samples_per_state=10_000,
    minirocket_kernels=10_000,
    minirocket_max_windows=8_000,
    notes=(
        "benchmark preset for state classification (2-core CPU): hand-tuned twins hidden 64, "
        "30 epochs, window 60 (3 s); BO over hidden 16-96, 1-2 layers, 15-35 epochs, windows "
        "of 30-120 samples, readout last or last_mean, with the inputs' changes, 6 trials per "
        "model, the first two the "
        "hand-tuned configuration with each readout; an "
        "even subsample of 8,000 of the 48,000 training windows; the study's 10,000 samples "
        "per state",
    ),
)

#: Next-step regression needs no long window; smaller and faster.
BENCH_REGRESSION = dataclasses.replace(
    PRESETS["quick"],
    name="bench-regression",
    hand_tuned=HyperParams(
        learning_rate=3e-3,
        hidden_size=64,
        num_layers=1,
        dropout=0.1,
        batch_size=64,
        epochs=20,
        optimizer="adam",
        window=20,
    ),
    space=SearchSpace(
        learning_rate=(1e-3, 2e-2),
        hidden_size=(16, 96),
        num_layers=(1, 2),
        dropout=(0.0, 0.3),
        batch_size=(32, 64, 128),
        epochs=(5, 20),
        optimizers=("adam", "adamw", "rmsprop"),
        window=(5, 40),
    ),
    n_trials=6,
    enqueue_hand_tuned=True,
    bo_patience=4,
    pruner_warmup_epochs=3,
    max_train_windows=10_000,
    samples_per_state=10_000,
    notes=(
        "benchmark preset for next-step regression: hand-tuned twins hidden 64, 20 epochs, "
        "window 20; BO over hidden 16-96, 5-20 epochs, windows of 5-40 samples, 6 trials per "
        "model, the first one the hand-tuned configuration; an even subsample of 10,000 "
        "training windows",
    ),
)


#: Across robots the current's level no longer tells V = 3 % from 6 % (payload and friction
#: move it as much as the speed does); the timing of the cycle's moves does, and it takes
#: windows of 6-12 s (120-240 filtered samples; a cycle lasts 29 s at 6 %, 58 s at 3 %) to see
#: a move start or stop. Smaller cells keep those long windows affordable on a CPU. Here the
#: study's last-step readout does better than ``last_mean`` (whose mean over 200 steps is
#: mostly outputs that have seen little of the window): the first three trials of a study with
#: ``last_mean`` reached validation losses 0.64, 0.66, 0.45 where the same points read at the
#: last step reached 0.41, 0.18, 0.65. The cell reads the samples' changes too (``input_diff``).
ROBOTS_SPACE = SearchSpace(
    learning_rate=(2e-3, 2e-2),
    hidden_size=(16, 48),
    num_layers=(1, 2),
    dropout=(0.0, 0.3),
    batch_size=(32, 64),
    epochs=(15, 35),
    optimizers=("adam", "adamw", "rmsprop"),
    window=(120, 240),
    input_diffs=(True,),
)
#: BO's first trial across robots: the best point of an earlier 6-trial study on 16 robots.
ROBOTS_START = {
    "learning_rate": 6.76e-3,
    "hidden_size": 30,
    "num_layers": 2,
    "dropout": 0.02,
    "batch_size": 32,
    "epochs": 35,
    "optimizer": "rmsprop",
    "window": 216,
}


def across_robots(
    preset: StudyPreset,
    out: Path,
    train_seeds: list[int],
    test_seeds: list[int],
    samples_per_state: int,
    n_trials: int,
    max_windows: int,
) -> dict:
    """BO-LSTM tuned and trained on randomised robots, tested on robots never seen.

    Every state of every recording is a robot of its own (``randomize=True`` draws payload,
    friction and motor constants per episode), so ``len(train_seeds)`` robots per state.
    """
    import numpy as np

    from predictors.datasets import record_study_dataset
    from predictors.estimator import build_windows
    from predictors.tuning import TuneSettings, tune

    kwargs = {"randomize": True}
    train = [
        record_study_dataset(
            seed=s, samples_per_state=samples_per_state, env_kwargs=kwargs, progress=False
        )
        for s in train_seeds
    ]
    settings = TuneSettings(
        layer="lstm",
        task="classification",
        sampler=preset.sampler,
        n_trials=n_trials,
        seed=0,
        patience=preset.bo_patience,
        pruner_warmup_epochs=preset.pruner_warmup_epochs,
        max_windows=max_windows,
        enqueue=(ROBOTS_START,),
    )
    # Another space, robot count or subsample is another study.
    diff = "-diff" if ROBOTS_SPACE.input_diffs == (True,) else ""
    name = (
        f"robots-lstm-{'+'.join(ROBOTS_SPACE.readouts)}{diff}-{len(train_seeds)}robots-"
        f"{max_windows}windows"
    )
    res = tune(
        train,
        settings,
        ROBOTS_SPACE,
        out_dir=out,
        study_name=name,
        total_trials=n_trials,
        progress=True,
    )
    est = res.estimator
    per_robot = {}
    hits, total = 0, 0
    for s in test_seeds:
        ds = record_study_dataset(
            seed=s, samples_per_state=samples_per_state, env_kwargs=kwargs, progress=False
        )
        correct = 0
        n = 0
        for split in (0, 1):  # every sample of an unseen robot is test data
            X, y, _ = build_windows(ds, est.window, "classification", split)
            if X.shape[0]:
                correct += int(np.sum(est.predict(X) == y))
                n += X.shape[0]
        per_robot[s] = correct / n
        hits += correct
        total += n
    return {
        "train_seeds": train_seeds,
        "test_seeds": test_seeds,
        "samples_per_state": samples_per_state,
        "best_params": res.best_params,
        "n_trials": res.n_trials,
        "max_windows": max_windows,
        "per_test_seed_accuracy": per_robot,
        "accuracy": hits / total,
        "n_test_windows": total,
        "best_val_loss": res.best_value,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--preset", default="bench", choices=("bench", "quick", "full"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs/bench/study_sim")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument(
        "--tasks",
        default="classification,regression",
        help="comma-separated subset of classification,regression",
    )
    ap.add_argument(
        "--n-trials",
        type=int,
        default=None,
        help="BO trials per model and task instead of the preset's (a rerun into "
        "the same --out resumes the studies up to this many)",
    )
    ap.add_argument(
        "--layers",
        default="rnn,lstm,bilstm",
        help="comma-separated subset of rnn,lstm,bilstm (a subset writes into "
        "OUT/TASK-LAYERS; summary.json keeps the latest figures per model)",
    )
    ap.add_argument("--skip-robots", action="store_true", help="skip the across-robots part")
    ap.add_argument("--train-robots", type=int, default=32, help="randomised training recordings")
    ap.add_argument("--test-robots", type=int, default=4, help="unseen test recordings")
    ap.add_argument(
        "--robot-samples",
        type=int,
        default=1_500,
        help="samples per state per randomised recording",
    )
    ap.add_argument("--robot-trials", type=int, default=5)
    ap.add_argument(
        "--robot-max-windows",
        type=int,
        default=12_000,
        help="evenly subsample the across-robots training windows to this many",
    )
    args = ap.parse_args()
    if args.preset == "bench":
        presets = {"regression": BENCH_REGRESSION, "classification": BENCH_CLASSIFICATION}
    else:
        presets = {"regression": PRESETS[args.preset], "classification": PRESETS[args.preset]}
    if args.n_trials is not None:
        presets = {
            t: dataclasses.replace(
                p, n_trials=args.n_trials, notes=(*p.notes, f"{args.n_trials} BO trials per model")
            )
            for t, p in presets.items()
        }
    if args.threads is not None:
        set_threads(args.threads)
    out = Path(args.out)
    t0 = time.perf_counter()
    results: dict = {}
    for task, preset in presets.items():
        if task not in args.tasks.split(","):
            continue
        layers = args.layers.split(",")
        folder = task if set(layers) == {"rnn", "lstm", "bilstm"} else f"{task}-{'+'.join(layers)}"
        res = run_study(
            preset,
            "study",
            out / folder,
            seed=args.seed,
            threads=args.threads,
            tasks=[task],
            layers=layers,
            baselines=folder == task,
            progress=True,
        )
        for name in res["meta"]["models"]:
            entry = results.setdefault(name, {})
            for key, value in res[name].items():
                if value is None:
                    continue
                if key == "bo" and "bo" in entry:  # one BO record per task
                    entry["bo"]["per_task"].update(value["per_task"])
                else:
                    entry[key] = value
        print(
            f"\n{task} on the simulator's study protocol (preset {preset.name}, seed "
            f"{args.seed}, {res['meta']['wall_s']:.0f} s, test targets "
            f"{res['meta']['n_test_targets'][task]})"
        )
        for note in res["meta"]["notes"]:
            print(f"  note: {note}")
    print(
        f"\n{'model':<11} {'accuracy':>9} {'incorrect':>9} {'ECE':>7} {'mean R2':>8} {'epochs':>7}"
    )
    for name, e in results.items():
        c = e.get("classification") or {}
        r = e.get("regression_mean") or {}
        ep = (e.get("classification_training") or {}).get("epochs_trained", "")
        print(
            f"{name:<11} {c.get('accuracy', float('nan')):>9.4f} "
            f"{c.get('n_incorrect', ''):>9} {c.get('ece', float('nan')):>7.4f} "
            f"{r.get('r2', float('nan')):>8.4f} {ep:>7}"
        )
    all_match = True
    for layer in ("RNN", "LSTM", "BiLSTM"):
        hand, bo = results.get(layer, {}), results.get(f"BO-{layer}", {})
        parts, match = [], True
        if "classification" in hand and "classification" in bo:
            d_acc = bo["classification"]["accuracy"] - hand["classification"]["accuracy"]
            match &= d_acc >= 0
            parts.append(f"accuracy {d_acc:+.4f}")
        if "regression_mean" in hand and "regression_mean" in bo:
            d_r2 = bo["regression_mean"]["r2"] - hand["regression_mean"]["r2"]
            match &= d_r2 >= 0
            parts.append(f"mean R2 {d_r2:+.4f}")
        all_match &= match
        for task, b in (bo.get("bo") or {}).get("per_task", {}).items():
            parts.append(
                f"{task}: final epochs {b['final_epochs']} vs hand-tuned "
                f"{b['hand_tuned_epochs']}, {b['n_trials']} trials, "
                f"{b['epochs_trained_total']} epochs over all trials"
            )
        if parts:
            print(
                f"BO-{layer} vs {layer}: " + "; ".join(parts) + f"; matches: {str(match).lower()}"
            )
    if results:
        print(f"every_bo_matches_hand: {str(all_match).lower()}")
    preset = presets["classification"]
    rob = None
    if not args.skip_robots:
        train_seeds = list(range(1000, 1000 + args.train_robots))
        test_seeds = list(range(2000, 2000 + args.test_robots))
        rob = across_robots(
            preset,
            out / "robots",
            train_seeds,
            test_seeds,
            args.robot_samples,
            args.robot_trials,
            args.robot_max_windows,
        )
        print(
            f"across robots: trained on seeds {train_seeds}, tested on unseen seeds "
            f"{test_seeds}: per seed {json.dumps(rob['per_test_seed_accuracy'])}"
        )
        print(f"across_robots_bo_lstm_accuracy: {rob['accuracy']:.4f}")
    # summary.json keeps the latest figures of every part, so parts can be rerun one at a time
    # (read just before it is written: another part may have finished meanwhile).
    summary_path = out / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    for name, entry in results.items():
        summary.setdefault("study", {}).setdefault(name, {}).update(entry)
    if rob is not None:
        summary["across_robots"] = rob
    with atomic_write(summary_path) as f:
        f.write(json.dumps(summary, indent=2, default=str).encode())
    print(f"wall time {time.perf_counter() - t0:.0f} s; results in {out}")
    acc = (results.get("BO-LSTM", {}).get("classification") or {}).get("accuracy", float("nan"))
    print(f"bo_lstm_accuracy: {acc:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
