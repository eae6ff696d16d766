"""The maintenance decision is a real problem: returns of simple policies on fixed seeds.

Interval and threshold are searched on training seeds (the evaluation's search,
:func:`agents.baseline_search.search_parameters`: a grid, then steps past its end where the best
lies), then every policy runs on the same held-out seeds (>= 30 episodes) of the default
(not randomised) robot:

* run-to-failure ("always action 0") must fail in most episodes;
* maintaining at every chance (interval 1) must earn less than the best fixed interval;
* the oracle (reads ``info["health"]``, maintains at a threshold) must beat the best interval.

With the environment's default maintenance lead time (60 s; ``--lead-time S`` sets another,
0 for the stop at the flag) the oracle calls ahead and slows while it waits where the nominal
speed would not reach the stop (:class:`agents.baselines.Oracle`); the table reports each
policy's share of slow periods.

    python benchmarks/maintenance_problem.py [--episodes 30] [--workers 2] [--lead-time S]

Last line: ``oracle_over_best_interval: X`` (goal X > 1).
"""

from __future__ import annotations

import argparse
import time

from agents.baseline_search import search_parameters
from agents.evaluation_stats import summarise
from agents.policy_specs import PolicySpec, run_specs
from scara_gym.envs.maintenance import MaintenanceConfig

TRAIN_SEEDS = range(10_000, 10_008)
HELD_OUT_START = 20_000
GRIDS = {"fixed_interval": (80, 120, 160, 220, 300), "oracle": (0.7, 0.8, 0.9, 0.95)}
MAX_STEPS = 600


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--episodes", type=int, default=30, help="held-out episodes per policy (>= 30)"
    )
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    parser.add_argument(
        "--lead-time",
        type=float,
        default=None,
        help="the maintenance lead time [s] (default: the environment's, 60 s; 0: none)",
    )
    args = parser.parse_args()
    if args.episodes < 30:
        parser.error(f"--episodes must be >= 30, got {args.episodes}")
    if args.lead_time is not None and not args.lead_time >= 0.0:
        parser.error(f"--lead-time must be a number of seconds >= 0, got {args.lead_time}")
    # the default robot, with the lead time asked for
    env_kwargs = {} if args.lead_time is None else {"maintenance": {"lead_time_s": args.lead_time}}
    print(
        f"maintenance lead time: {MaintenanceConfig(**env_kwargs.get('maintenance', {})).lead_time_s:g} s"
    )
    held_out = list(range(HELD_OUT_START, HELD_OUT_START + args.episodes))
    progress = not args.no_progress
    t0 = time.perf_counter()
    tuned = [
        PolicySpec("fixed_interval", "fixed_interval", 1),
        PolicySpec("oracle", "oracle", 0.9),
    ]
    search, chosen = search_parameters(
        tuned,
        list(TRAIN_SEEDS),
        env_kwargs,
        MAX_STEPS,
        grids=GRIDS,
        workers=args.workers,
        progress=progress,
    )
    print(f"tuning on {len(TRAIN_SEEDS)} training seeds (value: mean return):")
    for name, rows in search.items():
        print(f"  {name}: " + ", ".join(f"{r['value']:g}: {r['mean_return']:.1f}" for r in rows))
    interval, threshold = int(chosen["fixed_interval"]), chosen["oracle"]
    specs = [
        PolicySpec("always action 0 (run to failure)", "run_to_failure"),
        PolicySpec("maintain at every chance (interval 1)", "fixed_interval", 1),
        PolicySpec(f"best fixed interval ({interval} steps)", "fixed_interval", interval),
        PolicySpec(f"oracle (health >= {threshold:g})", "oracle", threshold),
    ]
    stats = run_specs(
        specs, held_out, env_kwargs, MAX_STEPS, workers=args.workers, progress=progress
    )
    rows = {spec.name: summarise(s) for spec, s in zip(specs, stats, strict=True)}
    print(f"\nheld-out seeds: {len(held_out)} episodes per policy")
    print(
        f"{'policy':40s} {'mean return':>12s} {'95% CI':>8s} {'failures':>9s} {'maint./ep':>10s}"
        f" {'slow share':>11s}"
    )
    for name, row in rows.items():
        print(
            f"{name:40s} {row['mean_return']:12.1f} {row['ci95_half_width']:8.1f} "
            f"{row['failures']:6d}/{row['episodes']:<3d}{row['maintenances']:9.2f}"
            f" {row['slow_share']:11.2f}"
        )
    run_to_failure, every, best, oracle = rows.values()
    fails = run_to_failure["failures"]
    print(
        f"\nrun-to-failure fails in most episodes: {fails}/{len(held_out)}"
        f" -> {fails > len(held_out) / 2}"
    )
    print(
        f"maintain at every chance < best interval: {every['mean_return']:.1f} < "
        f"{best['mean_return']:.1f} -> {every['mean_return'] < best['mean_return']}"
    )
    print(
        f"oracle > best interval: {oracle['mean_return']:.1f} > {best['mean_return']:.1f}"
        f" -> {oracle['mean_return'] > best['mean_return']}"
    )
    print(f"wall time: {time.perf_counter() - t0:.0f} s")
    print(f"oracle_over_best_interval: {oracle['mean_return'] / best['mean_return']:.3f}")


if __name__ == "__main__":
    main()
