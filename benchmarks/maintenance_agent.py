"""How much of the gap between the best baseline and the oracle a PPO agent with the estimator
closes, on held-out episodes of randomised robots.

Runs the whole pipeline with the ``small`` preset (:mod:`agents.pipeline`; under an hour on 2
CPU cores) and the recommended config ``ppo_health``: records the health data set,
Bayesian-optimises the health estimator, trains PPO on its estimate and PPO on the summaries of
the same currents without it (the ablation, same budget), tunes the baselines and the oracle
on tuning episodes and evaluates everything, the agent's warm start too, on 50 held-out
episodes. Prints the evaluation table, the Markdown table for the README, the paired
differences agent − ablation and agent − warm start, and last the line

    gap_closed: X

with X = (PPO + estimator - best non-oracle baseline) / (oracle - best non-oracle baseline).

    python benchmarks/maintenance_agent.py [--out runs/bench_agent] [--preset small]
        [--config ppo_health] [--seed 0] [--held-out-block 8000000] [--executor local|ray]
        [--ray-address HEAD:PORT]

``--config engineered_features`` (or ``ppo``, ``ppo_drag``) runs the agents on hand-made
current features and the maintenance estimator instead, the baseline the health agent is
measured against.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents import RECOMMENDED_CONFIG  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/bench_agent")
    parser.add_argument("--preset", default="small", choices=("demo", "small", "full"))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--config", default=RECOMMENDED_CONFIG, help="agents/configs name or a TOML path"
    )
    parser.add_argument("--seed", type=int, default=0, help="estimator tuning and training seed")
    parser.add_argument(
        "--held-out-block",
        type=int,
        default=None,
        metavar="N",
        help="first seed of the held-out block (default agents.seeds.HELD_OUT); a fresh block "
        "for each reported figure",
    )
    parser.add_argument("--no-progress", action="store_true")
    from agents.commands import add_executor_arguments

    add_executor_arguments(parser)
    args = parser.parse_args()

    from agents.evaluate import load_evaluation
    from agents.evaluation_report import markdown_table
    from agents.evaluation_stats import paired_difference
    from agents.pipeline import run_pipeline

    summary = run_pipeline(
        args.preset,
        args.out,
        config=args.config,
        workers=args.workers,
        seed=args.seed,
        record=False,
        progress=not args.no_progress,
        executor=args.executor,
        ray_address=args.ray_address,
        **({} if args.held_out_block is None else {"held_out_block": args.held_out_block}),
    )
    result = load_evaluation(summary["paths"]["evaluation"])
    print()
    print(markdown_table(result))
    print()
    for other, label in (
        ("ppo_currents", "the ablation"),
        ("warm_start_estimator", "its warm start"),
    ):
        delta = paired_difference(result, "ppo_estimator", other)
        if delta is not None:
            ci = delta["ci95"]
            ci_text = f" [{ci[0]:+.1f}, {ci[1]:+.1f}]" if ci else ""
            print(
                f"PPO + estimator - {label}: {delta['difference']:+.1f}{ci_text} mean return "
                f"(95 % CI, paired over {delta['episodes']} seeds)"
            )
    print(f"best non-oracle baseline: {result.get('best_baseline')}")
    gap = result.get("gap_closed")
    print(f"gap_closed: {gap:.3f}" if gap is not None else "gap_closed: nan")
    return 0


if __name__ == "__main__":
    sys.exit(main())
