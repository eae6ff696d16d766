"""The one config module of the maintenance agents: :class:`AgentConfig` (one training run)
and its TOML files (:func:`load_config`, :func:`config_path`; the files live in
``agents/configs/``).
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents import seeds as seed_blocks
from agents.agent_io import ALGORITHMS
from agents.feature_config import FeatureConfig
from agents.hyperparams import check_hyperparams
from agents.pretrain import PretrainConfig
from scara_gym.envs.scara_current import check_env_kwargs
from scara_gym.faults.obstruction import check_obstructed_fraction

CONFIG_DIR = Path(__file__).resolve().parent / "configs"
VEC_ENVS = ("auto", "subproc", "dummy")
#: The estimators the pipeline can build for an agent (:attr:`AgentConfig.estimator`).
ESTIMATOR_KINDS = ("classifier", "health")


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


__all__ = [
    "CONFIG_DIR",
    "ESTIMATOR_KINDS",
    "VEC_ENVS",
    "AgentConfig",
    "config_path",
    "load_config",
]
