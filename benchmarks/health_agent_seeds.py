"""The health agent over training seeds, on one health estimator: what PPO adds to its warm
start, and how much of the gap between the best baseline and the oracle each closes.

For each ``--seeds`` S, trains ``--config`` (default ``ppo_health``) with ``--health FILE``
into ``--out-prefix`` + S (skipped where that folder already holds a finished run), then
evaluates every run's final agent (``agent.zip``) and warm start (``pretrained.zip``) with the
baselines, the health-threshold baseline and the oracle in one evaluation on a held-out block
(same robots for all). Prints one row per seed, then over the seeds the mean ± sd of
``gap_closed`` for the final agents and for the warm starts, the paired difference final −
warm start per seed (95 % interval over the held-out episodes) and, last,

    final_beats_warm_start_seeds: K of N
    health_gap_closed: X

with X the final agents' mean ``gap_closed``.

    python benchmarks/health_agent_seeds.py --health runs/health/best-health.safetensors \
        --seeds 0 1 2 3 --timesteps 51200 --held-out-block 12000000 --episodes 30

Unlike ``benchmarks/maintenance_agent_seeds.py``, which runs the whole pipeline (a data set and
an estimator per seed, about an hour each), this holds the estimator fixed: the spread is the
agents' alone.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

FINAL, WARM = "final_s{}", "warm_s{}"


def _number(value: float | None) -> float:
    """``gap_closed`` as a float: nan where the oracle does not beat the best baseline."""
    return float("nan") if value is None else float(value)


def train_missing(args: argparse.Namespace) -> dict[int, Path]:
    """Each seed's run folder, training those that hold no finished run."""
    from agents.config import load_config
    from agents.training import train_agent

    runs = {}
    for seed in args.seeds:
        out = Path(f"{args.out_prefix}{seed}")
        if not (out / "agent.zip").is_file() or not (out / "pretrained.zip").is_file():
            overrides = {"seed": seed}
            if args.timesteps is not None:
                overrides["total_timesteps"] = args.timesteps
            config = load_config(args.config, **overrides)
            print(f"training seed {seed} into {out}", file=sys.stderr)
            train_agent(config, out, estimator_files={"health": args.health}, progress=False)
        runs[seed] = out
    return runs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--health", required=True, help="the health estimator file")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    parser.add_argument("--config", default="ppo_health")
    parser.add_argument("--timesteps", type=int, default=None, help="override total_timesteps")
    parser.add_argument("--out-prefix", default="runs/health_agent_s")
    parser.add_argument("--held-out-block", type=int, required=True, metavar="N")
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--tuning-episodes", type=int, default=8)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default=None, help="evaluation folder (default: beside the runs)")
    args = parser.parse_args(argv)
    if len(set(args.seeds)) != len(args.seeds) or len(args.seeds) < 2:
        parser.error("--seeds must be at least two different training seeds")

    from agents.commands import agents_environment
    from agents.config import load_config
    from agents.evaluate import EvaluationSettings, evaluate_all
    from agents.evaluation_report import print_evaluation
    from agents.evaluation_stats import gap_closed, paired_difference

    runs = train_missing(args)
    agents = {}
    for seed, run in runs.items():
        agents[FINAL.format(seed)] = str(run / "agent.zip")
        agents[WARM.format(seed)] = str(run / "pretrained.zip")
    settings = EvaluationSettings(
        episodes=args.episodes,
        tuning_episodes=args.tuning_episodes,
        workers=args.workers,
        max_episode_steps=load_config(args.config).max_episode_steps,  # as trained
        env=agents_environment(agents),
        held_out_block=args.held_out_block,
    )
    out = args.out or f"{args.out_prefix}eval_{args.held_out_block}"
    result = evaluate_all(
        out,
        agents=agents,
        settings=settings,
        health=args.health,
        primary=FINAL.format(args.seeds[0]),
        progress=False,
    )
    print_evaluation(result)
    policies = result["policies"]

    print(
        "\n| seed | final | warm start | final − warm start [95 % CI] | gap_closed final | warm |"
    )
    print("|---|---|---|---|---|---|")
    finals, warms, wins = [], [], 0
    for seed in runs:
        final, warm = FINAL.format(seed), WARM.format(seed)
        g_final = _number(gap_closed(policies, final)["gap_closed"])
        g_warm = _number(gap_closed(policies, warm)["gap_closed"])
        finals.append(g_final)
        warms.append(g_warm)
        delta = paired_difference(result, final, warm)
        lo, hi = delta["ci95"] or (float("nan"), float("nan"))
        wins += delta["difference"] > 0.0
        print(
            f"| {seed} | {policies[final]['mean_return']:.1f} | {policies[warm]['mean_return']:.1f}"
            f" | {delta['difference']:+.1f} [{lo:+.1f}, {hi:+.1f}] | {g_final:.3f} | {g_warm:.3f} |"
        )
    f, w = np.array(finals), np.array(warms)
    print(
        f"\nbest non-oracle baseline: {gap_closed(policies, FINAL.format(args.seeds[0]))['best_baseline']}"
    )
    print(f"gap_closed of the warm starts: {w.mean():.3f} ± {w.std(ddof=1):.3f}")
    print(
        f"gap_closed of the final agents: {f.mean():.3f} ± {f.std(ddof=1):.3f}, lowest {f.min():.3f}"
    )
    print(f"final_beats_warm_start_seeds: {wins} of {len(runs)}")
    print(f"health_gap_closed: {f.mean():.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
