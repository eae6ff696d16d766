"""The health agent over training seeds, on one health estimator: what PPO adds to its warm
start, how much of the gap between the best baseline and the oracle each closes, and, with
``--ablation``, what the estimator adds over the same config without it.

For each ``--seeds`` S, trains ``--config`` (default ``ppo_health``) with ``--health FILE``
into ``--out-prefix`` + S (skipped where that folder already holds a finished run), then
evaluates every run's final agent (``agent.zip``) and warm start (``pretrained.zip``, left out
with ``--no-warm-starts``) with the baselines, the health-threshold baseline and the oracle in
one evaluation on a held-out block (same robots for all). Prints one row per seed, then over
the seeds the mean ± sd of ``gap_closed`` for the final agents and for the warm starts, the
paired difference final − warm start per seed (95 % interval over the held-out episodes) and

    final_beats_warm_start_seeds: K of N
    health_gap_closed: X

with X the final agents' mean ``gap_closed`` (the first line only with the warm starts).

``--ablation`` also trains, per seed, the same config without the estimator (same seed, same
timesteps, into ``--ablation-prefix`` + S, skipped where finished): a health config without
its estimator file reads the generic per-period current summaries
(:func:`agents.teacher_runs.own_inputs`, :class:`agents.current_inputs.CurrentSummaryInputs`),
as the pipeline's ``ppo_currents``. Its final agent plays in the same evaluation (its file
names its inputs, so it is evaluated as any agent); the benchmark prints per seed the paired
difference agent − ablation over the held-out episodes, over the seeds the mean ± sd of both
and the paired difference with its 95 % interval over seeds, and last

    health_minus_ablation_return: X

``--compare-prefix P`` evaluates, per seed, the finished run ``P`` + S (say, the agents of an
earlier config) in the same evaluation, as ``compared_s{S}``, and prints the same paired
comparison against it, last ``health_minus_compared_return: X``: a change to the agent judged on
the same held-out robots as the agents it would replace.

``--out-of-range`` plays the evaluation (and tunes the baselines) on robots outside the
training ranges (:func:`agents.environments.out_of_range`: payload, friction, magnet flux,
rotor inertia and wear rate beyond the randomisation's); the agents are trained as always.

    python benchmarks/health_agent_seeds.py --health runs/health/best-health.safetensors \
        --seeds 0 1 2 3 --timesteps 51200 --held-out-block 12000000 --episodes 30

Unlike ``benchmarks/maintenance_agent_seeds.py``, which runs the whole pipeline (a data set and
an estimator per seed, about an hour each), this holds the estimator fixed: the spread is the
agents' alone.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents import RECOMMENDED_CONFIG  # noqa: E402

FINAL, WARM, ABLATION, COMPARED = "final_s{}", "warm_s{}", "ablation_s{}", "compared_s{}"


def _number(value: float | None) -> float:
    """``gap_closed`` as a float: nan where the oracle does not beat the best baseline."""
    return float("nan") if value is None else float(value)


def _finished(run: Path) -> bool:
    return (run / "agent.zip").is_file() and (run / "pretrained.zip").is_file()


def _run_timesteps(run: Path) -> int:
    """The ``total_timesteps`` a finished run was trained with (its ``config.json``)."""
    return int(json.loads((run / "config.json").read_text())["config"]["total_timesteps"])


def train_missing(args: argparse.Namespace, prefix: str, health: str | None) -> dict[int, Path]:
    """Each seed's run folder under ``prefix``, training those that hold no finished run: on
    the ``health`` estimator file, or without an estimator (the current summaries) for None."""
    from agents.config import load_config
    from agents.training import train_agent

    runs = {}
    for seed in args.seeds:
        out = Path(f"{prefix}{seed}")
        if not _finished(out):
            overrides = {"seed": seed}
            if args.timesteps is not None:
                overrides["total_timesteps"] = args.timesteps
            config = load_config(args.config, **overrides)
            inputs = "the health estimator" if health else "the current summaries"
            print(f"training seed {seed} on {inputs} into {out}", file=sys.stderr)
            files = {"health": health} if health else None
            train_agent(config, out, estimator_files=files, progress=False)
        runs[seed] = out
    return runs


def check_budgets(runs: dict[int, Path], others: dict[int, Path], what: str = "ablation") -> None:
    """Refuse another run (an ablation, a compared agent) trained for other timesteps than
    its seed's agent: the comparison is of inputs or configs at one budget."""
    for seed, run in runs.items():
        agent, other = _run_timesteps(run), _run_timesteps(others[seed])
        if agent != other:
            hint = "runs of the same budget (or none)" if what == "ablation" else "such runs"
            raise ValueError(
                f"seed {seed}: the agent in {run} was trained for {agent} timesteps and the "
                f"{what} in {others[seed]} for {other}; --{what}-prefix must hold {hint}"
            )


def finished_runs(prefix: str, seeds: list[int]) -> dict[int, Path]:
    """The finished run of every seed under ``prefix`` (FileNotFoundError naming the first
    that is missing)."""
    runs = {seed: Path(f"{prefix}{seed}") for seed in seeds}
    for seed, run in runs.items():
        if not (run / "agent.zip").is_file():
            raise FileNotFoundError(
                f"--compare-prefix {prefix}: seed {seed} has no finished run ({run / 'agent.zip'})"
            )
    return runs


def print_warm_starts(result: dict, seeds: list[int], warm: bool) -> np.ndarray:
    """The per-seed table of final agents (and warm starts), the spread of ``gap_closed`` and
    the final-beats-warm-start count; returns the final agents' ``gap_closed``."""
    from agents.evaluation_stats import gap_closed, paired_difference

    policies = result["policies"]
    if warm:
        print(
            "\n| seed | final | warm start | final − warm start [95 % CI] | gap_closed final"
            " | warm |"
        )
        print("|---|---|---|---|---|---|")
    else:
        print("\n| seed | final | gap_closed final |")
        print("|---|---|---|")
    finals, warms, wins = [], [], 0
    for seed in seeds:
        final = FINAL.format(seed)
        g_final = _number(gap_closed(policies, final)["gap_closed"])
        finals.append(g_final)
        if not warm:
            print(f"| {seed} | {policies[final]['mean_return']:.1f} | {g_final:.3f} |")
            continue
        start = WARM.format(seed)
        g_warm = _number(gap_closed(policies, start)["gap_closed"])
        warms.append(g_warm)
        delta = paired_difference(result, final, start)
        lo, hi = delta["ci95"] or (float("nan"), float("nan"))
        wins += delta["difference"] > 0.0
        print(
            f"| {seed} | {policies[final]['mean_return']:.1f}"
            f" | {policies[start]['mean_return']:.1f}"
            f" | {delta['difference']:+.1f} [{lo:+.1f}, {hi:+.1f}] | {g_final:.3f} | {g_warm:.3f} |"
        )
    f = np.array(finals)
    best = gap_closed(policies, FINAL.format(seeds[0]))["best_baseline"]
    print(f"\nbest non-oracle baseline: {best}")
    if warm:
        w = np.array(warms)
        print(f"gap_closed of the warm starts: {w.mean():.3f} ± {w.std(ddof=1):.3f}")
    print(
        f"gap_closed of the final agents: {f.mean():.3f} ± {f.std(ddof=1):.3f}, lowest {f.min():.3f}"
    )
    if warm:
        print(f"final_beats_warm_start_seeds: {wins} of {len(seeds)}")
    return f


def print_paired(result: dict, seeds: list[int], other: str = ABLATION) -> float:
    """Per seed the paired difference final agent − its ablation (``other`` = ``ABLATION``)
    or compared run (``COMPARED``) over the held-out episodes, over the seeds both agents'
    mean return ± sd and the paired difference with its 95 % interval; returns that mean
    difference."""
    from agents.evaluation_stats import gap_closed, mean_ci95, paired_difference

    policies = result["policies"]
    name = "ablation" if other == ABLATION else "compared"
    title = "ablation (current summaries)" if other == ABLATION else "compared run"
    print(f"\n| seed | agent | {title} | agent − {name} [95 % CI] | gap_closed {name} |")
    print("|---|---|---|---|---|")
    agent, ablation, deltas = [], [], []
    for seed in seeds:
        final, plain = FINAL.format(seed), other.format(seed)
        delta = paired_difference(result, final, plain)
        lo, hi = delta["ci95"] or (float("nan"), float("nan"))
        agent.append(policies[final]["mean_return"])
        ablation.append(policies[plain]["mean_return"])
        deltas.append(delta["difference"])
        g_plain = _number(gap_closed(policies, plain)["gap_closed"])
        print(
            f"| {seed} | {agent[-1]:.1f} | {ablation[-1]:.1f}"
            f" | {delta['difference']:+.1f} [{lo:+.1f}, {hi:+.1f}] | {g_plain:.3f} |"
        )
    a, b = np.array(agent), np.array(ablation)
    mean, sd, half = mean_ci95(np.array(deltas))
    lo, hi = (mean - half, mean + half) if math.isfinite(half) else (math.nan, math.nan)
    print(f"\nmean return of the agents on the estimator: {a.mean():.1f} ± {a.std(ddof=1):.1f}")
    print(f"mean return of the {name} runs: {b.mean():.1f} ± {b.std(ddof=1):.1f}")
    print(
        f"agent − {name} over {len(seeds)} seeds: {mean:+.1f} ± {sd:.1f}"
        f" [95 % CI {lo:+.1f}, {hi:+.1f}]"
    )
    print(f"{name}_below_agent_seeds: {sum(d > 0.0 for d in deltas)} of {len(seeds)}")
    return mean


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--health", required=True, help="the health estimator file")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    parser.add_argument("--config", default=RECOMMENDED_CONFIG)
    parser.add_argument("--timesteps", type=int, default=None, help="override total_timesteps")
    parser.add_argument("--out-prefix", default="runs/health_agent_s")
    parser.add_argument(
        "--ablation",
        action="store_true",
        help="also train and evaluate the config without the estimator (current summaries)",
    )
    parser.add_argument(
        "--ablation-prefix",
        default=None,
        help="the ablation runs (default: <out-prefix>ablation_s)",
    )
    parser.add_argument(
        "--compare-prefix",
        default=None,
        help="also evaluate the finished runs <prefix><seed> (say, an earlier config's) and "
        "compare the agents with them on the same robots",
    )
    parser.add_argument(
        "--no-warm-starts", action="store_true", help="leave the warm starts out of the evaluation"
    )
    parser.add_argument("--held-out-block", type=int, required=True, metavar="N")
    parser.add_argument(
        "--out-of-range",
        action="store_true",
        help="evaluate on robots outside the training ranges (agents.environments.out_of_range)",
    )
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--tuning-episodes", type=int, default=8)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default=None, help="evaluation folder (default: beside the runs)")
    args = parser.parse_args(argv)
    if len(set(args.seeds)) != len(args.seeds) or len(args.seeds) < 2:
        parser.error("--seeds must be at least two different training seeds")
    if args.ablation_prefix is not None and not args.ablation:
        parser.error("--ablation-prefix is for --ablation")
    ablation_prefix = args.ablation_prefix or f"{args.out_prefix}ablation_s"
    if args.ablation and ablation_prefix == args.out_prefix:
        parser.error("--ablation-prefix must differ from --out-prefix")

    from agents.commands import agents_environment
    from agents.config import load_config
    from agents.environments import out_of_range
    from agents.evaluate import EvaluationSettings, evaluate_all
    from agents.evaluation_report import print_evaluation

    runs = train_missing(args, args.out_prefix, args.health)
    ablations = train_missing(args, ablation_prefix, None) if args.ablation else {}
    if ablations:
        check_budgets(runs, ablations)
    compared = finished_runs(args.compare_prefix, args.seeds) if args.compare_prefix else {}
    if compared:
        check_budgets(runs, compared, "compare")
    agents = {}
    for seed, run in runs.items():
        agents[FINAL.format(seed)] = str(run / "agent.zip")
        if not args.no_warm_starts:
            agents[WARM.format(seed)] = str(run / "pretrained.zip")
    for seed, run in ablations.items():
        agents[ABLATION.format(seed)] = str(run / "agent.zip")
    for seed, run in compared.items():
        agents[COMPARED.format(seed)] = str(run / "agent.zip")
    env = agents_environment(agents)
    settings = EvaluationSettings(
        episodes=args.episodes,
        tuning_episodes=args.tuning_episodes,
        workers=args.workers,
        max_episode_steps=load_config(args.config).max_episode_steps,  # as trained
        env=out_of_range(env) if args.out_of_range else env,
        held_out_block=args.held_out_block,
    )
    robots = "_out_of_range" if args.out_of_range else ""
    out = args.out or f"{args.out_prefix}eval_{args.held_out_block}{robots}"
    result = evaluate_all(
        out,
        agents=agents,
        settings=settings,
        health=args.health,
        primary=FINAL.format(args.seeds[0]),
        progress=False,
    )
    print_evaluation(result)
    finals = print_warm_starts(result, args.seeds, not args.no_warm_starts)
    if args.ablation:
        difference = print_paired(result, args.seeds)
    if compared:
        against = print_paired(result, args.seeds, COMPARED)
    if args.out_of_range:
        print("robots: outside the training ranges (--out-of-range)")
    print(f"health_gap_closed: {finals.mean():.3f}")
    if args.ablation:
        print(f"health_minus_ablation_return: {difference:+.1f}")
    if compared:
        print(f"health_minus_compared_return: {against:+.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
