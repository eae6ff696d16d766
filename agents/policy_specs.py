"""The maintenance policies an evaluation plays, each a picklable :class:`PolicySpec` rebuilt
inside worker processes (:func:`build_policy`), and :func:`run_specs`, which plays them on seeds:

* ``run_to_failure`` (always nominal speed), ``always_slow``;
* ``fixed_interval``: maintain every N periods, N searched on the tuning seeds;
* ``rms_threshold``: :class:`agents.baselines.CurrentRMSThreshold`, threshold searched;
* ``estimator_threshold``: :class:`EstimatorThreshold`, the estimator without RL, threshold
  searched;
* ``health_threshold``: :class:`agents.health_threshold.HealthThreshold`, a health estimator
  without RL (with ``health=``), threshold searched;
* ``oracle``: :class:`agents.baselines.Oracle` (true wear from ``info``), threshold searched;
* trained agents (``ppo_estimator``, ``ppo_currents``...): agent files.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from agents.agent_io import load_policy
from agents.baselines import ConstantAction, CurrentRMSThreshold, FixedInterval, Oracle
from agents.environments import make_env
from agents.evaluation import EpisodeStats, evaluate
from agents.executors import Executor, LocalExecutor
from agents.executors import current as current_executor
from agents.feature_config import FeatureConfig
from agents.observation_stack import ObservationPipeline, observation_wrappers
from agents.workers import check_workers
from scara_gym.envs.maintenance import ACTION_MAINTAIN, ACTION_NOMINAL

#: Policies whose parameter is searched, and their default candidate grids.
DEFAULT_GRIDS: dict[str, tuple[float, ...]] = {
    "fixed_interval": (40, 60, 80, 100, 130, 160, 200),
    "rms_threshold": (1.5, 2.0, 3.0, 4.0, 6.0),
    "estimator_threshold": (0.2, 0.35, 0.5, 0.65, 0.8),
    "health_threshold": (0.5, 0.6, 0.7, 0.8, 0.9),
    "oracle": (0.6, 0.7, 0.8, 0.9, 0.95),
}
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
KINDS = (*POLICY_NAMES, "agent")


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
    # a parameter dataclass (out-of-range robots' ranges) is keyed by its repr: all its fields
    key = ("env", json.dumps(env_kwargs, sort_keys=True, default=repr), max_steps)
    if key not in _CACHE:
        _CACHE[key] = make_env(env_kwargs, max_steps)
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


def names_of(specs: Iterable[PolicySpec]) -> list[str]:
    """The policies' names, in order."""
    return [s.name for s in specs]


__all__ = [
    "BASELINES",
    "DEFAULT_GRIDS",
    "KINDS",
    "POLICY_NAMES",
    "EstimatorThreshold",
    "PolicySpec",
    "build_policy",
    "names_of",
    "run_specs",
]
