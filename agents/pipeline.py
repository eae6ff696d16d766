"""The whole maintenance pipeline in stages: record a data set, tune an estimator, train the
agents, evaluate everything on held-out episodes, record one episode for Rerun.

:data:`PRESETS` sizes the stages: ``demo`` (what ``make demo`` runs: minutes on 2 CPU cores),
``small`` (the benchmark: under an hour on 2 cores, with the ablation) and ``full``. Each stage
writes into its own folder of ``out_dir`` and reports its time; every file is written
atomically, and a rerun resumes the estimator's Optuna study instead of repeating it.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents import RECOMMENDED_CONFIG
from agents import seeds as seed_blocks
from agents.agent_io import load_policy
from agents.config import load_config
from agents.environments import make_env
from agents.evaluate import EvaluationSettings, evaluate_all
from agents.evaluation import run_episode
from agents.evaluation_report import print_evaluation, report_console
from agents.executors import ExecutorReport, active, check_executor, make_executor
from agents.health_data import HealthRecording, record_health_dataset
from agents.maintenance_data import record_maintenance_dataset
from agents.maintenance_estimator import maintenance_search_space, tune_maintenance_estimator
from agents.policy_specs import DEFAULT_GRIDS
from agents.teacher_runs import TeacherRuns, teacher_runs
from agents.training import check_training, train_agent
from agents.workers import check_workers
from predictors.datasets.atomic import atomic_write
from predictors.filters import anti_pulse_average
from predictors.health.tuning import HealthSearchSpace, tune_health
from scara_gym.recording import RerunRecorder


@dataclass(frozen=True)
class PipelinePreset:
    """Sizes of one run (episodes and steps are decision periods of 1 s).

    ``dataset_*``: the estimator's recording; ``bo_*``: the Optuna study (``bo_space``
    overrides bounds of the maintenance search space, ``health_space`` those of the health
    estimator's where the config's ``estimator`` is ``"health"``); ``timesteps`` and ``ppo``: the agents'
    training (``ppo`` overrides the ``[ppo]`` table of the config); ``pretrain_episodes``: the
    teacher-labelled episodes of the warm start (when the config has one; its
    ``obstructed_fraction`` adds obstructed runs in proportion); ``ablation`` also
    trains the agent without the estimator with the same budget and warm start: for a
    classifier config on the engineered features without the wear read-out
    (:func:`agents.teacher_runs.currents_alone`), for a health config on the generic summaries of
    the health estimator's input streams (:func:`agents.teacher_runs.current_summaries`);
    ``eval_*``: held-out and tuning episodes;
    ``grids``: candidate parameters of the tuned baselines and ``search_rounds`` the steps the
    search may take past their ends (:class:`agents.evaluate.EvaluationSettings`);
    ``record_steps``: length of the recorded episode.
    """

    name: str
    dataset_episodes: int
    dataset_max_steps: int | None
    bo_trials: int
    bo_max_windows: int
    bo_space: dict[str, Any]
    timesteps: int
    ablation: bool
    eval_episodes: int
    tuning_episodes: int
    grids: dict[str, tuple[float, ...]] | None = None
    search_rounds: int = 3
    ppo: dict[str, Any] = field(default_factory=dict)
    pretrain_episodes: int = 30
    eval_freq: int = 0
    validation_episodes: int = 2
    checkpoint_freq: int = 0
    record_steps: int = 300
    health_space: dict[str, Any] = field(default_factory=dict)
    notes: str = ""

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        d = dataclasses.asdict(self)
        if self.grids is not None:
            d["grids"] = {k: list(v) for k, v in self.grids.items()}
        return d


PRESETS: dict[str, PipelinePreset] = {
    "demo": PipelinePreset(
        name="demo",
        dataset_episodes=24,
        dataset_max_steps=None,
        bo_trials=3,
        bo_max_windows=6_000,
        bo_space={"hidden_size": (16, 32), "epochs": (3, 6), "window": (20, 40)},
        timesteps=12_288,
        ablation=False,
        eval_episodes=8,
        tuning_episodes=3,
        grids={
            "fixed_interval": (60, 100, 150),
            "rms_threshold": (2.0, 4.0),
            "estimator_threshold": (0.35, 0.6),
            "oracle": (0.8, 0.9),
        },
        search_rounds=1,
        pretrain_episodes=6,
        eval_freq=6_144,
        validation_episodes=2,
        record_steps=200,
        health_space={"epochs": (100, 200)},
        notes="demo: 24 recorded episodes, 3 BO trials, a warm start from 6 episodes and 12k "
        "PPO steps, 8 held-out episodes (the CLI's evaluate uses >= 50); the numbers show the "
        "pipeline at work, not what it reaches",
    ),
    "small": PipelinePreset(
        name="small",
        dataset_episodes=30,
        dataset_max_steps=None,
        bo_trials=6,
        bo_max_windows=15_000,
        bo_space={},
        timesteps=40_960,
        ablation=True,
        eval_episodes=50,
        tuning_episodes=10,
        pretrain_episodes=60,
        eval_freq=20_480,
        validation_episodes=6,
        checkpoint_freq=20_480,
        record_steps=600,
        notes="small: the benchmark's budget (under an hour on 2 CPU cores)",
    ),
    "full": PipelinePreset(
        name="full",
        dataset_episodes=80,
        dataset_max_steps=None,
        bo_trials=20,
        bo_max_windows=40_000,
        bo_space={},
        timesteps=307_200,
        ablation=True,
        eval_episodes=100,
        tuning_episodes=20,
        pretrain_episodes=60,
        eval_freq=25_600,
        validation_episodes=6,
        checkpoint_freq=51_200,
        record_steps=600,
        notes="full: hours on 2 CPU cores",
    ),
}


def get_preset(preset: str | PipelinePreset) -> PipelinePreset:
    """A preset by name, or the given one."""
    if isinstance(preset, PipelinePreset):
        return preset
    if preset not in PRESETS:
        raise ValueError(f"preset must be one of {sorted(PRESETS)}, got {preset!r}")
    return PRESETS[preset]


class Stages:
    """Announces each stage with a rule and reports its wall time (rich console)."""

    def __init__(self, total: int, console: Any = None) -> None:
        self.console = console or report_console()
        self.total = total
        self.number = 0
        self.times: dict[str, float] = {}

    def run(self, title: str, fn: Callable[[], Any]) -> Any:
        """Run one stage ``fn`` under a header; its result is returned."""
        self.number += 1
        self.console.rule(f"[bold]stage {self.number}/{self.total}: {title}")
        start = time.perf_counter()
        result = fn()
        self.times[title] = time.perf_counter() - start
        self.console.print(f"[green]done[/green] in {self.times[title]:.0f} s")
        return result


def _record_episode(
    agent_path: Path,
    estimator: dict[str, Path],
    out: Path,
    steps: int,
    seed: int,
    console: Any,
    env_kwargs: dict[str, Any],
) -> Path | None:
    """One held-out episode of the agent as a Rerun recording, if the recorder is available;
    ``estimator`` maps the agent's estimator role (``"classifier"`` or ``"health"``) to its
    file, whose outputs go into the recording too."""
    env = make_env(env_kwargs, steps)
    try:
        policy = load_policy(agent_path, env, name="ppo_estimator")
        if "health" in estimator:  # torch only when the stage runs
            from predictors.health.wrapper import HealthObservation

            shown = HealthObservation(env, estimator["health"])
        else:
            from predictors.wrappers import EstimatorObservation

            shown = EstimatorObservation(env, estimator["classifier"])
        recorder = RerunRecorder(
            shown,
            out,
            recording_name=f"ppo_estimator seed {seed}",
            current_filter=anti_pulse_average,
        )
    except ImportError as err:
        env.close()
        console.print(f"[yellow]no Rerun recording: {err}")
        return None
    with recorder:
        stats = run_episode(recorder, policy, seed)
    console.print(
        f"recorded {stats.steps} steps (return {stats.episode_return:.1f}, "
        f"{stats.maintenances} maintenance(s), failure: {stats.failure_reason})"
    )
    return recorder.path


def run_pipeline(
    preset: str | PipelinePreset = "demo",
    out_dir: str | Path = "runs/demo",
    *,
    config: str = RECOMMENDED_CONFIG,
    workers: int = 2,
    executor: str = "local",
    ray_address: str = "auto",
    seed: int = 0,
    record: bool = True,
    progress: bool = True,
    console: Any = None,
    held_out_block: int = seed_blocks.HELD_OUT,
) -> dict[str, Any]:
    """Run every stage of ``preset`` into ``out_dir``; returns (and writes as
    ``pipeline.json``) the paths, the evaluation summary and the stage times.

    ``config`` (a name in ``agents/configs`` or a path) sets the agents' training and, through
    its ``[env]`` table, the environment of every stage: the estimator's data set, the agents,
    the baselines and the evaluation. ``held_out_block``: the block of episodes everything is
    judged on and the recorded episode is drawn from (:func:`agents.seeds.held_out_block`).
    ``executor`` (``"local"`` or ``"ray"``, at ``ray_address``; :mod:`agents.executors`)
    runs the data set's, the teacher's and the evaluation's episodes; the numbers are the same
    on either."""
    from predictors.training import set_threads  # torch only when the pipeline runs

    p = get_preset(preset)
    check_workers(workers)
    check_executor(executor, ray_address)  # Ray missing or not answering: before any stage
    seed_blocks.held_out_block(held_out_block)
    cfg = load_config(
        config,
        total_timesteps=p.timesteps,
        eval_freq=p.eval_freq,
        eval_episodes=p.validation_episodes,
        checkpoint_freq=p.checkpoint_freq,
        seed=seed,
    )
    if p.ppo and cfg.algorithm == "ppo":
        cfg = cfg.replace(hyperparams={**cfg.hyperparams, **p.ppo})
    if cfg.pretrain.enabled:
        cfg = cfg.replace(pretrain=dataclasses.replace(cfg.pretrain, episodes=p.pretrain_episodes))
    check_training(cfg)  # a config that fails in training fails here, before the first stage
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    n_stages = 5 + int(p.ablation) + int(record)
    stages = Stages(n_stages, console)
    console = stages.console
    console.print(f"[bold]scara-pdm pipeline[/bold], preset {p.name!r}: {p.notes}")
    console.print(f"output folder: {out.resolve()}")
    paths: dict[str, str] = {}
    env_kwargs = {"randomize": True, **cfg.env}

    health = cfg.estimator == "health"

    def dataset() -> tuple[Path, Any]:
        if health:  # one process: the health recording is not split over workers
            recording = HealthRecording(
                n_episodes=p.dataset_episodes, max_steps=p.dataset_max_steps
            )
            ds = record_health_dataset(recording, env_kwargs=env_kwargs, progress=progress)
            console.print(ds.summary())
            return ds.save(out / "dataset" / "health.npz"), ds
        with (
            make_executor(executor, workers=workers, ray_address=ray_address) as pool,
            active(pool),
        ):
            ds = record_maintenance_dataset(
                p.dataset_episodes,
                first_seed=seed_blocks.DATASET,
                max_steps=p.dataset_max_steps,
                progress=progress,
                env_kwargs=env_kwargs,
                jitter=cfg.estimator_jitter,
                obstructed_fraction=cfg.estimator_obstructed_fraction,
            )
        console.print(ds.summary())
        console.print(pool.report.summary())
        return ds.save(out / "dataset" / "maintenance.npz"), ds

    kind = "health" if health else "maintenance"
    data_path, ds = stages.run(f"record the {kind} data set (randomised robots)", dataset)
    paths["dataset"] = str(data_path)

    def estimator() -> Path:
        set_threads(workers)
        if health:
            tuned = tune_health(
                ds,
                out / "estimator",
                n_trials=p.bo_trials,
                space=dataclasses.replace(HealthSearchSpace(), **p.health_space),
                seed=seed,
                study_name=f"health-{p.name}",
                progress=progress,
            )
            console.print(
                f"best of {len(tuned.trials)} trials: validation loss {tuned.best_value:.4f}, "
                f"params {tuned.best_params}"
            )
            return tuned.path
        result = tune_maintenance_estimator(
            ds,
            out / "estimator",
            n_trials=p.bo_trials,
            seed=seed,
            max_windows=p.bo_max_windows,
            space=maintenance_search_space(**p.bo_space),
            study_name=f"maintenance-{p.name}",
            progress=progress,
        )
        info = result.estimator.spec.info
        console.print(
            f"best of {result.n_trials} trials ({result.n_complete} complete, {result.n_pruned} "
            f"pruned): trial {result.best_trial}, validation loss {result.best_value:.4f}, "
            f"params {result.best_params}, {info.get('epochs_trained')} epochs"
        )
        return result.estimator_path

    estimator_path = stages.run(
        f"tune the {'health estimator' if health else 'estimator'} ({p.bo_trials} BO trials)",
        estimator,
    )
    role = "health" if health else "classifier"
    paths[role] = str(estimator_path)

    agents: dict[str, str] = {}

    warm_starts: dict[str, str] = {}
    # An engineered config's runs are collected once, with the estimator, for both agents; a
    # health config's ablation reads other inputs (the current summaries) and has its own.
    teachers: dict[bool, TeacherRuns] = {}  # by whether they are a health ablation's own

    def train(name: str, files: dict[str, Path] | None) -> Path:
        own = health and not files
        if cfg.pretrain.enabled and own not in teachers:
            with (
                make_executor(executor, workers=workers, ray_address=ray_address) as pool,
                active(pool),
            ):
                teachers[own] = teacher_runs(cfg, files, progress)
        outcome = train_agent(
            cfg,
            out / "agents" / name,
            estimator_files=files,
            name=name,
            progress=progress,
            teacher=teachers.get(own),
        )
        if outcome.pretrained is not None:
            # the same file when validation kept the warm start, so it is evaluated once
            warm_starts[name] = str(
                outcome.agent if outcome.kept_warm_start else outcome.pretrained
            )
            report = json.loads((outcome.out_dir / "pretrain.json").read_text())
            console.print(
                f"warm start: {report['samples']} teacher-labelled periods, agreement "
                + ", ".join(f"{k} {v:.2f}" for k, v in report["agreement"].items())
            )
        console.print(
            f"{outcome.timesteps} steps in {outcome.wall_s:.0f} s; validation: "
            + ", ".join(f"{h['timesteps']}: {h['mean_return']:.1f}" for h in outcome.validation)
        )
        return outcome.agent

    agents[f"{cfg.algorithm}_estimator"] = str(
        stages.run(
            f"train {cfg.algorithm.upper()} + estimator ({p.timesteps} steps)",
            lambda: train(f"{cfg.algorithm}_estimator", {role: estimator_path}),
        )
    )
    if p.ablation:
        inputs = "current summaries" if health else "currents alone"
        agents[f"{cfg.algorithm}_currents"] = str(
            stages.run(
                f"train {cfg.algorithm.upper()} on the {inputs} (ablation, no estimator)",
                lambda: train(f"{cfg.algorithm}_currents", None),
            )
        )
    paths.update({f"agent_{k}": v for k, v in agents.items()})
    evaluated = dict(agents)
    if f"{cfg.algorithm}_estimator" in warm_starts:  # what RL adds to the warm start
        evaluated["warm_start_estimator"] = warm_starts[f"{cfg.algorithm}_estimator"]

    settings = EvaluationSettings(
        episodes=p.eval_episodes,
        tuning_episodes=p.tuning_episodes,
        workers=workers,
        max_episode_steps=cfg.max_episode_steps,  # the episodes the agents were trained on
        grids=dict(p.grids or DEFAULT_GRIDS),
        search_rounds=p.search_rounds,
        env=env_kwargs,
        held_out_block=held_out_block,
    )

    def evaluation() -> tuple[dict[str, Any], ExecutorReport]:
        with (
            make_executor(executor, workers=workers, ray_address=ray_address) as pool,
            active(pool),
        ):
            return evaluate_all(
                out / "evaluation",
                classifier=None if health else estimator_path,
                health=estimator_path if health else None,
                agents=evaluated,
                settings=settings,
                primary=f"{cfg.algorithm}_estimator",
                progress=progress,
            ), pool.report

    result, report = stages.run(f"evaluate on {p.eval_episodes} held-out episodes", evaluation)
    print_evaluation(result, console)
    console.print(report.summary())
    paths["evaluation"] = str(out / "evaluation" / "evaluation.json")
    paths["plot"] = str(out / "evaluation" / "evaluation.png")

    if record:
        rrd = stages.run(
            "record one held-out episode for Rerun",
            lambda: _record_episode(
                Path(agents[f"{cfg.algorithm}_estimator"]),
                {role: Path(estimator_path)},
                out / "recording" / "episode.rrd",
                p.record_steps,
                held_out_block,
                console,
                env_kwargs,
            ),
        )
        if rrd is not None:
            paths["recording"] = str(rrd)

    summary = {
        "preset": p.to_dict(),
        "paths": paths,
        "gap_closed": result.get("gap_closed"),
        "best_baseline": result.get("best_baseline"),
        "mean_returns": {k: v["mean_return"] for k, v in result["policies"].items()},
        "stage_wall_s": stages.times,
        "executor": report.to_dict(),
    }
    with atomic_write(out / "pipeline.json") as handle:
        handle.write(json.dumps(summary, indent=2, allow_nan=False, default=str).encode())
    console.rule("[bold]where everything went")
    for key, value in paths.items():
        console.print(f"  {key:<22} {value}")
    console.print(f"  {'summary':<22} {out / 'pipeline.json'}")
    console.print(f"  {'TensorBoard':<22} tensorboard --logdir {out / 'agents'}")
    if "recording" in paths:
        console.print(f"  open the recording with: rerun {paths['recording']}")
    total = sum(stages.times.values())
    console.print(f"total {total / 60:.1f} min")
    return summary


__all__ = ["PRESETS", "PipelinePreset", "Stages", "get_preset", "run_pipeline"]
