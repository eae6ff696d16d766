"""Bayesian optimisation (Optuna's GPSampler) against random search at the same trial budget:
how many trials each needs until its best validation loss reaches the hand-tuned model's,
over several seeds (the study's claim that BO cuts the training overhead, measured).

A sampler that never reaches the target within the budget is counted as budget + 1 trials
(and reported as a miss). Both samplers of a seed share that seed, so GPSampler's random
start-up trials are the same points random search tries first (common random numbers): the
samplers differ only once the GP takes over. The best validation loss after the whole budget
is printed too. Last line: ``bo_over_random_trials: X``, the mean trials of BO
divided by the mean trials of random search (below 1: BO needs fewer).

    python benchmarks/bo_vs_random.py                  # simulator data, LSTM next-step regressor
    python benchmarks/bo_vs_random.py --data ur3       # the UR3 CobotOps log (credit below)
    python benchmarks/bo_vs_random.py --task classification
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from predictors.datasets.atomic import atomic_write  # noqa: E402
from predictors.estimator import fit_estimator  # noqa: E402
from predictors.study import PRESETS, UR3_CREDIT_LINE, load_data  # noqa: E402
from predictors.training import set_threads  # noqa: E402
from predictors.tuning import TuneSettings, tune  # noqa: E402


def trials_to_reach(history: list[dict], target: float) -> int | None:
    """1-based number of the first trial whose best-so-far value is at or below ``target``."""
    best = math.inf
    for k, row in enumerate(sorted(history, key=lambda r: r["number"]), start=1):
        if row["value"] is not None:
            best = min(best, row["value"])
        if best <= target:
            return k
    return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--data", default="study", help="'study', 'ur3' or a data set / log file")
    ap.add_argument("--model", default="lstm", choices=("rnn", "lstm", "bilstm"))
    ap.add_argument("--task", default="regression", choices=("classification", "regression"))
    ap.add_argument(
        "--space",
        default="quick",
        choices=("quick", "full"),
        help="search space and hand-tuned configuration of that study preset",
    )
    ap.add_argument("--n-trials", type=int, default=12, help="budget per sampler and seed")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--out", default="runs/bench/bo_vs_random")
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args()
    preset = PRESETS[args.space]
    print(f"torch threads: {set_threads(args.threads)}")
    out = Path(args.out)
    ds = load_data(args.data, seed=0, samples_per_state=preset.samples_per_state, cache_dir=out)
    t0 = time.perf_counter()
    rows = []
    for seed in range(args.seeds):
        hand = fit_estimator(
            ds,
            args.model,
            args.task,
            preset.hand_tuned,
            seed=seed,
            max_windows=preset.max_train_windows,
            train_overrides={"patience": preset.hand_patience},
        )
        target = hand.train.best_val_loss
        row = {"seed": seed, "hand_tuned_val_loss": target}
        for sampler in ("gp", "random"):
            settings = TuneSettings(
                layer=args.model,
                task=args.task,
                sampler=sampler,
                n_trials=args.n_trials,
                seed=seed,
                patience=preset.bo_patience,
                pruner_warmup_epochs=preset.pruner_warmup_epochs,
                max_windows=preset.max_train_windows,
            )
            res = tune(
                ds,
                settings,
                preset.space,
                out_dir=out,
                study_name=f"{args.model}-{args.task}-{sampler}-seed{seed}",
                total_trials=args.n_trials,
                save=False,
                build_estimator=False,
                progress=False,
            )
            k = trials_to_reach(res.history, target)
            row[sampler] = {
                "trials_to_hand": k,
                "best_val_loss": res.best_value,
                "epochs_trained_total": res.epochs_trained_total,
                "n_pruned": res.n_pruned,
                "wall_s": res.wall_s,
            }
            print(
                f"seed {seed} {sampler:>6}: hand-tuned val. loss {target:.4f}, best "
                f"{res.best_value:.4f}, trials to reach it: {k if k else 'not reached'}, "
                f"epochs {res.epochs_trained_total}, {res.wall_s:.0f} s"
            )
        rows.append(row)

    def mean_trials(sampler: str) -> float:
        ks = [r[sampler]["trials_to_hand"] for r in rows]
        return sum(k if k is not None else args.n_trials + 1 for k in ks) / len(ks)

    summary = {"args": vars(args), "rows": rows}
    for sampler in ("gp", "random"):
        hits = sum(r[sampler]["trials_to_hand"] is not None for r in rows)
        best = sum(r[sampler]["best_val_loss"] for r in rows) / len(rows)
        summary[sampler] = {
            "mean_trials_to_hand": mean_trials(sampler),
            "reached": hits,
            "mean_best_val_loss": best,
        }
        print(
            f"{sampler:>6}: mean trials to the hand-tuned score {mean_trials(sampler):.2f} "
            f"(reached in {hits}/{len(rows)} seeds, misses counted as {args.n_trials + 1}); "
            f"mean best validation loss after {args.n_trials} trials {best:.4f}"
        )
    wins = sum(r["gp"]["best_val_loss"] < r["random"]["best_val_loss"] for r in rows)
    print(f"GP's best beats random search's best in {wins}/{len(rows)} seeds")
    ratio = mean_trials("gp") / mean_trials("random")
    summary["bo_over_random_trials"] = ratio
    with atomic_write(out / "summary.json") as f:
        f.write(json.dumps(summary, indent=2).encode())
    print(
        f"wall time {time.perf_counter() - t0:.0f} s; data: {args.data}, model {args.model}, "
        f"task {args.task}, budget {args.n_trials} trials, {args.seeds} seeds"
    )
    if "ur3" in str(args.data).lower():
        print(f"data set: {UR3_CREDIT_LINE}")
    print(f"bo_over_random_trials: {ratio:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
