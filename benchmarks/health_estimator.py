"""How well the health estimator knows the robot's health, on robots it never saw.

Records the training data (the data set block of :mod:`agents.seeds`), tunes the estimator
with BO on validation robots (or takes ``--estimator FILE``), then scores it on two sets of
robots recorded from a held-out seed block (``--held-out-block``, default 9,000,000, which
nothing fits on):

* held-out randomised robots (``randomize=True``, the training ranges);
* robots outside the training ranges (:func:`agents.environments.out_of_range`, as
  ``scara-pdm evaluate --out-of-range`` plays them): payload 3.5-4 kg (the class's top),
  friction x 1.25-1.5, magnet flux x 0.93-0.97, rotor inertia x 1.1-1.2, wear rate x 2.5-4
  (training: 0-4 kg, 0.8-1.25, 0.97-1.03, 0.9-1.1, 0.3-2.5).

Both are driven by the training's behaviour policy (runs at slow speed, maintenance at a
random wear or none), so that lives run to failure and lives cut short by a maintenance mix.
Printed per set: wear RMSE and bias by true-wear band; RUL RMSE, α-λ accuracy (α = 0.2,
λ = 0.5), prognostic horizon (Saxena et al. 2010; :mod:`predictors.health.metrics`) and the
coverage of the 90 % interval, against the label (the present wear rate) and, for α-λ and the
horizon, against the realised time to failure; obstruction accuracy. The goal lines come last.

Several ``--estimator`` files are scored on the same robots; the goal lines are the first
one's, and each other one gets a paired comparison over the held-out robots: the mean
difference of their per-robot high-wear RMSE with a 95 % t interval. ``--ensemble-seeds K``
makes the tuned estimator a seed ensemble of K networks.

    python benchmarks/health_estimator.py                  # small: minutes on 2 cores
    python benchmarks/health_estimator.py --preset large   # more robots and trials
    python benchmarks/health_estimator.py --estimator runs/health/best-health.safetensors
    python benchmarks/health_estimator.py --estimator ensemble.safetensors one.safetensors

The small preset records 24 training episodes and runs 3 BO trials; the large one 80 and 12,
with the recurrent inner encoder in the space (an hour or more on 2 cores).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


@dataclass(frozen=True)
class Preset:
    """Episodes recorded for training, BO trials, and held-out / out-of-range episodes."""

    train_episodes: int
    trials: int
    held_out_episodes: int
    out_of_range_episodes: int
    space: str


PRESETS = {
    "small": Preset(
        train_episodes=24, trials=3, held_out_episodes=12, out_of_range_episodes=8, space="default"
    ),
    "large": Preset(
        train_episodes=80, trials=12, held_out_episodes=40, out_of_range_episodes=24, space="large"
    ),
}


def report(name: str, ds, pred) -> dict:
    """Print one set's tables and return its scores."""
    import numpy as np

    from predictors.health.metrics import (
        largest_wear_rmse,
        obstruction_scores,
        rul_scores,
        wear_by_band,
    )

    run = ~ds.stop
    print(f"\n== {name}: {ds.episodes.size} episodes, {int(run.sum())} running periods ==")
    print(f"{'true wear band':<16}{'pairs':>8}{'RMSE':>9}{'bias':>9}")
    for row in wear_by_band(ds.wear[run], pred["wear"][run]):
        print(
            f"{row['low']:.1f}-{row['high']:.1f}{'':<9}{row['n']:>8}{row['rmse']:>9.4f}"
            f"{row['bias']:>+9.4f}"
        )
    high, n_high = largest_wear_rmse(ds.wear[run], pred["wear"][run])
    scores = {"wear_rmse_high": high, "n_high": n_high}
    scores.update(rul_scores(ds, pred))
    scores.update(obstruction_scores(ds, pred))
    print(f"wear_rmse_high (largest true wear 0.8-1.0, {n_high} periods): {high:.4f}")
    for key in (
        "rul_rmse_s",
        "interval_coverage_90",
        "rul_alpha_lambda",
        "prognostic_horizon_s",
        "rul_alpha_lambda_realised",
        "prognostic_horizon_s_realised",
        "obstruction_accuracy",
        "obstruction_recall",
        "obstruction_false_alarm",
    ):
        print(f"{key}: {scores[key]:.4f}")
    print(
        f"({scores['n_rul_pairs']} RUL pairs below the cap, {scores['n_failed_lives']} lives "
        "ending in failure)"
    )
    return {k: float(v) if np.isfinite(v) else float("nan") for k, v in scores.items()}


def per_robot_high_rmse(ds, pred) -> dict[int, float]:
    """Each episode's (robot's) high-wear RMSE, for the episodes that reach that band."""
    from predictors.health.metrics import largest_wear_rmse

    out = {}
    for e in ds.episodes:
        rows = (ds.episode == e) & ~ds.stop
        rmse, n = largest_wear_rmse(ds.wear[rows], pred["wear"][rows])
        if n:
            out[int(e)] = rmse
    return out


def paired_lines(names: list[str], per_robot: list[dict[int, float]]) -> list[str]:
    """Each estimator after the first against the first, paired over the robots both score."""
    import numpy as np

    from agents.evaluation_stats import mean_ci95

    lines = []
    for name, robots in zip(names[1:], per_robot[1:], strict=True):
        common = sorted(set(robots) & set(per_robot[0]))
        if not common:
            lines.append(f"paired: no held-out robot reaches wear 0.8 ({name}, {names[0]})")
            continue
        diff = np.array([robots[e] - per_robot[0][e] for e in common])
        mean, sd, half = mean_ci95(diff)
        better = int((diff > 0).sum())
        lines.append(
            f"paired over {len(common)} robots, per-robot wear RMSE (0.8-1.0) {name} - "
            f"{names[0]}: {mean:+.4f} ± {sd:.4f}, 95 % [{mean - half:+.4f}, {mean + half:+.4f}]; "
            f"{names[0]} lower on {better} of {len(common)}"
        )
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="small", choices=sorted(PRESETS))
    parser.add_argument(
        "--estimator",
        nargs="+",
        default=None,
        metavar="FILE",
        help="health estimator files (skip BO), scored on the same robots; the first one's "
        "figures are the goal lines",
    )
    parser.add_argument(
        "--ensemble-seeds",
        type=int,
        default=1,
        metavar="K",
        help="without --estimator: fit BO's best point as a seed ensemble of K networks",
    )
    parser.add_argument("--data", default=None, help="a training data set .npz (skip recording)")
    parser.add_argument("--out", default="runs/bench-health", help="output folder")
    parser.add_argument("--held-out-block", type=int, default=9_000_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    for field in ("train_episodes", "trials", "held_out_episodes", "out_of_range_episodes"):
        parser.add_argument(
            f"--{field.replace('_', '-')}", type=int, default=None, help="override the preset's"
        )
    parser.add_argument("--max-steps", type=int, default=None, help="cap on each episode")
    args = parser.parse_args()
    if args.estimator and args.ensemble_seeds != 1:
        parser.error("--ensemble-seeds applies to the tuned estimator, not to --estimator files")
    from predictors.tuning.settings import check_ensemble_size

    try:  # before anything is recorded
        check_ensemble_size(args.ensemble_seeds)
    except ValueError as err:
        parser.error(f"--ensemble-seeds: {err}")

    import torch

    from agents.environments import out_of_range
    from agents.health_data import HealthRecording, record_health_dataset
    from agents.seeds import DATASET, held_out_block
    from predictors.health.dataset import HealthDataset
    from predictors.health.estimator import load_health_estimator
    from predictors.health.tuning import LARGE_SPACE, HealthSearchSpace, tune_health

    torch.set_num_threads(args.threads)
    preset = dataclasses.replace(
        PRESETS[args.preset],
        **{
            k: getattr(args, k)
            for k in ("train_episodes", "trials", "held_out_episodes", "out_of_range_episodes")
            if getattr(args, k) is not None
        },
    )
    block = held_out_block(args.held_out_block)
    out = Path(args.out)
    start = time.perf_counter()
    if args.estimator:
        estimators = {f: load_health_estimator(f) for f in args.estimator}
        if len(estimators) < len(args.estimator):
            parser.error("--estimator names a file twice")
        for f, e in estimators.items():
            print(f"estimator: {f} ({e.spec.n_members} network(s))")
    else:
        if args.data:
            train = HealthDataset.load(args.data)
        else:
            train = record_health_dataset(
                HealthRecording(
                    n_episodes=preset.train_episodes, first_seed=DATASET, max_steps=args.max_steps
                ),
                progress=False,
            )
            train.save(out / "train.npz")
        print(train.summary())
        space = LARGE_SPACE if preset.space == "large" else HealthSearchSpace()
        result = tune_health(
            train,
            out,
            n_trials=preset.trials,
            space=space,
            seed=args.seed,
            study_name=f"health-bench-{args.preset}-{args.seed}",
            ensemble_size=args.ensemble_seeds,
            progress=False,
        )
        estimators = {"tuned": result.estimator}
        print(f"BO ({preset.trials} trials): best validation loss {result.best_value:.4f}")
        print(f"best params: {result.best_params}")
    print(f"(training and BO: {time.perf_counter() - start:.0f} s)")
    sets = {
        "held-out robots": ({}, preset.held_out_episodes, block),
        "out-of-range robots": (
            out_of_range(),
            preset.out_of_range_episodes,
            block + 500_000,
        ),
    }
    names = list(estimators)
    results, per_robot = {}, []
    for name, (kwargs, n, first) in sets.items():
        ds = record_health_dataset(
            HealthRecording(n_episodes=n, first_seed=first, max_steps=args.max_steps),
            env_kwargs=kwargs,
            progress=False,
        )
        for f, estimator in estimators.items():
            pred = estimator.predict(ds)
            label = name if len(names) == 1 else f"{name}, {f}"
            results[(name, f)] = report(label, ds, pred)
            if name == "held-out robots":
                per_robot.append(per_robot_high_rmse(ds, pred))
    if len(names) > 1:
        print()
        print("\n".join(paired_lines(names, per_robot)))
    held = results[("held-out robots", names[0])]
    print(f"\n(total {time.perf_counter() - start:.0f} s; held-out seed block {block:,})")
    print(f"wear_rmse_high: {held['wear_rmse_high']:.4f}  (goal <= 0.04)")
    print(f"rul_alpha_lambda: {held['rul_alpha_lambda']:.4f}  (goal >= 0.8)")
    print(f"interval_coverage_90: {held['interval_coverage_90']:.4f}  (goal 0.85-0.95)")
    oor = results[("out-of-range robots", names[0])]
    print(
        f"out_of_range: wear_rmse_high {oor['wear_rmse_high']:.4f}, rul_alpha_lambda "
        f"{oor['rul_alpha_lambda']:.4f}, interval_coverage_90 {oor['interval_coverage_90']:.4f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
