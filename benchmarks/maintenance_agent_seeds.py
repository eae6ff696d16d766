"""The maintenance agent over training seeds: what several runs of
``benchmarks/maintenance_agent.py`` (one per ``--seed``, same config) give together.

One run's ``gap_closed`` and its paired difference between PPO + estimator and PPO on the
currents alone hold for that run's trained agents; a new seed draws a new data set, estimator,
warm start and PPO run. This prints one row per run, then over the runs: the mean
``gap_closed`` with its spread, how many runs reach 0.8, and the mean difference between the
two agents with a 95 % Student-t interval over the runs (each run one draw), and pooled over
their held-out episodes (conditional on the trained agents). The runs play the same held-out
seeds, and a robot that is hard for one run's ablation tends to be hard for another's: an
episode played by several runs counts once, with its mean difference over them, so that the
interval is over robots, not over plays.

    python benchmarks/maintenance_agent_seeds.py runs/bench_agent_s0 runs/bench_agent_s1 ...

``--train SEED ...`` first runs the pipeline of ``benchmarks/maintenance_agent.py`` for each
seed (into ``--out-prefix`` + seed), then summarises those runs and any others given. The
runs go one after another here (``--parallel`` at a time with ``--executor local``) or as
Ray tasks of ``--workers`` CPUs each (``--executor ray``; the output folders must then lie on
a file system that every node shares):

    python benchmarks/maintenance_agent_seeds.py --train 0 1 2 3 --executor ray \
        --ray-address HEAD_IP:6379 --out-prefix /shared/runs/bench_agent_s
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents import RECOMMENDED_CONFIG  # noqa: E402
from agents.evaluate import load_evaluation  # noqa: E402
from agents.evaluation_stats import mean_ci95, paired_difference  # noqa: E402

AGENT, ABLATION, WARM_START = "ppo_estimator", "ppo_currents", "warm_start_estimator"
GOAL = 0.8  # the gap_closed the issue asks for


def _seed(run: Path) -> str:
    """The training seed of a run (its agent's config), or '?'."""
    config = run / "agents" / AGENT / "config.json"
    if not config.is_file():
        return "?"
    return str(json.loads(config.read_text())["config"].get("seed", "?"))


def _interval(values: np.ndarray) -> str:
    mean, _, half = mean_ci95(values)
    return (
        f"{mean:+.1f} [{mean - half:+.1f}, {mean + half:+.1f}]"
        if math.isfinite(half)
        else f"{mean:+.1f}"
    )


def train_seed(
    preset: str, out: str, config: str, workers: int, seed: int, held_out_block: int | None
) -> str:
    """One run of the benchmark's pipeline (no recording) into ``out``; returns ``out``."""
    from agents.pipeline import run_pipeline

    run_pipeline(
        preset,
        out,
        config=config,
        workers=workers,
        seed=seed,
        record=False,
        progress=False,
        **({} if held_out_block is None else {"held_out_block": held_out_block}),
    )
    return out


def train_seeds(args: argparse.Namespace) -> list[Path]:
    """The runs of ``args.train`` on the chosen executor, in seed order."""
    from agents.executors import LocalExecutor, make_executor

    if args.executor == "ray":
        executor = make_executor("ray", workers=args.workers, ray_address=args.ray_address)
    else:
        executor = LocalExecutor(args.parallel)
    calls = [
        (args.preset, f"{args.out_prefix}{seed}", args.config, args.workers, seed, args.block)
        for seed in args.train
    ]
    outs: dict[int, Path] = {}
    with executor:
        for i, out in executor.run(train_seed, calls, cpus=args.workers):
            outs[i] = Path(out)
            print(f"trained seed {args.train[i]} into {out}", file=sys.stderr)
    print(executor.report.summary(), file=sys.stderr)
    return [outs[i] for i in range(len(calls))]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="*", type=Path, help="--out folders of maintenance_agent.py")
    parser.add_argument(
        "--train", type=int, nargs="+", default=[], metavar="SEED", help="run these seeds first"
    )
    parser.add_argument("--out-prefix", default="runs/bench_agent_s")
    parser.add_argument("--preset", default="small", choices=("demo", "small", "full"))
    parser.add_argument(
        "--config", default=RECOMMENDED_CONFIG, help="agents/configs name or a TOML path"
    )
    parser.add_argument("--workers", type=int, default=2, help="processes of each run")
    parser.add_argument(
        "--parallel", type=int, default=1, help="with --executor local: runs at a time"
    )
    parser.add_argument("--executor", choices=("local", "ray"), default="local")
    parser.add_argument("--ray-address", default="auto")
    parser.add_argument("--held-out-block", dest="block", type=int, default=None, metavar="N")
    args = parser.parse_args(argv)
    if not args.runs and not args.train:
        parser.error("give run folders, --train SEED ..., or both")
    if args.train:
        args.runs = [*train_seeds(args), *args.runs]

    gaps, differences = [], []
    per_episode: defaultdict[int, list[float]] = defaultdict(list)
    print(f"| seed | gap_closed | {AGENT} | {ABLATION} | {WARM_START} | estimator - currents |")
    print("|---|---|---|---|---|---|")
    for run in args.runs:
        path = run / "evaluation" / "evaluation.json"
        if not path.is_file():
            raise FileNotFoundError(f"runs: {run} holds no evaluation/evaluation.json")
        result = load_evaluation(path)
        policies = result["policies"]
        missing = [name for name in (AGENT, ABLATION) if name not in policies]
        if missing or result.get("gap_closed") is None:
            raise ValueError(f"runs: {run} has no gap_closed or lacks {missing} (ablation off?)")
        delta = paired_difference(result, AGENT, ABLATION)
        for seed, difference in zip(delta["seeds"], delta["differences"], strict=True):
            per_episode[seed].append(difference)
        gaps.append(result["gap_closed"])
        differences.append(delta["difference"])
        warm = policies.get(WARM_START, {}).get("mean_return", math.nan)
        print(
            f"| {_seed(run)} | {result['gap_closed']:.3f} | {policies[AGENT]['mean_return']:.1f} | "
            f"{policies[ABLATION]['mean_return']:.1f} | {warm:.1f} | {delta['difference']:+.1f} |"
        )
    g = np.array(gaps)
    spread = f" ± {g.std(ddof=1):.3f}" if g.size > 1 else ""
    print(f"\nruns: {g.size}; gap_closed >= {GOAL}: {int(np.sum(g >= GOAL))} of {g.size}")
    print(f"{AGENT} - {ABLATION}, over runs: {_interval(np.array(differences))}")
    pooled = np.array([np.mean(d) for d in per_episode.values()])
    plays = sum(len(d) for d in per_episode.values())
    print(
        f"{AGENT} - {ABLATION}, pooled over {pooled.size} held-out episodes ({plays} plays, "
        f"each episode its mean over the runs that played it): {_interval(pooled)}"
    )
    print(f"mean gap_closed: {g.mean():.3f}{spread}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
