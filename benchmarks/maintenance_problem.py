"""The maintenance decision is a real problem: returns of simple policies on fixed seeds.

Interval and threshold are chosen on training seeds, then every policy runs on the same
held-out seeds (>= 30 episodes):

* run-to-failure ("always action 0") must fail in most episodes;
* "flag maintenance every step" must earn less than the best fixed-interval policy;
* the oracle (reads ``info["health"]``, maintains at a threshold) must beat the best interval.

    python benchmarks/maintenance_problem.py [--episodes 30] [--workers 2]

Last line: ``oracle_over_best_interval: X`` (goal X > 1).
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

import gymnasium as gym
import numpy as np

import scara_gym  # noqa: F401
from agents.baselines import ConstantAction, FixedInterval, Oracle, Policy
from agents.evaluation import EpisodeStats, run_episode

TRAIN_SEEDS = range(10_000, 10_008)
HELD_OUT_START = 20_000
INTERVALS = (80, 120, 160, 220, 300)
THRESHOLDS = (0.7, 0.8, 0.9, 0.95)


def _episode(task: tuple[Policy, int]) -> EpisodeStats:
    policy, seed = task
    env = gym.make("ScaraCurrent-v0")
    try:
        return run_episode(env, policy, seed)
    finally:
        env.close()


def run_all(pool: ProcessPoolExecutor, policies: list[Policy], seeds) -> list[list[EpisodeStats]]:
    tasks = [(p, s) for p in policies for s in seeds]
    results = list(pool.map(_episode, tasks))
    n = len(seeds)
    return [results[i * n : (i + 1) * n] for i in range(len(policies))]


def summary(stats: list[EpisodeStats]) -> tuple[float, float, int, float]:
    returns = np.array([s.episode_return for s in stats])
    half_width = 1.96 * returns.std(ddof=1) / np.sqrt(len(returns)) if len(returns) > 1 else 0.0
    return (
        float(returns.mean()),
        float(half_width),
        sum(s.failed for s in stats),
        float(np.mean([s.maintenances for s in stats])),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--episodes", type=int, default=30, help="held-out episodes per policy (>= 30)"
    )
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    held_out = list(range(HELD_OUT_START, HELD_OUT_START + args.episodes))
    t0 = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        train = list(TRAIN_SEEDS)
        interval_returns = [
            summary(r)[0] for r in run_all(pool, [FixedInterval(k) for k in INTERVALS], train)
        ]
        best_interval = INTERVALS[int(np.argmax(interval_returns))]
        oracle_returns = [
            summary(r)[0] for r in run_all(pool, [Oracle(t) for t in THRESHOLDS], train)
        ]
        best_threshold = THRESHOLDS[int(np.argmax(oracle_returns))]
        print(
            f"tuning on {len(train)} training seeds: intervals {dict(zip(INTERVALS, np.round(interval_returns, 1), strict=True))}"
        )
        print(
            f"  oracle thresholds {dict(zip(THRESHOLDS, np.round(oracle_returns, 1), strict=True))}"
        )
        policies = {
            "always action 0 (run to failure)": ConstantAction(0),
            "flag maintenance every step": ConstantAction(2),
            f"best fixed interval ({best_interval} steps)": FixedInterval(best_interval),
            f"oracle (health >= {best_threshold})": Oracle(best_threshold),
        }
        results = dict(zip(policies, run_all(pool, list(policies.values()), held_out), strict=True))
    print(f"\nheld-out seeds: {len(held_out)} episodes per policy")
    print(f"{'policy':40s} {'mean return':>12s} {'95% CI':>8s} {'failures':>9s} {'maint./ep':>10s}")
    rows = {}
    for name, stats in results.items():
        mean, ci, failures, maint = summary(stats)
        rows[name] = mean
        print(f"{name:40s} {mean:12.1f} {ci:8.1f} {failures:6d}/{len(stats):<3d}{maint:9.2f}")
    values = list(rows.values())
    run_to_failure, always, interval, oracle = values
    fails = summary(results[next(iter(results))])[2]
    print(
        f"\nrun-to-failure fails in most episodes: {fails}/{len(held_out)} -> {fails > len(held_out) / 2}"
    )
    print(
        f"maintain-every-step < best interval: {always:.1f} < {interval:.1f} -> {always < interval}"
    )
    print(f"oracle > best interval: {oracle:.1f} > {interval:.1f} -> {oracle > interval}")
    print(f"wall time: {time.perf_counter() - t0:.0f} s")
    print(f"oracle_over_best_interval: {oracle / interval:.3f}")


if __name__ == "__main__":
    main()
