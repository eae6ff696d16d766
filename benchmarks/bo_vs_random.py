"""Bayesian optimisation against random search at the same trial budget: how many trials each
needs until its best-so-far validation loss comes within 2 % of the best loss that any
sampler reached on that seed (the study's claim that BO cuts the training overhead, measured).

Per seed both samplers run ``--n-trials`` trials (at least 30) on the same data and search
space; the seed's target is ``(1 + 0.02) x`` the lower of their two final bests, so the
sampler that found the seed's best always reaches it and the other may not. A sampler that
misses the target within the budget is counted as budget + 1 trials. A pruned trial counts
with the last validation loss it reported (the GP sampler completes such trials with their
best loss so far). Printed: per sampler the mean trials to the target and the mean ± sd of
the final bests over seeds, in how many seeds BO's final best beats random's, and a paired
95 % t interval of BO's final best minus random's. BO runs with :class:`TuneSettings`'
defaults (the sampler the study uses; ``--startup-trials N`` sets its random start-up
trials, the same points random search of that seed tries first). With ``--ensemble-seeds K
--trial-ensembles`` every trial of both samplers trains K networks and scores the mean of their
best validation losses: one network's loss moves with its training seed by about as much as
the target allows (docs/benchmarks.md). Last line: ``bo_over_random_trials: X``, BO's mean
trials over random's (below 1: BO needs fewer).

    python benchmarks/bo_vs_random.py --threads 1             # simulator data, seeds 0-4
    python benchmarks/bo_vs_random.py --threads 1 --data ur3  # the UR3 CobotOps log
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.evaluation_stats import mean_ci95  # noqa: E402
from predictors.datasets.atomic import atomic_write  # noqa: E402
from predictors.model_cli import add_ensemble_option, ensemble_seeds, trial_ensembles  # noqa: E402
from predictors.study import PRESETS, UR3_CREDIT_LINE, load_data  # noqa: E402
from predictors.training import set_threads  # noqa: E402
from predictors.tuning import SAMPLERS, TuneSettings, tune  # noqa: E402

#: The target: within this fraction of the best loss any sampler reached on the seed.
TARGET_REL_TOL = 0.02
#: The smallest budget [trials] per sampler and seed that the measure is meant for.
MIN_BUDGET = 30
#: The fewest seeds of a reported run.
MIN_SEEDS = 5


def trial_value(row: dict) -> float | None:
    """A trial's validation loss: its value, or for a pruned trial its last reported loss."""
    if row.get("value") is not None:
        return float(row["value"])
    if row.get("pruned") and row.get("last_intermediate") is not None:
        return float(row["last_intermediate"])
    return None


def best_so_far(history: Sequence[dict]) -> list[float]:
    """The running minimum of :func:`trial_value` in trial order (``inf`` before any)."""
    best, out = math.inf, []
    for row in sorted(history, key=lambda r: r["number"]):
        value = trial_value(row)
        if value is not None and math.isfinite(value):
            best = min(best, value)
        out.append(best)
    return out


def seed_target(final_bests: Sequence[float], rel_tol: float = TARGET_REL_TOL) -> float:
    """The loss a sampler must reach on a seed: within ``rel_tol`` of the best final best."""
    if not final_bests:
        raise ValueError("final_bests must hold at least one sampler's best, got none")
    if not 0.0 <= rel_tol < 1.0:
        raise ValueError(f"rel_tol must be in [0, 1), got {rel_tol!r}")
    best = min(final_bests)
    return best + rel_tol * abs(best)


def trials_to_reach(history: Sequence[dict], target: float, budget: int) -> int:
    """1-based number of the first trial whose best-so-far loss is at or below ``target``;
    ``budget + 1`` if none of the first ``budget`` trials reaches it (a miss)."""
    if isinstance(budget, bool) or not isinstance(budget, int) or budget < 1:
        raise ValueError(f"budget must be an integer >= 1, got {budget!r}")
    for k, best in enumerate(best_so_far(history)[:budget], start=1):
        if best <= target:
            return k
    return budget + 1


def compare_seed(histories: dict[str, Sequence[dict]], budget: int) -> dict[str, dict]:
    """Per sampler of one seed: final best, trials to the seed's target, and whether it hit."""
    finals = {s: best_so_far(h)[:budget][-1] for s, h in histories.items()}
    target = seed_target(list(finals.values()))
    out = {}
    for sampler, history in histories.items():
        k = trials_to_reach(history, target, budget)
        out[sampler] = {"final_best": finals[sampler], "trials": k, "reached": k <= budget}
    return {"target": target, "samplers": out}


def mean_sd(values: Sequence[float]) -> str:
    """``mean ± sd`` (sd over seeds, 0 for one seed)."""
    sd = statistics.stdev(values) if len(values) > 1 else 0.0
    return f"{statistics.fmean(values):.4f} ± {sd:.4f}"


def sampler_settings(args: argparse.Namespace, preset, sampler: str, seed: int) -> TuneSettings:
    """The settings of one sampler's study: the preset's training, ``args``' model, task and
    budget; ``args.startup_trials`` applies to the model-based sampler only, the trial
    ensembles to both."""
    return TuneSettings(
        layer=args.model,
        task=args.task,
        sampler=sampler,
        n_trials=args.n_trials,
        seed=seed,
        patience=preset.bo_patience,
        pruner_warmup_epochs=preset.pruner_warmup_epochs,
        max_windows=preset.max_train_windows,
        n_startup_trials=args.startup_trials if sampler != "random" else None,
        ensemble_size=args.ensemble_size,
        trial_ensemble=args.trial_ensemble,
    )


def run_sampler(ds, args, preset, sampler: str, seed: int, out: Path) -> dict:
    """One study of ``args.n_trials`` trials; its history and cost."""
    settings = sampler_settings(args, preset, sampler, seed)
    res = tune(
        ds,
        settings,
        preset.space,
        storage=f"sqlite:///{out / 'optuna.db'}",
        study_name=f"{args.data}-{args.model}-{args.task}-{sampler}-seed{seed}-{time.time_ns()}",
        save=False,
        build_estimator=False,
        progress=False,
    )
    return {
        "history": res.history,
        "epochs_trained_total": res.epochs_trained_total,
        "n_pruned": res.n_pruned,
        "wall_s": res.wall_s,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--data", default="study", help="'study', 'ur3' or a data set / log file")
    ap.add_argument("--model", default="lstm", choices=("rnn", "lstm", "bilstm"))
    ap.add_argument("--task", default="regression", choices=("classification", "regression"))
    ap.add_argument("--space", default="quick", choices=("quick", "full"), help="study preset")
    ap.add_argument(
        "--bo", default=TuneSettings.sampler, choices=[s for s in SAMPLERS if s != "random"]
    )
    ap.add_argument("--n-trials", type=int, default=MIN_BUDGET, help="budget per sampler and seed")
    ap.add_argument(
        "--startup-trials",
        type=int,
        default=None,
        help="BO's random start-up trials (default: TuneSettings', a third of the budget, 2..10)",
    )
    add_ensemble_option(ap, "each sampler's trials (with --trial-ensembles)")
    ap.add_argument("--seeds", type=int, default=MIN_SEEDS)
    ap.add_argument("--first-seed", type=int, default=0, help="design on others than 0..4")
    ap.add_argument("--out", default="runs/bench/bo_vs_random")
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args()
    if args.n_trials < 1 or args.seeds < 2:
        ap.error("--n-trials must be >= 1 and --seeds >= 2")
    if args.startup_trials is not None and not 0 <= args.startup_trials <= args.n_trials:
        ap.error(f"--startup-trials must be in 0..{args.n_trials} (--n-trials)")
    try:
        args.ensemble_size, args.trial_ensemble = ensemble_seeds(args), trial_ensembles(args)
    except ValueError as err:
        ap.error(str(err))
    if args.n_trials < MIN_BUDGET or args.seeds < MIN_SEEDS:
        print(f"note: the measure is meant for >= {MIN_BUDGET} trials and >= {MIN_SEEDS} seeds")
    preset = PRESETS[args.space]
    print(f"torch threads: {set_threads(args.threads)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ds = load_data(
        args.data, seed=0, samples_per_state=preset.samples_per_state, cache_dir=out, progress=False
    )
    t0 = time.perf_counter()
    samplers = (args.bo, "random")
    rows = []
    for seed in range(args.first_seed, args.first_seed + args.seeds):
        runs = {s: run_sampler(ds, args, preset, s, seed, out) for s in samplers}
        cmp = compare_seed({s: r["history"] for s, r in runs.items()}, args.n_trials)
        rows.append({"seed": seed, **cmp, "runs": runs})
        for s in samplers:
            c = cmp["samplers"][s]
            print(
                f"seed {seed} {s:>6}: best {c['final_best']:.4f} (target {cmp['target']:.4f}), "
                f"trials to the target {c['trials'] if c['reached'] else 'missed'}, "
                f"pruned {runs[s]['n_pruned']}, epochs {runs[s]['epochs_trained_total']}, "
                f"{runs[s]['wall_s']:.0f} s",
                flush=True,
            )

    def column(sampler: str, key: str) -> list[float]:
        return [r["samplers"][sampler][key] for r in rows]

    summary: dict = {"args": vars(args), "rows": rows}
    for s in samplers:
        trials = column(s, "trials")
        summary[s] = {
            "mean_trials": statistics.fmean(trials),
            "reached": sum(column(s, "reached")),
            "final_best": column(s, "final_best"),
        }
        print(
            f"{s:>6}: trials to within {TARGET_REL_TOL:.0%} of the seed's best "
            f"{mean_sd(trials)} (reached in {sum(column(s, 'reached'))}/{len(rows)} seeds, "
            f"misses counted as {args.n_trials + 1}); final best {mean_sd(column(s, 'final_best'))}"
        )
    bo_best, random_best = column(args.bo, "final_best"), column("random", "final_best")
    diffs = [b - r for b, r in zip(bo_best, random_best, strict=True)]
    mean, _, half = mean_ci95(np.asarray(diffs, dtype=np.float64))
    lo, hi = mean - half, mean + half
    wins = sum(d < 0 for d in diffs)
    print(f"{args.bo}'s final best beats random search's in {wins}/{len(rows)} seeds")
    print(
        f"final best {args.bo} - random: {mean_sd(diffs)}, paired 95 % interval "
        f"[{lo:.4f}, {hi:.4f}]"
    )
    ratio = summary[args.bo]["mean_trials"] / summary["random"]["mean_trials"]
    summary.update(bo_wins=wins, final_best_diff_interval=[lo, hi], bo_over_random_trials=ratio)
    with atomic_write(out / "summary.json") as f:
        f.write(json.dumps(summary, indent=2).encode())
    print(
        f"wall time {time.perf_counter() - t0:.0f} s; data: {args.data}, model {args.model}, "
        f"task {args.task}, budget {args.n_trials} trials, seeds {args.first_seed}.."
        f"{args.first_seed + args.seeds - 1}, {args.bo}'s random start-up trials "
        f"{sampler_settings(args, preset, args.bo, args.first_seed).startup_trials}"
        + (f", trials as ensembles of {args.ensemble_size}" if args.trial_ensemble else "")
    )
    if "ur3" in str(args.data).lower():
        print(f"data set: {UR3_CREDIT_LINE}")
    print(f"bo_over_random_trials: {ratio:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
