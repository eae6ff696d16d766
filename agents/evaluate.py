"""Every maintenance policy on the same held-out episodes: baselines, the estimator alone, the
RL agents and the oracle, with their parameters searched on separate tuning episodes.

Policies (each a :class:`PolicySpec`, rebuilt inside worker processes):

* ``run_to_failure`` (always nominal speed), ``always_slow``;
* ``fixed_interval``: maintain every N periods, N searched on the tuning seeds;
* ``rms_threshold``: :class:`agents.baselines.CurrentRMSThreshold`, threshold searched;
* ``estimator_threshold``: :class:`EstimatorThreshold`, the estimator without RL, threshold
  searched;
* ``health_threshold``: :class:`agents.health_threshold.HealthThreshold`, a health estimator
  without RL (with ``health=``), threshold searched;
* ``oracle``: :class:`agents.baselines.Oracle` (true wear from ``info``), threshold searched;
* trained agents (``ppo_estimator``, ``ppo_currents``...): agent files.

The seeds come from disjoint blocks (:mod:`agents.seeds`): tuning from ``TUNING``, the report
from ``HELD_OUT`` (or the block ``EvaluationSettings.held_out_block`` names), which nothing
else uses. Where a parameter's best candidate lies at an end
of its grid, the search goes on past that end (:func:`step_beyond`). ``evaluation.json`` holds
per policy the mean return with a 95 % confidence interval (Student t), failures, false
alarms, maintenances, throughput (cycles) and downtime [s], per-episode records and the chosen
parameters; a rich table and a PNG plot go with it.
"""

from __future__ import annotations

import io
import json
import math
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from scipy.special import expit, logit

from agents import seeds as seed_blocks
from agents.agent_io import check_agent_file, load_policy
from agents.baselines import ConstantAction, CurrentRMSThreshold, FixedInterval, Oracle
from agents.evaluation import EpisodeStats, evaluate
from agents.executors import Executor, LocalExecutor
from agents.executors import current as current_executor
from agents.features import FeatureConfig, ObservationPipeline, observation_wrappers
from agents.workers import check_workers
from predictors.datasets.atomic import atomic_write
from scara_gym.envs.maintenance import ACTION_MAINTAIN, ACTION_NOMINAL
from scara_gym.envs.scara_current import check_env_kwargs

#: Policies whose parameter is searched, and their default candidate grids.
DEFAULT_GRIDS: dict[str, tuple[float, ...]] = {
    "fixed_interval": (40, 60, 80, 100, 130, 160, 200),
    "rms_threshold": (1.5, 2.0, 3.0, 4.0, 6.0),
    "estimator_threshold": (0.2, 0.35, 0.5, 0.65, 0.8),
    "health_threshold": (0.5, 0.6, 0.7, 0.8, 0.9),
    "oracle": (0.6, 0.7, 0.8, 0.9, 0.95),
}
#: The coordinates in which the search steps past an end of a grid (:func:`step_beyond`): a
#: log for the interval [periods], a log of the excess over 1 for the RMS ratio, a logit for
#: the thresholds on a probability and on a wear, so that no step leaves a parameter's range.
SEARCH_SCALES: dict[str, tuple[Callable[[float], float], Callable[[float], float]]] = {
    "fixed_interval": (math.log, math.exp),
    "rms_threshold": (lambda v: math.log(v - 1.0), lambda t: 1.0 + math.exp(t)),
    "estimator_threshold": (logit, expit),
    "health_threshold": (logit, expit),
    "oracle": (logit, expit),
}
#: The open range of each searched parameter (the search's scale maps it onto the reals):
#: a positive interval [periods], an RMS ratio above 1, thresholds on a probability and a wear.
GRID_RANGES: dict[str, tuple[float, float]] = {
    "fixed_interval": (0.0, math.inf),
    "rms_threshold": (1.0, math.inf),
    "estimator_threshold": (0.0, 1.0),
    "health_threshold": (0.0, 1.0),
    "oracle": (0.0, 1.0),
}
#: Significant digits of a searched threshold past its grid (a table shows 0.9757, not more).
SEARCH_DIGITS = 4
#: Policies that are not RL agents and read no ground truth: "the best baseline" is among them.
BASELINES = (
    "run_to_failure",
    "always_slow",
    "fixed_interval",
    "rms_threshold",
    "estimator_threshold",
    "health_threshold",
)
#: Every policy an evaluation plays besides the agents: an agent may not take one's name.
POLICY_NAMES = (*BASELINES, "oracle")
EVALUATION_FORMAT = "scara-pdm-evaluation"


# --------------------------------------------------------------------------------------
# The estimator without RL
# --------------------------------------------------------------------------------------
class EstimatorThreshold:
    """Maintain when the estimator's smoothed probability of ``label`` (``"critical"``) reaches
    ``threshold``; the estimator runs as the agents see it (streaming, smoothed over
    ``features.ema_steps`` periods and restarted by every maintenance)."""

    def __init__(
        self,
        threshold: float,
        classifier: Any,
        env: gym.Env,
        features: FeatureConfig | None = None,
        label: str = "critical",
        name: str = "estimator_threshold",
    ) -> None:
        if not 0.0 < threshold <= 1.0:
            raise ValueError(f"threshold must lie in (0, 1] (a probability), got {threshold}")
        self.threshold = float(threshold)
        self.name = name
        self.pipeline = ObservationPipeline(
            observation_wrappers(env, {"classifier": classifier}, features)
        )
        labels = tuple(self.pipeline.wrappers[0].label_names)
        if label not in labels:
            raise ValueError(f"label must be one of the estimator's labels {labels}, got {label!r}")
        self.index = labels.index(label)

    def reset(self) -> None:
        self.pipeline.reset()

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> int:
        feats = self.pipeline(obs)
        if float(obs["maintenance"][0]) > 0.0:
            return ACTION_NOMINAL
        if float(feats["state_probs_ema"][self.index]) >= self.threshold:
            return ACTION_MAINTAIN
        return ACTION_NOMINAL


# --------------------------------------------------------------------------------------
# Policy specifications (picklable, rebuilt in each worker)
# --------------------------------------------------------------------------------------
KINDS = (
    "run_to_failure",
    "always_slow",
    "fixed_interval",
    "rms_threshold",
    "estimator_threshold",
    "health_threshold",
    "oracle",
    "agent",
)


@dataclass(frozen=True)
class PolicySpec:
    """What to build: ``kind`` (one of :data:`KINDS`), its ``value`` (interval [periods] or
    threshold), and a file (``path``: the classifier or the agent)."""

    name: str
    kind: str
    value: float | None = None
    path: str | None = None

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {self.kind!r}")
        if self.kind in ("estimator_threshold", "health_threshold", "agent") and not self.path:
            raise ValueError(f"policy {self.name!r} of kind {self.kind!r} needs a file (path)")
        if self.kind in DEFAULT_GRIDS and self.value is None:
            raise ValueError(f"policy {self.name!r} of kind {self.kind!r} needs a value")

    def with_value(self, value: float) -> PolicySpec:
        """The same policy with another parameter value."""
        return PolicySpec(self.name, self.kind, value, self.path)


_CACHE: dict[Any, Any] = {}


def _cached_env(env_kwargs: dict[str, Any], max_steps: int) -> gym.Env:
    key = ("env", json.dumps(env_kwargs, sort_keys=True), max_steps)
    if key not in _CACHE:
        import scara_gym  # noqa: F401  (registers ScaraCurrent-v0)

        _CACHE[key] = gym.make("ScaraCurrent-v0", max_episode_steps=max_steps, **env_kwargs)
    return _CACHE[key]


def build_policy(spec: PolicySpec, env: gym.Env) -> Any:
    """The policy of ``spec`` acting in ``env``."""
    if spec.kind == "run_to_failure":
        return ConstantAction(0, name=spec.name)
    if spec.kind == "always_slow":
        return ConstantAction(1, name=spec.name)
    if spec.kind == "fixed_interval":
        return FixedInterval(int(spec.value), name=spec.name)
    if spec.kind == "rms_threshold":
        return CurrentRMSThreshold(float(spec.value), name=spec.name)
    if spec.kind == "oracle":
        return Oracle.for_env(float(spec.value), env, name=spec.name)
    if spec.kind == "estimator_threshold":
        key = ("estimator", spec.path)
        if key not in _CACHE:
            from predictors.estimator import load_estimator  # torch only for an estimator

            _CACHE[key] = load_estimator(spec.path, task="classification")
        return EstimatorThreshold(float(spec.value), _CACHE[key], env, name=spec.name)
    if spec.kind == "health_threshold":
        from agents.health_threshold import HealthThreshold
        from predictors.health.estimator import load_health_estimator  # torch only here

        key = ("health", spec.path)
        if key not in _CACHE:
            _CACHE[key] = load_health_estimator(spec.path)
        return HealthThreshold(float(spec.value), _CACHE[key], env, name=spec.name)
    return load_policy(spec.path, env, name=spec.name)


def _worker_init() -> None:
    """A worker process: one torch thread (the workers are the parallelism)."""
    import torch

    torch.set_num_threads(1)


def _run_task(
    spec: PolicySpec, env_kwargs: dict[str, Any], max_steps: int, seeds: list[int]
) -> list[dict[str, Any]]:
    env = _cached_env(env_kwargs, max_steps)
    policy = build_policy(spec, env)
    return [s.as_dict() for s in evaluate(env, policy, seeds)]


def _chunks(seeds: Sequence[int], size: int) -> list[list[int]]:
    return [list(seeds[i : i + size]) for i in range(0, len(seeds), size)]


def run_specs(
    specs: Sequence[PolicySpec],
    seeds: Sequence[int],
    env_kwargs: dict[str, Any],
    max_steps: int,
    *,
    workers: int = 2,
    chunk: int = 5,
    progress: bool = True,
    desc: str = "episodes",
    executor: Executor | None = None,
) -> list[list[EpisodeStats]]:
    """Every spec on every seed, per spec its episodes in seed order; the calls of ``chunk``
    seeds run on ``executor``, else on the one :func:`agents.executors.active` set, else in
    ``workers`` local processes. Where they ran does not change a number: each episode is
    its seed's, and a call rerun after its worker died is taken once.

    Specs that build the same policy (kind, value and file alike, under other names) play
    once: the policies are deterministic, so their episodes would be the same."""
    from tqdm.auto import tqdm

    check_workers(workers)
    seeds = [int(s) for s in seeds]
    first: dict[tuple[Any, ...], int] = {}
    played = [first.setdefault((s.kind, s.value, s.path), i) for i, s in enumerate(specs)]
    unique = sorted(set(played))
    tasks = [(i, part) for i in unique for part in _chunks(seeds, chunk)]
    results: list[dict[int, dict]] = [{} for _ in specs]
    own = executor is None and current_executor() is None
    runner = executor or current_executor() or LocalExecutor(workers)
    calls = [(specs[i], env_kwargs, max_steps, part) for i, part in tasks]
    bar = tqdm(total=len(unique) * len(seeds), unit="ep", desc=desc, disable=not progress)
    try:
        with bar:
            # looked up now, so that a replaced _run_task is the one that plays
            for k, rows in runner.run(
                _run_task, calls, weights=[len(part) for _, part in tasks], init=_worker_init
            ):
                i, part = tasks[k]
                for row in rows:
                    results[i][row["seed"]] = row
                bar.update(len(part))
    finally:
        if own:
            runner.close()
    return [[EpisodeStats(**results[played[i]][s]) for s in seeds] for i in range(len(specs))]


# --------------------------------------------------------------------------------------
# Statistics
# --------------------------------------------------------------------------------------
def mean_ci95(values: np.ndarray) -> tuple[float, float, float]:
    """Mean, standard deviation and the half-width of a 95 % Student-t interval (inf for one
    value)."""
    from scipy import stats as st

    n = values.size
    mean = float(values.mean())
    sd = float(values.std(ddof=1)) if n > 1 else 0.0
    half = float(st.t.ppf(0.975, n - 1) * sd / math.sqrt(n)) if n > 1 else math.inf
    return mean, sd, half


def summarise(stats: Sequence[EpisodeStats]) -> dict[str, Any]:
    """Mean return with a 95 % Student-t confidence interval, and the episode averages;
    ``wear_at_maintenance`` is the mean over every maintenance of every episode (None without
    one), ``slow_share`` the mean share of an episode's working periods at the slow speed."""
    returns = np.array([s.episode_return for s in stats], dtype=np.float64)
    n = returns.size
    if n == 0:
        raise ValueError("summarise needs at least one episode")
    mean, sd, half = mean_ci95(returns)
    wears = [w for s in stats for w in s.maintenance_wear]
    return {
        "episodes": n,
        "mean_return": mean,
        "ci95": [mean - half, mean + half] if math.isfinite(half) else None,
        "ci95_half_width": half if math.isfinite(half) else None,
        "std_return": sd,
        "failures": int(sum(s.failed for s in stats)),
        "failure_rate": float(np.mean([s.failed for s in stats])),
        "false_alarms": float(np.mean([s.false_alarms for s in stats])),
        "maintenances": float(np.mean([s.maintenances for s in stats])),
        "throughput_cycles": float(np.mean([s.throughput_cycles for s in stats])),
        "downtime_s": float(np.mean([s.downtime_s for s in stats])),
        "wear_at_maintenance": float(np.mean(wears)) if wears else None,
        "slow_share": float(np.mean([s.slow_share for s in stats])),
        "steps": float(np.mean([s.steps for s in stats])),
    }


def gap_closed(results: dict[str, dict[str, Any]], agent: str = "ppo_estimator") -> dict[str, Any]:
    """(agent - best baseline) / (oracle - best baseline), on mean returns; the best baseline is
    the best of :data:`BASELINES` present."""
    present = [b for b in BASELINES if b in results]
    if agent not in results or "oracle" not in results or not present:
        return {"gap_closed": None, "best_baseline": None}
    best = max(present, key=lambda b: results[b]["mean_return"])
    base = results[best]["mean_return"]
    span = results["oracle"]["mean_return"] - base
    value = (results[agent]["mean_return"] - base) / span if span > 0 else None
    return {"gap_closed": value, "best_baseline": best, "agent": agent}


def paired_difference(result: dict[str, Any], first: str, second: str) -> dict[str, Any] | None:
    """Mean return of ``first`` minus ``second`` over the seeds both played (every policy plays
    the same held-out seeds, so the robot-to-robot spread cancels), with its 95 % interval and
    differences with their ``seeds`` in seed order; None if either policy or its episodes are
    missing from ``result`` (an evaluation)."""
    policies = result.get("policies", {})
    rows = [policies.get(name, {}).get("episodes_detail") for name in (first, second)]
    if not all(rows):
        return None
    a, b = ({r["seed"]: r["episode_return"] for r in row} for row in rows)
    seeds = sorted(set(a) & set(b))
    if not seeds:
        return None
    differences = [a[s] - b[s] for s in seeds]
    mean, _, half = mean_ci95(np.array(differences, dtype=np.float64))
    ci = [mean - half, mean + half] if math.isfinite(half) else None
    return {
        "difference": mean,
        "ci95": ci,
        "episodes": len(seeds),
        "differences": differences,
        "seeds": seeds,
    }


# --------------------------------------------------------------------------------------
# The whole evaluation
# --------------------------------------------------------------------------------------
def step_beyond(kind: str, values: Sequence[float], end: float) -> float | None:
    """The next candidate of a ``kind``'s search past ``end``, the lowest or highest of the
    ``values`` searched so far: as far again as from its neighbour, in the coordinates of
    :data:`SEARCH_SCALES`. ``None`` where there is no step (fewer than two values, ``end``
    inside them or on its range's bound, an interval that rounds to ``end``)."""
    forward, inverse = SEARCH_SCALES[kind]
    grid = sorted(set(float(v) for v in values))
    if len(grid) < 2 or float(end) not in (grid[0], grid[-1]):
        return None
    neighbour = grid[1] if float(end) == grid[0] else grid[-2]
    try:  # the step, and where it lands once rounded, must lie inside the parameter's range
        step = 2.0 * float(forward(float(end))) - float(forward(neighbour))
        value = float(inverse(step))
        if kind == "fixed_interval":
            value = float(round(value))
        else:
            value = float(f"{value:.{SEARCH_DIGITS}g}")
        inside = math.isfinite(step) and math.isfinite(float(forward(value)))
    except (ValueError, OverflowError):
        return None
    if not inside or value == float(end):
        return None
    return int(value) if kind == "fixed_interval" else value


def _best_value(rows: list[dict[str, float]]) -> float:
    """The searched value with the highest mean return (the first of equals)."""
    return max(rows, key=lambda r: r["mean_return"])["value"]


def search_parameters(
    specs: Sequence[PolicySpec],
    seeds: Sequence[int],
    env_kwargs: dict[str, Any],
    max_steps: int,
    *,
    grids: dict[str, Sequence[float]] | None = None,
    search_rounds: int = 3,
    workers: int = 2,
    progress: bool = True,
) -> tuple[dict[str, list[dict[str, float]]], dict[str, float]]:
    """Each spec's parameter searched on ``seeds``: every candidate of its kind's grid
    (``grids``, default :data:`DEFAULT_GRIDS`), then up to ``search_rounds`` steps past an end
    where the best so far lies (:func:`step_beyond`). Returns per spec name the rows searched
    (``value``, ``mean_return``; sorted by value) and the chosen (best) value."""
    grids = {**DEFAULT_GRIDS, **(grids or {})}
    search: dict[str, list[dict[str, float]]] = {}
    candidates = [spec.with_value(v) for spec in specs for v in grids[spec.kind]]
    for round_ in range(search_rounds + 1):
        if not candidates:
            break
        stats_per_spec = run_specs(
            candidates,
            seeds,
            env_kwargs,
            max_steps,
            workers=workers,
            progress=progress,
            desc="tuning baselines" if round_ == 0 else f"tuning past a grid's end ({round_})",
        )
        for spec, stats in zip(candidates, stats_per_spec, strict=True):
            search.setdefault(spec.name, []).append(
                {"value": spec.value, "mean_return": summarise(stats)["mean_return"]}
            )
        beyond = {
            spec: step_beyond(
                spec.kind, [r["value"] for r in search[spec.name]], _best_value(search[spec.name])
            )
            for spec in specs
        }
        candidates = [spec.with_value(v) for spec, v in beyond.items() if v is not None]
    for rows in search.values():
        rows.sort(key=lambda r: r["value"])
    return search, {name: _best_value(rows) for name, rows in search.items()}


@dataclass(frozen=True)
class EvaluationSettings:
    """Sizes of one evaluation: episodes (held-out and tuning), workers, the environment, the
    baselines' candidate ``grids`` and ``search_rounds``: how many times at most the search
    steps past an end of a grid where the best candidate so far lies (:func:`step_beyond`;
    0: the grids alone); ``held_out_block`` the first seed of the block the policies are
    judged on (:func:`agents.seeds.held_out_block`)."""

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
    import scara_gym  # noqa: F401  (registers ScaraCurrent-v0)
    from predictors.estimator import check_estimator_file, load_estimator  # torch only for files

    if classifier is not None:
        if not Path(classifier).is_file():
            raise FileNotFoundError(f"classifier file not found: {classifier}")
        check_estimator_file(classifier, task="classification")
        env = gym.make("ScaraCurrent-v0", **env_kwargs)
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
        env = gym.make("ScaraCurrent-v0", **env_kwargs)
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


# --------------------------------------------------------------------------------------
# Reporting
# --------------------------------------------------------------------------------------
def _parameter_text(name: str, entry: dict[str, Any]) -> str:
    v = entry.get("parameter")
    if v is None:
        return ""
    if entry.get("kind") == "fixed_interval":
        return f"every {int(v)} steps"
    return f"threshold {v:g}"


def _wear_text(entry: dict[str, Any]) -> str:
    """The mean largest wear at a maintenance (absent from evaluations written before it)."""
    wear = entry.get("wear_at_maintenance")
    return "-" if wear is None else f"{wear:.2f}"


def _slow_text(entry: dict[str, Any]) -> str:
    """The share of working periods at the slow speed (absent from evaluations written
    before it)."""
    share = entry.get("slow_share")
    return "-" if share is None else f"{share:.2f}"


def evaluation_table(result: dict[str, Any]) -> Any:
    """A rich Table of the evaluation (one row per policy)."""
    from rich.table import Table

    n = next(iter(result["policies"].values()))["episodes"]
    table = Table(title=f"Maintenance policies on {n} held-out episodes (randomised robots)")
    for col, justify in (
        ("policy", "left"),
        ("parameter", "left"),
        ("mean return", "right"),
        ("95 % CI", "right"),
        ("failures", "right"),
        ("false alarms", "right"),
        ("maint.", "right"),
        ("cycles", "right"),
        ("downtime \\[s]", "right"),  # escaped: "[s]" alone is rich's markup for strike-through
        ("wear at maint.", "right"),
        ("slow share", "right"),
    ):
        table.add_column(col, justify=justify)
    for name, e in result["policies"].items():
        ci = e.get("ci95")
        table.add_row(
            name,
            _parameter_text(name, e),
            f"{e['mean_return']:.1f}",
            f"[{ci[0]:.1f}, {ci[1]:.1f}]" if ci else "-",
            f"{e['failures']}/{e['episodes']}",
            f"{e['false_alarms']:.2f}",
            f"{e['maintenances']:.2f}",
            f"{e['throughput_cycles']:.1f}",
            f"{e['downtime_s']:.0f}",
            _wear_text(e),
            _slow_text(e),
        )
    return table


def markdown_table(result: dict[str, Any]) -> str:
    """The evaluation as a Markdown table (for the README)."""
    lines = [
        "| policy | parameter | mean return | 95 % CI | failures | false alarms | "
        "maintenances | cycles | downtime [s] | wear at maintenance | slow share |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for name, e in result["policies"].items():
        ci = e.get("ci95")
        ci_text = f"[{ci[0]:.1f}, {ci[1]:.1f}]" if ci else "-"
        lines.append(
            f"| {name} | {_parameter_text(name, e)} | {e['mean_return']:.1f} | {ci_text} | "
            f"{e['failures']}/{e['episodes']} | {e['false_alarms']:.2f} | "
            f"{e['maintenances']:.2f} | {e['throughput_cycles']:.1f} | {e['downtime_s']:.0f} | "
            f"{_wear_text(e)} | {_slow_text(e)} |"
        )
    return "\n".join(lines)


def plot_evaluation(result: dict[str, Any], path: str | os.PathLike) -> Path:
    """Mean return with 95 % CI per policy, as a PNG written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(result["policies"])
    means = [result["policies"][n]["mean_return"] for n in names]
    halves = [result["policies"][n].get("ci95_half_width") or 0.0 for n in names]
    colors = [
        "#888888" if n in BASELINES else "#d62728" if n == "oracle" else "#1f77b4" for n in names
    ]
    fig, ax = plt.subplots(figsize=(8, 0.45 * len(names) + 1.5))
    ax.barh(names, means, xerr=halves, color=colors, capsize=3)
    ax.invert_yaxis()
    ax.axvline(0, color="black", linewidth=0.8)
    ax.set_xlabel("mean episode return (95 % CI)")
    gap = result.get("gap_closed")
    title = "held-out episodes"
    if gap is not None:
        title += f" — gap closed {gap:.2f} (vs {result.get('best_baseline')})"
    ax.set_title(title)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=120)
    plt.close(fig)
    path = Path(path)
    with atomic_write(path) as handle:
        handle.write(buf.getvalue())
    return path


#: Columns of the console where stdout is not a terminal: room for the whole evaluation table.
LOG_WIDTH = 176


def report_console() -> Any:
    """A rich console for the reports; where stdout is a log file or a pipe, rich's fallback of
    80 columns would wrap the evaluation table's every cell, so it is :data:`LOG_WIDTH` wide."""
    from rich.console import Console

    console = Console()
    return console if console.is_terminal else Console(width=LOG_WIDTH)


def print_evaluation(result: dict[str, Any], console: Any = None) -> None:
    """The table, then the gap line (on ``console``, by default :func:`report_console`)."""
    console = console or report_console()
    console.print(evaluation_table(result))
    if result.get("gap_closed") is not None:
        console.print(f"best non-oracle baseline: {result['best_baseline']}")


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


def names_of(specs: Iterable[PolicySpec]) -> list[str]:
    """The policies' names, in order."""
    return [s.name for s in specs]


__all__ = [
    "BASELINES",
    "POLICY_NAMES",
    "check_agent_names",
    "DEFAULT_GRIDS",
    "SEARCH_SCALES",
    "KINDS",
    "EstimatorThreshold",
    "EvaluationSettings",
    "PolicySpec",
    "build_policy",
    "check_input_files",
    "evaluate_all",
    "evaluation_table",
    "gap_closed",
    "load_evaluation",
    "markdown_table",
    "mean_ci95",
    "paired_difference",
    "plot_evaluation",
    "print_evaluation",
    "report_console",
    "run_specs",
    "search_parameters",
    "step_beyond",
    "summarise",
]
