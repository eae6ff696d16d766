"""Training of the maintenance agents with Stable-Baselines3 (PPO by default, DQN as an option).

The policy is SB3's ``MultiInputPolicy`` on the Dict of :class:`agents.features.PolicyFeatures`
(with or without an estimator inside: the agent and its ablation), or, for a health config,
of :class:`agents.health_inputs.HealthPolicyInputs` on the health estimator (its ablation on
:class:`agents.current_inputs.CurrentSummaryInputs`, :func:`current_summaries`). Environments run in
parallel (``SubprocVecEnv`` when there is more than one CPU and more than one environment),
episodes come from their own seed block (:mod:`agents.seeds`), the reward is scaled by
``reward_scale`` for the learner only (returns are reported unscaled). Callbacks validate the
agent on validation seeds (in as many processes as the training environments; the best is
kept as ``best.zip``) and write checkpoints; every file is written atomically.
Hyper-parameters live in TOML files (``agents/configs/``).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents import pretrain
from agents import seeds as seed_blocks
from agents.agent_io import (
    ALGORITHMS,
    AgentPolicy,
    _algorithm_class,
    load_role_estimator,
    save_agent,
)
from agents.evaluate import PolicySpec, run_specs
from agents.evaluation import evaluate
from agents.executors import LocalExecutor
from agents.features import (
    ESTIMATOR_FEATURES,
    FeatureConfig,
    observation_wrappers,
    tainted_references,
    wear_index,
    wear_readout,
)
from agents.hyperparams import check_hyperparams
from agents.pretrain import PretrainConfig
from agents.wear_readout import fit_wear_readout
from predictors.datasets.atomic import atomic_write
from predictors.datasets.container import package_version
from scara_gym.envs.scara_current import check_env_kwargs
from scara_gym.faults.obstruction import check_obstructed_fraction

CONFIG_DIR = Path(__file__).resolve().parent / "configs"
VEC_ENVS = ("auto", "subproc", "dummy")
#: The estimators the pipeline can build for an agent (:attr:`AgentConfig.estimator`).
ESTIMATOR_KINDS = ("classifier", "health")
ENV_ID = "ScaraCurrent-v0"
#: What a training run writes into its folder besides ``tb/``: a folder holding any of them
#: holds an earlier run, which a new run leaves whole until the new one is complete.
RUN_FILES = (
    "config.json",
    "pretrain.json",
    "pretrained.zip",
    "validation.json",
    "best.zip",
    "checkpoints",
    "agent.zip",  # last: a run is published file by file, and agent.zip marks it complete
)


def _toml_load(path: Path) -> dict[str, Any]:
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        try:
            import tomli as tomllib  # type: ignore[no-redef]
        except ModuleNotFoundError as err:
            raise RuntimeError(
                "reading TOML configs on Python 3.10 needs the 'tomli' package"
            ) from err
    try:
        with open(path, "rb") as handle:
            return tomllib.load(handle)
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{path} is not valid TOML: {err}") from err
    except UnicodeDecodeError as err:
        raise ValueError(
            f"{path} is not a UTF-8 TOML file ({err.reason} at byte {err.start})"
        ) from err


def _positive_int(name: str, value: object, minimum: int = 1) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return value


@dataclass(frozen=True)
class AgentConfig:
    """One training run. Counts are environment steps (one step = one decision period).

    ``hyperparams`` are the algorithm's own keyword arguments (the ``[ppo]`` or ``[dqn]``
    table); ``env`` the arguments of ``ScaraCurrent-v0``; ``reward_scale`` multiplies the
    reward the learner sees; ``eval_freq``/``checkpoint_freq`` of 0 switch those off.
    ``pretrain`` (PPO only) is the behaviour-cloning warm start of :mod:`agents.pretrain`.
    ``selection_margin``: a validated agent replaces ``best.zip`` only when its mean return
    beats best.zip's, paired by validation seed, by more than this many standard errors of the
    mean difference (0: any higher mean). A few validation episodes pick the best of several
    checkpoints by chance as well as by merit; with a margin the incumbent (the warm start
    first) stays unless the evidence is clear (2.0: about one-sided 95 % over 6 episodes).
    ``initial_action_probs`` (PPO only; nominal, slow, maintain) sets the untrained policy's
    action probabilities through the bias of its action layer (whose weights start near 0): a
    prior that rarely stops the robot, so that training meets worn robots and failures from
    the start instead of first unlearning a maintenance every third period.
    ``estimator_jitter``: the pipeline's maintenance estimator (:mod:`agents.pipeline`) reads
    the sample-to-sample jitter within the filter's blocks of the channels that carry the
    torque besides the averaged currents (:func:`agents.maintenance_data.jitter_channels`);
    the agents read what it outputs. ``estimator_obstructed_fraction`` (in [0, 1]): its
    recording adds that share of episodes again, each meeting an obstruction for certain
    (:func:`agents.maintenance_data.record_maintenance_dataset`). ``estimator``: the estimator
    the pipeline builds for the agent (:data:`ESTIMATOR_KINDS`): ``"classifier"`` (the
    maintenance data set's state classifier, with the agent's engineered features) or
    ``"health"`` (the health estimator of :mod:`predictors.health`, the agent's only input
    besides its operating status).
    """

    algorithm: str = "ppo"
    total_timesteps: int = 150_000
    n_envs: int = 2
    vec_env: str = "auto"
    seed: int = 0
    max_episode_steps: int = 600
    reward_scale: float = 0.02
    net_arch: tuple[int, ...] = (64, 64)
    eval_freq: int = 25_000
    eval_episodes: int = 4
    selection_margin: float = 0.0
    checkpoint_freq: int = 50_000
    env: dict[str, Any] = field(default_factory=lambda: {"randomize": True})
    features: FeatureConfig = field(default_factory=FeatureConfig)
    hyperparams: dict[str, Any] = field(default_factory=dict)
    pretrain: PretrainConfig = field(default_factory=PretrainConfig)
    initial_action_probs: tuple[float, ...] | None = None
    estimator_jitter: bool = False
    estimator_obstructed_fraction: float = 0.0
    estimator: str = "classifier"

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm must be one of {ALGORITHMS}, got {self.algorithm!r}")
        if self.estimator not in ESTIMATOR_KINDS:
            raise ValueError(f"estimator must be one of {ESTIMATOR_KINDS}, got {self.estimator!r}")
        _positive_int("total_timesteps", self.total_timesteps)
        _positive_int("n_envs", self.n_envs)
        if self.n_envs > 64:
            raise ValueError(f"n_envs must be in 1..64, got {self.n_envs}")
        if self.vec_env not in VEC_ENVS:
            raise ValueError(f"vec_env must be one of {VEC_ENVS}, got {self.vec_env!r}")
        seed_blocks.training_seed(self.seed)  # validates 0..999
        _positive_int("max_episode_steps", self.max_episode_steps)
        if not (isinstance(self.reward_scale, (int, float)) and 0 < self.reward_scale <= 1e3):
            raise ValueError(
                f"reward_scale must be a number in (0, 1000], got {self.reward_scale!r}"
            )
        arch = tuple(self.net_arch)
        if not arch or any(isinstance(h, bool) or not isinstance(h, int) or h < 1 for h in arch):
            raise ValueError(f"net_arch must be a non-empty list of layer sizes >= 1, got {arch}")
        object.__setattr__(self, "net_arch", arch)
        for name in ("eval_freq", "checkpoint_freq"):
            _positive_int(name, getattr(self, name), 0)
        _positive_int("eval_episodes", self.eval_episodes)
        margin = self.selection_margin
        if (
            isinstance(margin, bool)
            or not isinstance(margin, (int, float))
            or not 0 <= margin <= 10
        ):
            raise ValueError(f"selection_margin must be a number in [0, 10], got {margin!r}")
        if not isinstance(self.estimator_jitter, bool):
            raise ValueError(
                f"estimator_jitter must be true or false, got {self.estimator_jitter!r}"
            )
        check_obstructed_fraction(
            "estimator_obstructed_fraction", self.estimator_obstructed_fraction
        )
        check_env_kwargs(self.env, "[env]")
        if not isinstance(self.features, FeatureConfig):
            raise ValueError("features must be a FeatureConfig")
        if not isinstance(self.pretrain, PretrainConfig):
            raise ValueError("pretrain must be a PretrainConfig")
        if self.pretrain.enabled and self.algorithm != "ppo":
            raise ValueError("the [pretrain] warm start applies to PPO only")
        if self.initial_action_probs is not None:
            p = tuple(float(v) for v in self.initial_action_probs)
            if len(p) != 3 or min(p) <= 0 or abs(sum(p) - 1.0) > 1e-6:
                raise ValueError(
                    "initial_action_probs must be 3 probabilities > 0 that sum to 1 (nominal, "
                    f"slow, maintain), got {self.initial_action_probs!r}"
                )
            if self.algorithm != "ppo":
                raise ValueError("initial_action_probs applies to PPO only")
            object.__setattr__(self, "initial_action_probs", p)
        if not isinstance(self.hyperparams, dict):
            raise ValueError(
                f"hyperparams must be a table of {self.algorithm} settings, got {self.hyperparams!r}"
            )
        check_hyperparams(self.algorithm, self.hyperparams)

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        d = dataclasses.asdict(self)
        d["net_arch"] = list(self.net_arch)
        d["features"] = self.features.to_dict()
        d["pretrain"] = self.pretrain.to_dict()
        if self.initial_action_probs is not None:
            d["initial_action_probs"] = list(self.initial_action_probs)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> AgentConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise ValueError."""
        data = dict(data)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown agent config keys {unknown}; known: {sorted(known)}")
        if "features" in data:
            data["features"] = FeatureConfig.from_dict(dict(data["features"]))
        if "pretrain" in data:
            data["pretrain"] = PretrainConfig.from_dict(dict(data["pretrain"]))
        for key in ("net_arch", "initial_action_probs"):
            if data.get(key) is not None:
                data[key] = tuple(data[key])
        return cls(**data)

    def replace(self, **changes: Any) -> AgentConfig:
        """A copy with ``changes``."""
        return dataclasses.replace(self, **changes)


def config_path(name_or_path: str | os.PathLike) -> Path:
    """A config file: a path, or the name of one in ``agents/configs`` (``"ppo"``, ``"dqn"``)."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise FileNotFoundError(f"config file not found: {p}")
        return p
    candidate = CONFIG_DIR / f"{name_or_path}.toml"
    if not candidate.is_file():
        names = sorted(f.stem for f in CONFIG_DIR.glob("*.toml"))
        raise FileNotFoundError(f"no config {name_or_path!r}: give a .toml path or one of {names}")
    return candidate


def load_config(source: str | os.PathLike = "ppo", **overrides: Any) -> AgentConfig:
    """Read a TOML config (see ``agents/configs/ppo.toml``); ``overrides`` replace fields.

    The table named by ``algorithm`` (``[ppo]`` or ``[dqn]``) gives ``hyperparams``; the other
    algorithm's table is ignored, so one file can hold both (``[pretrain]`` applies to PPO).
    """
    if not isinstance(source, (str, os.PathLike)):
        raise ValueError(f"config must be a config name (ppo, dqn) or a .toml path, got {source!r}")
    path = config_path(source)
    raw = _toml_load(path)
    overrides = {k: v for k, v in overrides.items() if v is not None}  # None: not given
    algorithm = overrides.get("algorithm", raw.get("algorithm", "ppo"))
    if algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm must be one of {ALGORITHMS}, got {algorithm!r}")
    data = {k: v for k, v in raw.items() if k not in ALGORITHMS}
    table = raw.get(algorithm, {})
    if not isinstance(table, dict):
        raise ValueError(f"{path}: [{algorithm}] must be a table of settings, got {table!r}")
    data["hyperparams"] = dict(table)
    if algorithm != "ppo":
        data.pop("pretrain", None)  # the warm start is PPO's, like the [ppo] table
    data.update(overrides)
    try:
        return AgentConfig.from_dict(data)
    except TypeError as err:
        raise ValueError(f"{path}: {err}") from err


# --------------------------------------------------------------------------------------
# Environments
# --------------------------------------------------------------------------------------
def make_env(config: AgentConfig) -> gym.Env:
    """A plain ``ScaraCurrent-v0`` with the config's arguments and time limit."""
    import scara_gym  # noqa: F401  (registers ScaraCurrent-v0)

    return gym.make(ENV_ID, max_episode_steps=config.max_episode_steps, **config.env)


def _scale_reward(reward: float, scale: float) -> float:
    return reward * scale


def _make_train_env(config: AgentConfig, estimator_files: dict[str, str], threads: int) -> gym.Env:
    """One training environment: the observation stack, a Monitor (unscaled returns), then the
    learner's reward scaling. Runs in a worker process for ``SubprocVecEnv``."""
    from stable_baselines3.common.monitor import Monitor

    if threads:
        import torch

        torch.set_num_threads(threads)
    env = make_env(config)
    env = observation_wrappers(env, estimator_files or None, config.features)[-1]
    env = Monitor(env)
    return gym.wrappers.TransformReward(env, partial(_scale_reward, scale=config.reward_scale))


def resolve_vec_env(config: AgentConfig) -> str:
    """``"subproc"`` or ``"dummy"``: subprocesses pay only with several envs and CPUs."""
    if config.vec_env != "auto":
        return config.vec_env
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:
        cpus = os.cpu_count() or 1
    return "subproc" if config.n_envs > 1 and cpus > 1 else "dummy"


def make_vec_env(config: AgentConfig, estimator_files: dict[str, str] | None = None) -> Any:
    """The vectorised training environments (not yet seeded)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    kind = resolve_vec_env(config)
    files = {k: str(v) for k, v in (estimator_files or {}).items()}
    fns = [
        partial(_make_train_env, config, files, 1 if kind == "subproc" else 0)
        for _ in range(config.n_envs)
    ]
    if kind == "subproc":
        return SubprocVecEnv(fns)
    return DummyVecEnv(fns)


# --------------------------------------------------------------------------------------
# Callbacks
# --------------------------------------------------------------------------------------
def _write_json(path: Path, payload: Any) -> None:
    with atomic_write(path) as handle:
        handle.write(json.dumps(payload, indent=2, allow_nan=False).encode())


def _callbacks(
    config: AgentConfig,
    out: Path,
    save: Callable[[Any, Path], Path],
    policy_for: Callable[[Any, gym.Env], AgentPolicy],
    history: list[dict[str, Any]],
    label: str,
) -> list[Any]:
    from stable_baselines3.common.callbacks import BaseCallback

    class Checkpoints(BaseCallback):
        """Every ``checkpoint_freq`` steps: ``checkpoints/agent_<steps>.zip`` (atomic)."""

        def __init__(self) -> None:
            super().__init__()
            self.next_at = config.checkpoint_freq

        def _on_step(self) -> bool:
            if config.checkpoint_freq and self.num_timesteps >= self.next_at:
                self.next_at += config.checkpoint_freq
                save(self.model, out / "checkpoints" / f"agent_{self.num_timesteps}.zip")
            return True

    class Validation(BaseCallback):
        """Every ``eval_freq`` steps: the agent on the validation seeds; the best is kept."""

        def __init__(self) -> None:
            super().__init__()
            self.next_at = config.eval_freq
            self.best: np.ndarray | None = None  # best.zip's validation returns, by seed
            self.workers = validation_workers(config)
            self.env = make_env(config) if self.workers == 1 else None
            self.seeds = seed_blocks.seeds(seed_blocks.VALIDATION, config.eval_episodes)

        def _on_training_start(self) -> None:
            if config.eval_freq and config.pretrain.enabled:
                self.validate()  # the warm start competes for best.zip: RL must beat it

        def _on_step(self) -> bool:
            if config.eval_freq and self.num_timesteps >= self.next_at:
                self.next_at += config.eval_freq
                self.validate()
            return True

        def play(self) -> tuple[list[Any], Path | None]:
            """The agent's validation episodes, and the file they played (None in-process)."""
            if self.env is not None:
                return evaluate(self.env, policy_for(self.model, self.env), self.seeds), None
            candidate = save(self.model, out / "validation_candidate.zip")
            spec = PolicySpec(label, "agent", path=str(candidate))
            chunk = math.ceil(len(self.seeds) / self.workers)
            stats = run_specs(  # on this machine: the candidate's file is here
                [spec],
                self.seeds,
                config.env,
                config.max_episode_steps,
                workers=self.workers,
                chunk=chunk,
                progress=False,
                executor=LocalExecutor(self.workers),
            )[0]
            return stats, candidate

        def validate(self) -> float:
            stats, candidate = self.play()
            returns = np.array([s.episode_return for s in stats])
            mean = float(np.mean(returns))
            self.logger.record("validation/mean_return", mean)
            self.logger.record("validation/failures", sum(s.failed for s in stats))
            kept = self.best is None or beats(returns, self.best, config.selection_margin)
            if kept:
                self.best = returns
                if candidate is None:
                    save(self.model, out / "best.zip")
                else:
                    os.replace(candidate, out / "best.zip")
            elif candidate is not None:
                candidate.unlink()
            history.append(
                {
                    "timesteps": int(self.num_timesteps),
                    "mean_return": mean,
                    "failures": int(sum(s.failed for s in stats)),
                    "returns": [float(r) for r in returns],
                    "best": bool(kept),
                }
            )
            _write_json(out / "validation.json", {"seeds": self.seeds, "history": history})
            return mean

        def _on_training_end(self) -> None:
            if config.eval_freq and (not history or history[-1]["timesteps"] != self.num_timesteps):
                self.validate()  # the final agent competes for best.zip too
            if self.env is not None:
                self.env.close()

    return [Checkpoints(), Validation()]


def validation_workers(config: AgentConfig) -> int:
    """Processes that play the validation episodes: as many as the training's environments
    (at most one per episode) when those run in subprocesses, else one (in-process)."""
    if resolve_vec_env(config) != "subproc":
        return 1
    return min(config.n_envs, config.eval_episodes)


def beats(returns: np.ndarray, incumbent: np.ndarray, margin: float) -> bool:
    """Whether ``returns`` beat ``incumbent`` (both by the same seeds) by more than ``margin``
    standard errors of their mean paired difference; with ``margin`` 0, any higher mean."""
    diff = np.asarray(returns, dtype=np.float64) - np.asarray(incumbent, dtype=np.float64)
    mean = float(np.mean(diff))
    if mean <= 0.0:
        return False
    se = float(np.std(diff, ddof=1) / math.sqrt(diff.size)) if diff.size > 1 else 0.0
    return mean > margin * se


# --------------------------------------------------------------------------------------
# Training
# --------------------------------------------------------------------------------------
@dataclass
class TrainOutcome:
    """Where a training run put its files, and how long it took [s]."""

    out_dir: Path
    final: Path
    best: Path | None
    validation: list[dict[str, Any]]
    wall_s: float
    timesteps: int
    pretrained: Path | None = None

    @property
    def agent(self) -> Path:
        """The file to use: the best validated agent when there is one, else the final one."""
        return self.best if self.best is not None and self.best.is_file() else self.final

    @property
    def kept_warm_start(self) -> bool:
        """Whether :attr:`agent` is the warm start: no RL checkpoint beat it in validation."""
        kept = [entry for entry in self.validation if entry.get("best")]
        return self.pretrained is not None and bool(kept) and kept[-1]["timesteps"] == 0


@dataclass(frozen=True)
class TeacherRuns:
    """The warm start's teacher-labelled episodes (:func:`teacher_runs`).

    ``source`` is the config they were collected with, ``config`` the same with the features
    fitted on them, ``estimator_files`` the estimators in their observation. The teacher acts
    on ``info``, never on the observation, so the runs with a classifier hold the engineered
    features without it: one collection serves an engineered config's agent and its ablation
    alike (:meth:`for_agent`). A health config's ablation reads other inputs than its agent
    (:func:`current_summaries`), so it has runs of its own.
    """

    source: AgentConfig
    config: AgentConfig
    estimator_files: dict[str, str]
    data: dict[str, Any]

    def for_agent(
        self, config: AgentConfig, estimator_files: dict[str, str]
    ) -> tuple[AgentConfig, dict[str, Any]]:
        """The fitted config and the data for an agent of ``config`` with ``estimator_files``
        (none: :func:`currents_alone`, whose runs leave out the estimator's features,
        :data:`agents.features.ESTIMATOR_FEATURES`, the read-out's ``fitted_wear`` and its
        relabelling of unseen joints; for a health config :func:`current_summaries`, which
        only runs collected without the estimator hold); a ``ValueError`` where the runs
        cannot serve it."""
        config = _own_inputs(config, estimator_files)
        summaries = config.features.inputs == "current_summaries"
        if summaries and self.estimator_files:
            raise ValueError(
                "an agent on the current summaries (a health config's without its estimator) "
                f"cannot learn from teacher runs in the observation of {self.estimator_files}: "
                "collect its own (teacher_runs(config) without estimator files)"
            )
        if config.to_dict() != self.source.to_dict():
            raise ValueError(
                "teacher runs were collected with another config than the agent's: collect "
                "them with the agent's config (teacher_runs(config, ...))"
            )
        if estimator_files and estimator_files != self.estimator_files:
            raise ValueError(
                f"teacher runs were collected with estimator_files {self.estimator_files}, "
                f"the agent reads {estimator_files}: collect them with the agent's estimators"
            )
        if estimator_files:
            return self.config, self.data
        learned = (*ESTIMATOR_FEATURES, "fitted_wear")
        obs = {k: v for k, v in self.data["obs"].items() if k not in learned}
        data = {**self.data, "obs": obs, "actions": self.data["teacher_actions"]}
        return (self.config if summaries else currents_alone(self.config)), data


def current_summaries(config: AgentConfig) -> AgentConfig:
    """``config`` for a health config's agent without its estimator (the ablation): it reads the
    generic per-period summaries of the streams the health estimator reads, with the same
    operating status (:class:`agents.current_inputs.CurrentSummaryInputs`), and no engineered
    feature, so that beside the agent on the estimator it shows what the learned estimator
    adds."""
    return config.replace(features=dataclasses.replace(config.features, inputs="current_summaries"))


def _own_inputs(config: AgentConfig, files: dict[str, Any] | None) -> AgentConfig:
    """``config`` as its agent reads with estimator ``files``: a health config's without them
    reads the current summaries (:func:`current_summaries`); any other is left as it is."""
    if files or config.estimator != "health":
        return config
    return current_summaries(config)


def currents_alone(config: AgentConfig) -> AgentConfig:
    """``config`` for an engineered config's agent on the current features alone (the
    ablation; a health config's reads :func:`current_summaries` instead): without the wear
    read-out, which is fitted on the teacher's labels of the true wear as the estimator is on
    the environment's, and so without its ``reference_bound`` (which only marks joints the
    read-out cannot see). The features' other calibration, the wear index's
    ``peak_sensitivity``, stays: one scale per joint that the policy could learn itself."""
    features = dataclasses.replace(
        config.features, readout_quantiles=None, readout=None, reference_bound=None
    )
    return config.replace(features=features)


def teacher_seeds(config: AgentConfig) -> tuple[list[int], list[int]]:
    """The reset seeds of the warm start's teacher runs: ``pretrain.episodes`` from the
    training seed block at offset 500, then ``pretrain.obstructed_episodes`` right after them
    (each with a certain obstruction)."""
    first = seed_blocks.training_seed(config.seed) + 500
    end = first + config.pretrain.episodes
    return list(range(first, end)), list(range(end, end + config.pretrain.obstructed_episodes))


def teacher_env(config: AgentConfig, files: dict[str, str]) -> gym.Env:
    """The observation stack a teacher run plays in (built again in a worker)."""
    return observation_wrappers(make_env(config), files or None, config.features)[-1]


def teacher_runs(
    config: AgentConfig,
    estimator_files: dict[str, str | os.PathLike] | None = None,
    progress: bool = False,
) -> TeacherRuns:
    """The warm start's teacher-labelled episodes (:func:`agents.pretrain.collect`, training
    seed block, offset 500; the obstructed ones right after the ordinary ones) in the
    observation of an agent with ``estimator_files``, and the config with the wear index's
    ``peak_sensitivity`` and, with ``readout_quantiles`` set, the wear ``readout`` and the
    ``reference_bound`` fitted on them (unless the config sets them); the runs' observations
    get those features too, and their labels say "maintain" where a joint is unseen. Without
    ``estimator_files`` a health config's runs play in the current summaries' observation
    (:func:`current_summaries`): the teacher acts on ``info``, so any observation serves it."""
    files = {k: str(Path(v)) for k, v in (estimator_files or {}).items()}
    config = _own_inputs(config, files)
    source = config
    if not files and config.features.inputs == "engineered":
        config = currents_alone(config)
    env = teacher_env(config, files)
    seeds, obstructed = teacher_seeds(config)
    gamma = float(config.hyperparams.get("gamma", 0.99))
    try:
        data = pretrain.collect(
            env,
            config.pretrain,
            seeds,
            gamma,
            config.reward_scale,
            progress,
            obstructed,
            make_env=partial(teacher_env, config, files),
        )
    finally:
        env.close()
    data["seeds"] = seeds
    data["obstructed_seeds"] = obstructed
    data["teacher_actions"] = data["actions"]  # before the read-out relabels unseen joints
    obs = data["obs"]
    features = config.features
    if "peak_ratio" in obs:  # the engineered features' wear index (not on the health estimate)
        sensitivity = features.peak_sensitivity or pretrain.fit_peak_sensitivity(
            obs["peak_ratio"], data["wear"]
        )
        features = dataclasses.replace(features, peak_sensitivity=sensitivity)
        obs["wear_index"] = wear_index(obs["peak_ratio"], obs["peak_ratio_fast"], sensitivity)
    if "columns" in data:
        readout = features.readout or fit_wear_readout(
            data["columns"], data["wear"], seed=config.seed, increasing=features.readout_increasing
        )
        bound = features.reference_bound or pretrain.fit_reference_bound(obs)
        features = dataclasses.replace(features, readout=readout, reference_bound=bound)
        unseen = data.pop("dead")
        if bound is not None:
            unseen = unseen | tainted_references(obs, bound)
        obs["fitted_wear"] = wear_readout(data.pop("columns"), readout, unseen)
        data["actions"] = pretrain.relabel_unseen(data["actions"], obs, unseen)
    return TeacherRuns(source, config.replace(features=features), files, data)


def _warm_start(
    model: Any,
    config: AgentConfig,
    data: dict[str, Any],
    out: Path,
    save: Callable[[Any, Path], Path],
) -> Path:
    """Behaviour cloning of the teacher (:mod:`agents.pretrain`) on its runs; writes
    ``pretrained.zip`` (the cloned agent before RL) and ``pretrain.json``."""
    report = pretrain.clone(model, data, config.pretrain, seed=config.seed)
    report["peak_sensitivity"] = list(config.features.peak_sensitivity or ())
    report["reference_bound"] = list(config.features.reference_bound or ())
    if config.features.readout is not None:
        report["readout_trees"] = [len(t.roots) for t in config.features.readout.joints]
    seeds = {"seeds": data["seeds"], "obstructed_seeds": data["obstructed_seeds"]}
    _write_json(out / "pretrain.json", {**seeds, **report})
    return save(model, out / "pretrained.zip")


def _policy_kwargs(config: AgentConfig) -> dict[str, Any]:
    return {"net_arch": list(config.net_arch)}


def agent_meta(config: AgentConfig, name: str, timesteps: int) -> dict[str, Any]:
    """The metadata stored in an agent file (see :mod:`agents.agent_io`)."""
    return {
        "name": name,
        "algorithm": config.algorithm,
        "hyperparams": dict(config.hyperparams),
        "policy_kwargs": _policy_kwargs(config),
        "features": config.features.to_dict(),
        "env_id": ENV_ID,
        "env_kwargs": config.to_dict()["env"],
        "max_episode_steps": config.max_episode_steps,
        "config": config.to_dict(),
        "timesteps": int(timesteps),
        "package_version": package_version(),
    }


def build_model(
    config: AgentConfig, vec: Any, *, seed: int | None = None, tensorboard_log: str | None = None
) -> Any:
    """The untrained SB3 model of ``config`` on the vectorised environment ``vec``, its weights
    drawn from ``seed`` (default ``config.seed``) and its action bias set from
    ``initial_action_probs``."""
    from stable_baselines3.common.utils import set_random_seed

    seed = config.seed if seed is None else seed
    set_random_seed(seed)
    model = _algorithm_class(config.algorithm)(
        "MultiInputPolicy",
        vec,
        seed=seed,
        verbose=0,
        device="cpu",
        tensorboard_log=tensorboard_log,
        policy_kwargs=_policy_kwargs(config),
        **config.hyperparams,
    )
    if config.initial_action_probs is not None:
        import torch

        with torch.no_grad():
            bias = model.policy.action_net.bias
            bias.copy_(torch.log(torch.tensor(config.initial_action_probs)))
    return model


class _SpacesOnly(gym.Env):
    """An environment that has only its spaces: enough to construct an SB3 model on."""

    def __init__(self, observation_space: gym.Space, action_space: gym.Space) -> None:
        self.observation_space = observation_space
        self.action_space = action_space

    def step(self, action: Any) -> Any:
        raise RuntimeError("a spaces-only environment cannot step")


def check_training(config: AgentConfig, estimator_files: dict[str, str] | None = None) -> None:
    """Refuse what would fail once training started, before anything is written: the ``[env]``
    table by building the environment with the observation stack, and the algorithm's table by
    constructing the untrained model (on spaces-only copies of it, ``n_envs`` of them). A
    second of work; a ``ValueError`` naming the table."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    try:
        env = make_env(config)
    except (TypeError, ValueError) as err:
        raise ValueError(f"[env]: {err}") from err
    try:
        policy_env = observation_wrappers(env, estimator_files or None, config.features)[-1]
        spaces = (policy_env.observation_space, policy_env.action_space)
    finally:
        env.close()
    vec = DummyVecEnv([partial(_SpacesOnly, *spaces) for _ in range(config.n_envs)])
    try:
        build_model(config, vec)
    except (AssertionError, ValueError, TypeError) as err:
        raise ValueError(f"[{config.algorithm}]: the model cannot be built ({err})") from err


class TrainingInterrupted(KeyboardInterrupt):
    """A training run stopped by Ctrl-C: ``out`` is the run folder, ``partial`` the folder
    holding the interrupted run's complete files (``out`` itself unless ``out`` held an
    earlier run, which stays whole)."""

    def __init__(self, out: Path, partial: Path) -> None:
        super().__init__(str(partial))
        self.out = out
        self.partial = partial


def _holds_run(out: Path) -> bool:
    return any((out / name).exists() for name in RUN_FILES)


def _publish(work: Path, out: Path) -> None:
    """Move a completed run from ``work`` into ``out`` over an earlier run: each file by a
    rename (``agent.zip`` last), the earlier run's files this one did not write removed
    (checkpoints of other step counts stay), then ``work`` removed."""
    for name in RUN_FILES:
        new, old = work / name, out / name
        if new.is_dir():
            old.mkdir(exist_ok=True)
            for f in sorted(new.iterdir()):
                os.replace(f, old / f.name)
        elif new.exists():
            os.replace(new, old)
        elif old.is_file():
            old.unlink()
    shutil.rmtree(work)


def train_agent(
    config: AgentConfig,
    out_dir: str | os.PathLike,
    *,
    estimator_files: dict[str, str | os.PathLike] | None = None,
    name: str | None = None,
    progress: bool = True,
    tensorboard: bool = True,
    threads: int | None = 1,
    teacher: TeacherRuns | None = None,
) -> TrainOutcome:
    """Train an agent into ``out_dir``: ``agent.zip`` (final), ``best.zip`` (best on the
    validation seeds), ``checkpoints/``, ``validation.json``, ``config.json`` and TensorBoard
    logs in ``tb/``. ``estimator_files`` (roles ``classifier``/``regressor``) put estimators in
    the observation; without them the agent acts on the current features alone
    (:func:`currents_alone`: no wear read-out either), or, for a health config (``estimator``
    ``"health"``), on the generic summaries of the health estimator's input streams
    (:func:`current_summaries`). ``teacher``
    (:func:`teacher_runs`, collected with the same config) spares the warm start its own
    collection: an agent and its ablation can share one (:meth:`TeacherRuns.for_agent`).

    The config is checked first (:func:`check_training`): a bad one writes nothing. An
    interruption (Ctrl-C, a kill) leaves only complete files: each is written to a temporary
    name and renamed. Where ``out_dir`` holds an earlier run, the new run is written into a
    hidden folder in it and moved over the earlier one once complete; until then the earlier
    run stays whole (an interrupted or failed run's complete files stay in that folder;
    :class:`TrainingInterrupted` says where).
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"the output folder {out} is a file, not a folder")
    files = {k: str(Path(v)) for k, v in (estimator_files or {}).items()}
    for role, f in files.items():
        if not Path(f).is_file():
            raise FileNotFoundError(f"{role} estimator file not found: {f}")
    if teacher is not None and not config.pretrain.enabled:
        raise ValueError("teacher runs were given, but the config has no warm start (pretrain)")
    label = name or (f"{config.algorithm}_estimator" if files else f"{config.algorithm}_currents")
    config = _own_inputs(config, files)
    if threads:
        import torch

        torch.set_num_threads(threads)
    check_training(config, files)
    out.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(dir=out, prefix=".run-")) if _holds_run(out) else out
    try:
        return _train(config, out, work, files, label, progress, tensorboard, teacher)
    except KeyboardInterrupt as err:
        raise TrainingInterrupted(out, work) from err


def _train(
    config: AgentConfig,
    out: Path,
    work: Path,
    files: dict[str, str],
    label: str,
    progress: bool,
    tensorboard: bool,
    teacher: TeacherRuns | None,
) -> TrainOutcome:
    """:func:`train_agent`'s run, written into ``work`` and published into ``out``."""
    start = time.perf_counter()
    data = None
    if config.pretrain.enabled:  # before the environments: it calibrates their features
        runs = teacher or teacher_runs(config, files, progress)
        config, data = runs.for_agent(config, files)
    _write_json(
        work / "config.json", {"name": label, "estimator_files": files, "config": config.to_dict()}
    )
    history: list[dict[str, Any]] = []
    loaded_estimators: dict[str, Any] = {}

    def save(model: Any, path: Path) -> Path:
        return save_agent(model, path, agent_meta(config, label, model.num_timesteps), files)

    def policy_for(model: Any, env: gym.Env) -> AgentPolicy:
        if files and not loaded_estimators:
            loaded_estimators.update({r: load_role_estimator(r, f) for r, f in files.items()})
        return AgentPolicy(model, env, loaded_estimators or None, config.features, name=label)

    vec = make_vec_env(config, files)
    try:
        model = build_model(config, vec, tensorboard_log=str(out / "tb") if tensorboard else None)
        pretrained = None
        if data is not None:
            pretrained = _warm_start(model, config, data, work, save)
        # SB3 seeded the environments with config.seed + i; move them to their own block.
        vec.seed(seed_blocks.training_seed(config.seed))
        callbacks = _callbacks(config, work, save, policy_for, history, label)
        model.learn(
            config.total_timesteps, callback=callbacks, progress_bar=progress, tb_log_name=label
        )
        save(model, work / "agent.zip")
    finally:
        vec.close()
    if work != out:
        _publish(work, out)
    best = out / "best.zip"
    if pretrained is not None:
        pretrained = out / pretrained.name
    return TrainOutcome(
        out,
        out / "agent.zip",
        best if best.is_file() else None,
        history,
        time.perf_counter() - start,
        int(model.num_timesteps),
        pretrained,
    )


__all__ = [
    "CONFIG_DIR",
    "AgentConfig",
    "TeacherRuns",
    "TrainOutcome",
    "TrainingInterrupted",
    "agent_meta",
    "build_model",
    "check_training",
    "config_path",
    "current_summaries",
    "currents_alone",
    "load_config",
    "make_env",
    "make_vec_env",
    "resolve_vec_env",
    "teacher_runs",
    "teacher_seeds",
    "train_agent",
    "validation_workers",
]
