"""Sub-commands of the agents: ``train``, ``evaluate`` and ``demo``."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from agents import RECOMMENDED_CONFIG
from agents.workers import WORKERS_PER_CPU, check_workers, max_workers
from predictors.cli import integer_at_least


def _agent_item(text: str) -> tuple[str, str]:
    name, sep, path = text.partition("=")
    if not sep or not name or not path:
        raise argparse.ArgumentTypeError(
            f"must be NAME=PATH (e.g. ppo_estimator=agent.zip), got {text!r}"
        )
    return name, path


def worker_count(text: str) -> int:
    """An argparse type: a number of worker processes, 1..:func:`agents.workers.max_workers`."""
    try:
        return check_workers(int(text))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"must be an integer in 1..{max_workers()} ({WORKERS_PER_CPU} per CPU), got {text!r}"
        ) from None


#: Worker processes' help text: the default and the bound.
WORKERS_HELP = (
    f"worker processes, 1..{max_workers()} ({WORKERS_PER_CPU} per CPU on this machine; default 2)"
)

#: ``--ray-address``'s help text.
RAY_ADDRESS_HELP = (
    "with --executor ray: the cluster's head, host:port, or auto (default): the cluster "
    "running on this machine, else a fresh local Ray of --workers CPUs"
)


def add_executor_arguments(parser: argparse.ArgumentParser) -> None:
    """``--executor local|ray`` and ``--ray-address`` (:mod:`agents.executors`)."""
    parser.add_argument(
        "--executor",
        choices=("local", "ray"),
        default="local",
        help="where the episodes run: local worker processes (default) or a Ray cluster "
        "(pip install 'scara-pdm[ray]'); the numbers are the same on either",
    )
    parser.add_argument("--ray-address", default="auto", help=RAY_ADDRESS_HELP)


#: The task each estimator role's file must hold.
ROLE_TASKS = {"classifier": "classification", "regressor": "regression"}


def check_estimator_inputs(files: dict[str, str], env_kwargs: dict[str, Any]) -> None:
    """Refuse a bad ``--classifier``/``--regressor``/``--health`` before any work starts: each
    file is loaded completely (:func:`predictors.estimator.check_estimator_file`, of its
    role's task; a health estimator by its wrapper) and fitted to a ScaraCurrent-v0 of
    ``env_kwargs``; the error names the file."""
    from agents.environments import make_env
    from predictors.estimator import check_estimator_file  # torch stays off --help
    from predictors.health.wrapper import HealthObservation
    from predictors.wrappers import EstimatorObservation

    for role, path in files.items():
        if not Path(path).is_file():
            raise FileNotFoundError(f"{role} estimator file not found: {path}")
        if role == "health" and len(files) > 1:
            raise ValueError("--health is the agent's only estimator: leave out the others")
        if role != "health":
            check_estimator_file(path, task=ROLE_TASKS[role])
        env = make_env(env_kwargs)
        try:
            if role == "health":  # loads and verifies the file, and fits it to the env
                HealthObservation(env, path)
            else:
                EstimatorObservation(env, **{role: path})
        except ValueError as err:
            raise ValueError(f"{path}: {err}") from err
        finally:
            env.close()


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the agents' sub-commands to ``scara-pdm``."""
    train = subparsers.add_parser(
        "train",
        help="train a maintenance agent (PPO by default, DQN as an option) with SB3",
        description=(
            "Train an SB3 agent (MultiInputPolicy) on ScaraCurrent-v0. The default config, "
            "ppo_health, reads a health estimator's estimate (--health FILE); without the file "
            "it trains the ablation on summaries of the same currents. The engineered configs "
            "read hand-made current features and, with --classifier, a saved estimator's state "
            "probabilities. Writes agent.zip, "
            "best.zip (best on validation episodes), checkpoints/, validation.json and "
            "TensorBoard logs (tb/) into --out. Where --out holds an earlier run, it stays "
            "whole until the new run is complete."
        ),
    )
    train.add_argument(
        "--config",
        default=RECOMMENDED_CONFIG,
        help=f"a TOML file or the name of one in agents/configs ({RECOMMENDED_CONFIG}, the "
        "recommended one and the default; engineered_features, ppo, ppo_drag, dqn: agents on "
        "hand-made current features)",
    )
    train.add_argument(
        "--algorithm",
        choices=("ppo", "dqn"),
        default=None,
        help="override the config's algorithm (its [ppo] or [dqn] table applies)",
    )
    train.add_argument(
        "--classifier",
        default=None,
        help="estimator file (.safetensors) whose state probabilities the agent sees; "
        "without it the agent acts on the current features alone, with no wear read-out "
        "either (the ablation)",
    )
    train.add_argument("--regressor", default=None, help="a regression estimator (anomaly score)")
    train.add_argument(
        "--health",
        default=None,
        help="a health estimator file (scara-pdm tune --task health) as the agent's only "
        "estimator: the agent reads its wear, remaining useful life and obstruction "
        "probabilities and the operating status, no current features; a health config "
        "without it trains the ablation on the summaries of the currents the estimator reads",
    )
    train.add_argument("--timesteps", type=int, default=None, help="override total_timesteps")
    train.add_argument("--n-envs", type=int, default=None, help="override n_envs")
    train.add_argument(
        "--eval-episodes",
        type=integer_at_least(1),
        default=None,
        help="override eval_episodes: validation episodes at each validation",
    )
    train.add_argument(
        "--teacher-episodes",
        type=integer_at_least(1),
        default=None,
        help="override [pretrain] episodes: teacher-labelled episodes of the warm start",
    )
    train.add_argument(
        "--max-episode-steps",
        type=integer_at_least(1),
        default=None,
        help="override max_episode_steps: the episodes' length limit [decision periods]",
    )
    train.add_argument("--seed", type=int, default=None, help="override seed (0..999)")
    train.add_argument("--name", default=None, help="the agent's name (default from the inputs)")
    train.add_argument("--out", default="runs/train", help="output folder (default runs/train)")
    train.add_argument("--no-tensorboard", action="store_true")
    train.add_argument("--no-progress", action="store_true")
    train.set_defaults(func=_train)

    ev = subparsers.add_parser(
        "evaluate",
        help="every maintenance policy on the same held-out episodes -> evaluation.json",
        description=(
            "Search the baselines' parameters (fixed interval, RMS threshold, estimator "
            "threshold, oracle threshold) on tuning episodes, then run every policy and the "
            "given agents on the same held-out episodes; writes evaluation.json and "
            "evaluation.png into --out and prints the table."
        ),
    )
    ev.add_argument(
        "--classifier", default=None, help="estimator file for the estimator-threshold baseline"
    )
    ev.add_argument(
        "--health",
        default=None,
        help="health estimator file for the health-threshold baseline (the estimator's largest "
        "joint wear against a threshold searched on the tuning episodes)",
    )
    ev.add_argument(
        "--agent",
        action="append",
        type=_agent_item,
        default=[],
        metavar="NAME=PATH",
        help="a trained agent to include (repeatable), e.g. ppo_estimator=runs/a/best.zip; "
        "NAME must differ from the policies' (run_to_failure, always_slow, fixed_interval, "
        "rms_threshold, estimator_threshold, health_threshold, oracle) and from the other agents'; every policy "
        "plays on the environment the agents were trained on",
    )
    ev.add_argument("--episodes", type=int, default=50, help="held-out episodes (default 50)")
    ev.add_argument(
        "--tuning-episodes",
        type=int,
        default=12,
        help="episodes for the baselines' parameter search (default 12)",
    )
    ev.add_argument("--workers", type=worker_count, default=2, help=WORKERS_HELP)
    ev.add_argument(
        "--max-episode-steps",
        type=integer_at_least(1),
        default=600,
        help="the episodes' length limit [decision periods] (default 600)",
    )
    ev.add_argument(
        "--seed-block",
        type=int,
        default=None,
        metavar="N",
        help="first seed of the block of held-out episodes, a multiple of 1,000,000 that fits "
        "nothing (default: agents.seeds.HELD_OUT, 8,000,000); take a fresh block for each "
        "reported figure",
    )
    ev.add_argument(
        "--out-of-range",
        action="store_true",
        help="play every policy (and tune the baselines) on robots outside the training "
        "ranges: payload 3.5-4 kg, friction x 1.25-1.5, magnet flux x 0.93-0.97, rotor inertia "
        "x 1.1-1.2, wear rate x 2.5-4 (agents.environments.out_of_range)",
    )
    add_executor_arguments(ev)
    ev.add_argument("--out", default="runs/evaluate", help="output folder (default runs/evaluate)")
    ev.add_argument("--no-progress", action="store_true")
    ev.set_defaults(func=_evaluate)

    demo = subparsers.add_parser(
        "demo",
        help="the whole pipeline at a small scale: data, BO estimator, PPO, evaluation, recording",
        description=(
            "Record a data set from randomised robots (for the default config, run to failure "
            "and maintained at random wears), tune the config's estimator with a few "
            "Bayesian-optimisation trials (the health estimator by default), train PPO on its "
            "outputs, evaluate against the baselines and the oracle on held-out episodes, and "
            "record one episode for Rerun. The demo preset takes under 10 minutes on 2 CPU "
            "cores; small and full run longer."
        ),
    )
    demo.add_argument("--preset", default="demo", choices=("demo", "small", "full"))
    demo.add_argument("--out", default=None, help="output folder (default runs/<preset>)")
    demo.add_argument(
        "--config",
        default=RECOMMENDED_CONFIG,
        help=f"agent config (default {RECOMMENDED_CONFIG}, the recommended one; ppo: the agent "
        "on hand-made current features and the state classifier)",
    )
    demo.add_argument("--workers", type=worker_count, default=2, help=WORKERS_HELP)
    add_executor_arguments(demo)
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--no-record", action="store_true", help="skip the Rerun recording")
    demo.add_argument("--no-progress", action="store_true")
    demo.set_defaults(func=_demo)


def _train(args: argparse.Namespace) -> int:
    from agents.config import load_config  # the simulator stays off --help
    from agents.training import TrainingInterrupted, train_agent

    cfg = load_config(
        args.config,
        algorithm=args.algorithm,
        total_timesteps=args.timesteps,
        n_envs=args.n_envs,
        seed=args.seed,
        eval_episodes=args.eval_episodes,
        max_episode_steps=args.max_episode_steps,
    )
    if args.teacher_episodes is not None:
        if not cfg.pretrain.enabled:
            raise ValueError("--teacher-episodes needs a config with a [pretrain] warm start")
        cfg = replace(cfg, pretrain=replace(cfg.pretrain, episodes=args.teacher_episodes))
    files = {}
    if args.classifier:
        files["classifier"] = args.classifier
    if args.regressor:
        files["regressor"] = args.regressor
    if args.health:
        files["health"] = args.health
    if cfg.estimator == "health" and not args.health:
        if args.classifier or args.regressor:
            raise ValueError(
                f"--config {args.config}: its agent reads a health estimator (estimator = "
                '"health"), not --classifier/--regressor; give --health FILE (from scara-pdm '
                "tune --task health), or no estimator for the ablation"
            )
        print(
            f"--config {args.config} without --health: training the ablation, which reads the "
            "per-period summaries of the currents the health estimator would read "
            "(agents.current_inputs); give --health FILE for the agent on the estimator",
            file=sys.stderr,
        )
    check_estimator_inputs(files, cfg.env)
    try:
        outcome = train_agent(
            cfg,
            args.out,
            estimator_files=files,
            name=args.name,
            progress=not args.no_progress,
            tensorboard=not args.no_tensorboard,
        )
    except TrainingInterrupted as stop:
        if stop.partial == stop.out:
            print(
                f"interrupted: every file in {stop.out} is complete (checkpoints, best.zip); "
                "the final agent.zip was not written",
                file=sys.stderr,
            )
        else:
            print(
                f"interrupted: the earlier run in {stop.out} is kept as it was; this run's "
                f"complete files (checkpoints, best.zip) are in {stop.partial}",
                file=sys.stderr,
            )
        return 130
    print(f"trained {outcome.timesteps} steps in {outcome.wall_s:.0f} s")
    for h in outcome.validation:
        print(
            f"  validation at {h['timesteps']}: mean return {h['mean_return']:.1f}, "
            f"{h['failures']} failure(s)"
        )
    print(f"final agent: {outcome.final}")
    if outcome.best is not None:
        print(f"best agent:  {outcome.best}")
    if not args.no_tensorboard:
        print(f"TensorBoard: tensorboard --logdir {outcome.out_dir / 'tb'}")
    return 0


def _evaluate(args: argparse.Namespace) -> int:
    from agents.evaluate import (  # the simulator stays off --help
        EvaluationSettings,
        check_agent_names,
        evaluate_all,
    )
    from agents.evaluation_report import print_evaluation

    agents = dict(args.agent)
    if len(agents) != len(args.agent):
        raise ValueError("each --agent NAME must be different")
    check_agent_names(agents)  # before any file is read
    env = agents_environment(agents)
    if args.out_of_range:
        from agents.environments import out_of_range

        env = out_of_range(env)
    settings = EvaluationSettings(
        episodes=args.episodes,
        tuning_episodes=args.tuning_episodes,
        workers=args.workers,
        max_episode_steps=args.max_episode_steps,
        **({} if env is None else {"env": env}),
        **({} if args.seed_block is None else {"held_out_block": args.seed_block}),
    )
    from agents.executors import active, make_executor

    with (
        make_executor(args.executor, workers=args.workers, ray_address=args.ray_address) as pool,
        active(pool),
    ):
        result = evaluate_all(
            args.out,
            classifier=args.classifier,
            agents=agents,
            settings=settings,
            progress=not args.no_progress,
            health=args.health,
            primary=next(iter(agents), "ppo_estimator"),  # gap_closed of the first --agent
        )
    print_evaluation(result)
    print(pool.report.summary())
    if result.get("gap_closed") is not None:
        print(f"gap_closed: {result['gap_closed']:.3f}")
    print(f"wrote {Path(args.out) / 'evaluation.json'} and {Path(args.out) / 'evaluation.png'}")
    return 0


def agents_environment(agents: dict[str, str]) -> dict[str, Any] | None:
    """The ScaraCurrent-v0 arguments the given agent files were trained on, which the
    evaluation then plays every policy on (None without agents: the evaluation's default);
    agents of different environments cannot share one evaluation."""
    from agents.agent_io import read_agent_meta  # the simulator stays off --help

    kinds = {name: read_agent_meta(path).get("env_kwargs") or {} for name, path in agents.items()}
    distinct = {json.dumps(k, sort_keys=True) for k in kinds.values()}
    if len(distinct) > 1:
        listed = "; ".join(f"{name}: {kwargs}" for name, kwargs in kinds.items())
        raise ValueError(
            f"--agent: the agents were trained on different environments ({listed}); "
            "evaluate them separately"
        )
    return next(iter(kinds.values())) if kinds else None


def _demo(args: argparse.Namespace) -> int:
    from agents.config import load_config
    from agents.pipeline import run_pipeline  # the simulator stays off --help

    load_config(args.config)  # a bad --config is refused before the output folder is made
    out = args.out or f"runs/{args.preset}"
    run_pipeline(
        args.preset,
        out,
        config=args.config,
        workers=args.workers,
        executor=args.executor,
        ray_address=args.ray_address,
        seed=args.seed,
        record=not args.no_record,
        progress=not args.no_progress,
    )
    return 0
