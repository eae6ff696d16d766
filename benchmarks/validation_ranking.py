"""Does the validation loss that BO minimises rank configurations as the test robots do?

BO can only beat a good first point if its objective, the best validation loss on another
robot (a whole training recording), orders configurations as their accuracy on the unseen test
recording does. This measures that order on the log of ``recurrent_vs_minirocket.py``: for the
first ``--folds`` leave-one-recording-out folds, ``--configs`` points drawn at random from its
BO space (:data:`recurrent_vs_minirocket.SPACE`, with its fixed augmentation) and its hand-tuned
point, each fitted once as a BO trial is (a single network, early stopping on the validation
recording), and the hand-tuned point also with ``--hand-seeds`` training seeds, which says how
far the test accuracy moves with the seed alone. Per fold it prints every fit's validation loss,
validation accuracy at the best epoch and test accuracy, the Spearman correlations of the test
accuracy with either validation figure, and the test accuracy each selector picks.

    python benchmarks/validation_ranking.py --threads 1 --first-seed 100

Last lines: ``val_loss_test_rank_correlation: X`` (Spearman of minus the validation loss with the
test accuracy, mean over the folds; 1: the same order) and ``val_accuracy_test_rank_correlation``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import recurrent_vs_minirocket as rvm  # noqa: E402

from predictors.datasets.splits import fold_dataset, make_folds  # noqa: E402
from predictors.estimator import HyperParams  # noqa: E402
from predictors.metrics import accuracy  # noqa: E402
from predictors.study.runs import fit_settings, score_estimator  # noqa: E402
from predictors.task_windows import build_windows  # noqa: E402
from predictors.training import set_threads  # noqa: E402
from predictors.tuning.objective import fit_with_settings  # noqa: E402

#: The benchmark's study sizes: its hand-tuned point, BO space and a trial's patience.
PRESET = rvm.bench_preset(1, 1)


def random_points(n: int, seed: int) -> list[tuple[HyperParams, Any]]:
    """``n`` points of the benchmark's BO space drawn by Optuna's random sampler."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    space = PRESET.space
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=seed))
    points = []
    for _ in range(n):
        trial = study.ask()
        points.append((space.suggest(trial), space.suggest_augment(trial)))
    return points


def fit_and_score(
    fds: Any, hp: HyperParams, augment: Any, seed: int, test_keys: np.ndarray
) -> dict[str, float]:
    """One BO-trial fit of ``hp`` on the fold: its best validation loss, the validation accuracy
    at that epoch and the restored network's test accuracy on the targets ``test_keys`` (those
    of the longest window, which every point reaches, as the study scores its models)."""
    settings = fit_settings(PRESET, "lstm", "classification", seed, patience=PRESET.bo_patience)
    fit = fit_with_settings(fds, settings, hp, augment=augment)
    res = fit.train
    best = res.history[res.best_epoch - 1]
    scored = score_estimator(fit.estimator, fds)
    keep = np.isin(scored.keys, test_keys)
    return {
        "val_loss": float(res.best_val_loss),
        "val_accuracy": float(best.val_accuracy),
        "test_accuracy": accuracy(scored.targets[keep], scored.outputs[keep].argmax(axis=1)),
        "best_epoch": res.best_epoch,
    }


def spearman(a: list[float], b: list[float]) -> float:
    """Spearman's rank correlation of two equally long lists."""
    from scipy.stats import spearmanr

    return float(spearmanr(a, b).statistic)


def describe(hp: HyperParams) -> str:
    return (
        f"lr {hp.learning_rate:.1e} h {hp.hidden_size} do {hp.dropout:.2f} ep {hp.epochs} "
        f"w {hp.window} fc {hp.front_channels} fk {hp.front_kernel} fs {hp.front_stride} "
        f"fl {hp.front_layers} {hp.recording_norm}"
    )


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--first-seed", type=int, default=100, help="seed of recording 0")
    parser.add_argument("--recordings", type=int, default=5, help="recordings per state (>= 3)")
    parser.add_argument("--folds", type=int, default=2, help="the first N folds")
    parser.add_argument("--configs", type=int, default=12, help="random points of the space")
    parser.add_argument("--hand-seeds", type=int, default=3, help="seeds of the hand point (>= 2)")
    parser.add_argument("--sampler-seed", type=int, default=0, help="seed of the random points")
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args(argv)
    if args.recordings < 3:
        parser.error(f"--recordings must be >= 3, got {args.recordings}")
    if not 1 <= args.folds <= args.recordings:
        parser.error(f"--folds must be in 1..{args.recordings} (--recordings), got {args.folds}")
    if args.configs < 3 or args.hand_seeds < 2 or args.threads < 1:
        parser.error("--configs must be >= 3, --hand-seeds >= 2 and --threads >= 1")
    return args


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    set_threads(args.threads)
    start = time.perf_counter()
    ds = rvm.record_log(args.first_seed, args.recordings)
    points = [(rvm.HAND, PRESET.hand_augment)] + random_points(args.configs, args.sampler_seed)
    rho_loss, rho_acc = [], []
    for f in range(args.folds):
        spec = rvm.fold_spec(ds, f, "groups")
        fds = fold_dataset(ds, make_folds(ds, spec)[0], spec)
        _, _, _, keys = build_windows(
            fds, max(PRESET.space.window), "classification", 1, return_keys=True
        )
        rows = []
        for i, (hp, augment) in enumerate(points):
            row = fit_and_score(fds, hp, augment, 0, keys)
            rows.append(row)
            print(
                f"fold {f} point {i}{' (hand)' if i == 0 else ''}: val loss "
                f"{row['val_loss']:.3f} val acc {row['val_accuracy']:.3f} test acc "
                f"{row['test_accuracy']:.3f} best epoch {row['best_epoch']} | {describe(hp)}",
                flush=True,
            )
        hand_rows = [rows[0]] + [
            fit_and_score(fds, rvm.HAND, PRESET.hand_augment, s, keys)
            for s in range(1, args.hand_seeds)
        ]
        hand = [r["test_accuracy"] for r in hand_rows]
        hand_loss = [r["val_loss"] for r in hand_rows]
        loss = [r["val_loss"] for r in rows]
        vacc = [r["val_accuracy"] for r in rows]
        test = [r["test_accuracy"] for r in rows]
        rho_loss.append(spearman([-v for v in loss], test))
        rho_acc.append(spearman(vacc, test))
        print(
            f"fold {f}: Spearman with test accuracy: -val loss {rho_loss[-1]:+.2f}, val accuracy "
            f"{rho_acc[-1]:+.2f}; test accuracy of the pick by val loss "
            f"{test[int(np.argmin(loss))]:.3f}, by val accuracy {test[int(np.argmax(vacc))]:.3f}, "
            f"best {max(test):.3f}, mean {statistics.mean(test):.3f} ± {statistics.stdev(test):.3f}"
            f"; the hand point over {args.hand_seeds} seeds: test accuracy "
            f"{statistics.mean(hand):.3f} ± {statistics.stdev(hand):.3f}, val loss "
            f"{statistics.mean(hand_loss):.3f} ± {statistics.stdev(hand_loss):.3f}",
            flush=True,
        )
    print(f"wall_s: {time.perf_counter() - start:.0f}")
    print(f"val_loss_test_rank_correlation: {statistics.mean(rho_loss):.2f}")
    print(f"val_accuracy_test_rank_correlation: {statistics.mean(rho_acc):.2f}")


if __name__ == "__main__":
    main()
