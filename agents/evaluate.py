"""Every maintenance policy on the same held-out episodes: baselines, the estimator alone, the
RL agents and the oracle, with their parameters searched on separate tuning episodes.

Policies (each a :class:`agents.policy_specs.PolicySpec`, rebuilt inside worker processes):

* ``run_to_failure`` (always nominal speed), ``always_slow``;
* ``fixed_interval``: maintain every N periods, N searched on the tuning seeds;
* ``rms_threshold``: :class:`agents.baselines.CurrentRMSThreshold`, threshold searched;
* ``estimator_threshold``: :class:`agents.policy_specs.EstimatorThreshold`, the estimator without
  RL, threshold searched;
* ``health_threshold``: :class:`agents.health_threshold.HealthThreshold`, a health estimator
  without RL (with ``health=``), threshold searched;
* ``oracle``: :class:`agents.baselines.Oracle` (true wear from ``info``), threshold searched;
* trained agents (``ppo_estimator``, ``ppo_currents``...): agent files.

The seeds come from disjoint blocks (:mod:`agents.seeds`): tuning from ``TUNING``, the report
from ``HELD_OUT`` (or the block ``EvaluationSettings.held_out_block`` names), which nothing
else uses. Where a parameter's best candidate lies at an end
of its grid, the search goes on past that end (:func:`agents.baseline_search.step_beyond`).
``evaluation.json`` holds per policy the mean return with a 95 % confidence interval (Student t),
failures, false alarms, maintenances, throughput (cycles) and downtime [s], per-episode records and
the chosen parameters; a rich table and a PNG plot go with it.

The policies are built in :mod:`agents.policy_specs`, their parameters searched in
:mod:`agents.baseline_search`, the statistics computed in :mod:`agents.evaluation_stats` and
the tables and plot made in :mod:`agents.evaluation_report`.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from agents import seeds as seed_blocks
from agents.agent_io import check_agent_file
from agents.baseline_search import GRID_RANGES, search_parameters
from agents.environments import make_env
from agents.evaluation_report import plot_evaluation
from agents.evaluation_stats import gap_closed, summarise
from agents.policy_specs import (
    DEFAULT_GRIDS,
    POLICY_NAMES,
    EstimatorThreshold,
    PolicySpec,
    run_specs,
)
from agents.workers import check_workers
from predictors.datasets.atomic import atomic_write
from scara_gym.envs.scara_current import check_env_kwargs

EVALUATION_FORMAT = "scara-pdm-evaluation"


@dataclass(frozen=True)
class EvaluationSettings:
    """Sizes of one evaluation: episodes (held-out and tuning), workers, the environment, the
    baselines' candidate ``grids`` and ``search_rounds``: how many times at most the search
    steps past an end of a grid where the best candidate so far lies
    (:func:`agents.baseline_search.step_beyond`; 0: the grids alone); ``held_out_block`` the first
    seed of the block the policies are judged on (:func:`agents.seeds.held_out_block`)."""

    episodes: int = 50
    tuning_episodes: int = 12
    workers: int = 2
    max_episode_steps: int = 600
    env: dict[str, Any] = field(default_factory=lambda: {"randomize": True})
    grids: dict[str, tuple[float, ...]] = field(default_factory=lambda: dict(DEFAULT_GRIDS))
    search_rounds: int = 3
    held_out_block: int = seed_blocks.HELD_OUT

    def __post_init__(self) -> None:
        seed_blocks.held_out_block(self.held_out_block)
        for name, lo in (
            ("episodes", 2),
            ("tuning_episodes", 1),
            ("max_episode_steps", 1),
            ("search_rounds", 0),
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
        check_workers(self.workers)
        check_env_kwargs(self.env, "env")
        if not isinstance(self.grids, dict):
            raise ValueError(
                f"grids must be a dict of policy kind to candidates, got {self.grids!r}"
            )
        for kind, grid in self.grids.items():
            if kind not in DEFAULT_GRIDS:
                raise ValueError(f"grids keys must be among {sorted(DEFAULT_GRIDS)}, got {kind!r}")
            if isinstance(grid, str) or not isinstance(grid, Sequence) or not grid:
                raise ValueError(f"the {kind} grid must be a sequence of candidates, got {grid!r}")
            lo, hi = GRID_RANGES[kind]
            for value in grid:
                if (
                    isinstance(value, bool)
                    or not isinstance(value, int | float)
                    or not lo < value < hi
                ):
                    raise ValueError(
                        f"the {kind} grid's candidates must be numbers in ({lo:g}, {hi:g}), "
                        f"got {value!r}"
                    )


def check_input_files(
    classifier: str | os.PathLike | None,
    agents: dict[str, str | os.PathLike],
    env_kwargs: dict[str, Any],
    health: str | os.PathLike | None = None,
) -> None:
    """Refuse a bad classifier, health estimator or agent file before the first episode: each
    is loaded completely (:func:`predictors.estimator.check_estimator_file`, the health
    estimator's wrapper, :func:`agents.agent_io.check_agent_file`) and fitted to the
    evaluation's environment."""
    from predictors.estimator import check_estimator_file, load_estimator  # torch only for files

    if classifier is not None:
        if not Path(classifier).is_file():
            raise FileNotFoundError(f"classifier file not found: {classifier}")
        check_estimator_file(classifier, task="classification")
        env = make_env(env_kwargs)
        try:
            EstimatorThreshold(0.5, load_estimator(classifier), env)
        except ValueError as err:
            raise ValueError(f"{classifier}: {err}") from err
        finally:
            env.close()
    if health is not None:
        from predictors.health.wrapper import HealthObservation

        if not Path(health).is_file():
            raise FileNotFoundError(f"health estimator file not found: {health}")
        env = make_env(env_kwargs)
        try:
            HealthObservation(env, health)
        except ValueError as err:
            raise ValueError(f"{health}: {err}") from err
        finally:
            env.close()
    for name, path in agents.items():
        if not Path(path).is_file():
            raise FileNotFoundError(f"agent file of {name!r} not found: {path}")
        check_agent_file(path, env_kwargs)


def check_agent_names(agents: dict[str, Any]) -> None:
    """Refuse agent names that are those of the policies an evaluation plays itself (one
    result would overwrite the other)."""
    taken = sorted(set(agents) & set(POLICY_NAMES))
    if taken:
        raise ValueError(
            f"agent names {taken} are those of policies the evaluation plays; name each agent "
            f"other than {list(POLICY_NAMES)}"
        )


def evaluate_all(
    out_dir: str | os.PathLike,
    *,
    classifier: str | os.PathLike | None = None,
    agents: dict[str, str | os.PathLike] | None = None,
    settings: EvaluationSettings | None = None,
    primary: str = "ppo_estimator",
    progress: bool = True,
    health: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """Tune the baselines on the tuning seeds, run every policy on the held-out seeds, and write
    ``evaluation.json`` and ``evaluation.png`` into ``out_dir``; returns the JSON's content.

    ``agents`` maps a policy name (``"ppo_estimator"``, ``"ppo_currents"``) to an agent file;
    ``primary`` names the agent whose ``gap_closed`` is reported; ``health`` (a health
    estimator file) adds the ``health_threshold`` baseline.
    """
    s = settings or EvaluationSettings()
    out = Path(out_dir)
    agents = {k: str(v) for k, v in (agents or {}).items()}
    check_agent_names(agents)
    check_input_files(classifier, agents, s.env, health)
    start = time.perf_counter()
    tuning = seed_blocks.seeds(seed_blocks.TUNING, s.tuning_episodes)
    held_out = seed_blocks.seeds(s.held_out_block, s.episodes)

    tuned_specs = [
        PolicySpec("fixed_interval", "fixed_interval", 1),
        PolicySpec("rms_threshold", "rms_threshold", 2.0),
    ]
    if classifier is not None:
        tuned_specs.append(
            PolicySpec("estimator_threshold", "estimator_threshold", 0.5, str(classifier))
        )
    if health is not None:
        tuned_specs.append(PolicySpec("health_threshold", "health_threshold", 0.7, str(health)))
    tuned_specs.append(PolicySpec("oracle", "oracle", 0.9))
    search, chosen = search_parameters(
        tuned_specs,
        tuning,
        s.env,
        s.max_episode_steps,
        grids=s.grids,
        search_rounds=s.search_rounds,
        workers=s.workers,
        progress=progress,
    )

    specs = [
        PolicySpec("run_to_failure", "run_to_failure"),
        PolicySpec("always_slow", "always_slow"),
    ]
    specs += [spec.with_value(chosen[spec.name]) for spec in tuned_specs]
    specs += [PolicySpec(name, "agent", path=path) for name, path in agents.items()]
    held_stats = run_specs(
        specs,
        held_out,
        s.env,
        s.max_episode_steps,
        workers=s.workers,
        progress=progress,
        desc="held-out episodes",
    )
    policies = {}
    for spec, stats in zip(specs, held_stats, strict=True):
        entry = summarise(stats)
        entry["kind"] = spec.kind
        entry["parameter"] = spec.value
        entry["file"] = spec.path
        entry["episodes_detail"] = [x.as_dict() for x in stats]
        policies[spec.name] = entry
    result = {
        "format": EVALUATION_FORMAT,
        "format_version": 1,
        "settings": {**asdict(s), "grids": {k: list(v) for k, v in s.grids.items()}},
        "seeds": {
            "held_out": held_out,
            "tuning": tuning,
            "blocks": {
                "dataset": seed_blocks.DATASET,
                "training": seed_blocks.TRAINING,
                "validation": seed_blocks.VALIDATION,
                "tuning": seed_blocks.TUNING,
                "held_out": s.held_out_block,
            },
        },
        "tuning": {"search": search, "chosen": chosen},
        "policies": policies,
        **gap_closed(policies, primary),
        "wall_s": time.perf_counter() - start,
    }
    out.mkdir(parents=True, exist_ok=True)
    with atomic_write(out / "evaluation.json") as handle:
        handle.write(json.dumps(result, indent=2, allow_nan=False).encode())
    plot_evaluation(result, out / "evaluation.png")
    return result


def load_evaluation(path: str | os.PathLike) -> dict[str, Any]:
    """Read an ``evaluation.json``; a foreign or damaged file raises ValueError."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"evaluation file not found: {path}")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{path} is not valid JSON: {err}") from err
    if not isinstance(data, dict) or data.get("format") != EVALUATION_FORMAT:
        raise ValueError(f"{path} is not a {EVALUATION_FORMAT} file")
    return data


__all__ = [
    "EVALUATION_FORMAT",
    "EvaluationSettings",
    "check_agent_names",
    "check_input_files",
    "evaluate_all",
    "load_evaluation",
]
