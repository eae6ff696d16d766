"""Trained-agent files: Stable-Baselines3's zip, plus what it takes to act again, loaded safely.

A trained agent is one ``.zip`` as SB3's ``save`` writes it (``data`` JSON, ``policy.pth``,
``policy.optimizer.pth``, ``pytorch_variables.pth``) with two kinds of members added:

* ``scara_pdm_agent.json``: the format tag, the algorithm, the agent's configuration
  (environment arguments, feature settings, policy network), and a SHA-256 per member;
* ``estimator_classifier.safetensors`` / ``estimator_regressor.safetensors``: the estimator
  files the agent's observations pass through, so the zip is self-contained.

Loading executes no pickled code. SB3 stores some entries of ``data`` with cloudpickle
(spaces, the policy class, schedules, buffer classes); SB3's ``load`` unpickles exactly the
entries not named in ``custom_objects``. :func:`load_agent` therefore reads ``data`` itself,
supplies a rebuilt object for every pickled entry it knows (spaces from the rebuilt
observation pipeline, classes and schedules from the stored configuration) and refuses the
file if any other pickled entry is present. The ``.pth`` members are read by SB3 with
``torch.load(weights_only=True)``, which admits only tensors and plain containers; the
estimators are safetensors files with their own integrity check. Every member is checked
against its recorded SHA-256 before anything is read (this catches a damaged or truncated file;
the safety against a forged one comes from never unpickling). Files are written to a
temporary name in the same folder and renamed once complete.
"""

from __future__ import annotations

import hashlib
import inspect
import io
import json
import os
import pickle
import re
import tempfile
import warnings
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.environments import make_env
from agents.feature_config import FeatureConfig
from agents.observation_stack import ObservationPipeline, observation_wrappers
from predictors.datasets.atomic import atomic_write
from scara_gym.envs.arguments import resolve_adc_rate
from scara_gym.envs.maintenance import MaintenanceConfig
from scara_gym.envs.scara_current import ScaraCurrentEnv

#: The metadata member and its format tag and version.
META_MEMBER = "scara_pdm_agent.json"
FORMAT_NAME = "scara-pdm-agent"
FORMAT_VERSION = 1
#: Estimator roles and the member each is stored in.
ESTIMATOR_MEMBERS = {
    "classifier": "estimator_classifier.safetensors",
    "regressor": "estimator_regressor.safetensors",
    "health": "estimator_health.safetensors",
}
#: Members SB3 writes; a file with any other member is refused.
SB3_MEMBERS = frozenset(
    {
        "data",
        "policy.pth",
        "policy.optimizer.pth",
        "pytorch_variables.pth",
        "_stable_baselines3_version",
        "system_info.txt",
    }
)
#: Run-time state SB3 would pickle; not saved, and set to None if a file holds it.
RUNTIME_STATE = (
    "_last_obs",
    "_last_original_obs",
    "_last_episode_starts",
    "ep_info_buffer",
    "ep_success_buffer",
)
ALGORITHMS = ("ppo", "dqn")
#: ScaraCurrent-v0 arguments that change what an observation holds or means, and what each
#: changes: an agent acts only in an environment that agrees with its own on each, even where
#: the observation's shape happens to match.
OBSERVATION_ARGUMENTS = {
    "sensor_mode": "the current channels",
    "command_observation": "the commanded-motion observation",
    "adc_rate": "the current samples per period",
    "physics_rate": "the current samples per period",
    "decision_period": "the current samples per period",
    "sensor_range": "the current channels' full scales",
}


def _algorithm_class(name: str) -> Any:
    from stable_baselines3 import DQN, PPO

    if name not in ALGORITHMS:
        raise ValueError(f"algorithm must be one of {ALGORITHMS}, got {name!r}")
    return {"ppo": PPO, "dqn": DQN}[name]


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def save_agent(
    model: Any,
    path: str | os.PathLike,
    meta: dict[str, Any],
    estimator_files: dict[str, str | os.PathLike] | None = None,
) -> Path:
    """Write ``model`` (an SB3 algorithm) with ``meta`` and the estimator files into one zip at
    ``path``, atomically: a temporary file in the same folder is renamed onto ``path`` only once
    complete, so an interruption leaves the previous file (or none), never half of one."""
    path = Path(path)
    if path.suffix != ".zip":
        raise ValueError(f"an agent file must end in .zip, got {path}")
    path.parent.mkdir(parents=True, exist_ok=True)
    estimator_files = dict(estimator_files or {})
    unknown = sorted(set(estimator_files) - set(ESTIMATOR_MEMBERS))
    if unknown:
        raise ValueError(
            f"estimator roles must be among {sorted(ESTIMATOR_MEMBERS)}, got {unknown}"
        )
    buffer = io.BytesIO()
    model.save(buffer, exclude=list(RUNTIME_STATE))
    with zipfile.ZipFile(buffer, "a", compression=zipfile.ZIP_DEFLATED) as zf:
        digests = {name: _sha256(zf.read(name)) for name in zf.namelist()}
        estimators = {}
        for role, src in estimator_files.items():
            blob = Path(src).read_bytes()
            zf.writestr(ESTIMATOR_MEMBERS[role], blob)
            digests[ESTIMATOR_MEMBERS[role]] = _sha256(blob)
            estimators[role] = ESTIMATOR_MEMBERS[role]
        full = {
            **meta,
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "estimators": estimators,
            "sha256": digests,
        }
        zf.writestr(META_MEMBER, json.dumps(full, indent=2, sort_keys=True, allow_nan=False))
    with atomic_write(path) as handle:
        handle.write(buffer.getvalue())
    return path


def read_agent_meta(path: str | os.PathLike) -> dict[str, Any]:
    """The metadata of an agent file, after checking every member's SHA-256.

    Raises FileNotFoundError for a missing file and ValueError for anything that is not a
    complete, unaltered agent file of this format.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"agent file not found: {path}")
    path.open("rb").close()  # an unreadable file raises PermissionError, not "not a zip"
    if not zipfile.is_zipfile(path):
        raise ValueError(f"{path} is not a trained-agent file (not a zip archive; truncated?)")
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            if META_MEMBER not in names:
                raise ValueError(
                    f"{path} is not a scara-pdm agent file, or a truncated one (no {META_MEMBER})"
                )
            meta = json.loads(zf.read(META_MEMBER))
            if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
                raise ValueError(f"{path} is not a {FORMAT_NAME} file")
            if meta.get("format_version") != FORMAT_VERSION:
                raise ValueError(
                    f"{path} has agent format version {meta.get('format_version')!r}; this code "
                    f"reads version {FORMAT_VERSION}"
                )
            digests = meta.get("sha256")
            estimators = meta.get("estimators") or {}
            if not isinstance(digests, dict) or not isinstance(estimators, dict):
                raise ValueError(f"{path}: {META_MEMBER} lacks its member digests (sha256)")
            allowed = SB3_MEMBERS | set(ESTIMATOR_MEMBERS.values()) | {META_MEMBER}
            extra = sorted(names - allowed)
            if extra:
                raise ValueError(f"{path} holds unexpected members {extra}: refused")
            if any(ESTIMATOR_MEMBERS.get(role) != member for role, member in estimators.items()):
                raise ValueError(f"{path}: its estimators {estimators} are not the known members")
            needed = {"data", "policy.pth", *digests, *estimators.values()}
            missing = sorted(needed - names)
            if missing:
                raise ValueError(f"{path} is incomplete: members {missing} are missing")
            for name in sorted(names - {META_MEMBER}):
                if digests.get(name) != _sha256(zf.read(name)):
                    raise ValueError(f"{path}: member {name!r} fails its SHA-256 check (altered?)")
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError, zlib.error) as err:
        raise ValueError(f"{path} is a damaged agent file: {err}") from err
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: {META_MEMBER} is not valid JSON ({err})") from err
    except NotImplementedError as err:  # a compression method zipfile cannot read
        raise ValueError(f"{path} is not a scara-pdm agent file: {err}") from err
    return meta


@dataclass
class LoadedAgent:
    """A loaded agent: the SB3 model, its metadata and the estimator files' bytes."""

    model: Any
    meta: dict[str, Any]
    estimator_bytes: dict[str, bytes] = field(default_factory=dict)
    path: Path | None = None

    @property
    def algorithm(self) -> str:
        """``"ppo"`` or ``"dqn"``."""
        return str(self.meta["algorithm"])

    @property
    def uses_estimator(self) -> bool:
        """Whether the agent's observations pass through an estimator."""
        return bool(self.estimator_bytes)


def _custom_objects(
    data: dict[str, Any],
    meta: dict[str, Any],
    observation_space: gym.Space,
    action_space: gym.Space,
    path: Path,
) -> dict[str, Any]:
    """A replacement for every cloudpickled entry of SB3's ``data``; refuses unknown ones."""
    from stable_baselines3.common.buffers import DictReplayBuffer, DictRolloutBuffer
    from stable_baselines3.common.type_aliases import TrainFreq, TrainFrequencyUnit
    from stable_baselines3.common.utils import FloatSchedule, LinearSchedule

    algo = meta["algorithm"]
    hp = dict(meta.get("hyperparams") or {})
    cls = _algorithm_class(algo)
    lr = float(hp.get("learning_rate", 3e-4 if algo == "ppo" else 1e-4))
    known: dict[str, Any] = {
        "policy_class": cls.policy_aliases["MultiInputPolicy"],
        "observation_space": observation_space,
        "action_space": action_space,
        "lr_schedule": FloatSchedule(lr),
        "learning_rate": lr,
        "policy_kwargs": dict(meta.get("policy_kwargs") or {}),
    }
    if algo == "ppo":
        known["rollout_buffer_class"] = DictRolloutBuffer
        known["clip_range"] = FloatSchedule(float(hp.get("clip_range", 0.2)))
        if hp.get("clip_range_vf") is not None:
            known["clip_range_vf"] = FloatSchedule(float(hp["clip_range_vf"]))
    else:
        known["replay_buffer_class"] = DictReplayBuffer
        freq = hp.get("train_freq", 4)
        n, unit = (freq, "step") if isinstance(freq, int) else tuple(freq)
        known["train_freq"] = TrainFreq(int(n), TrainFrequencyUnit(unit))
        known["exploration_schedule"] = LinearSchedule(
            float(hp.get("exploration_initial_eps", 1.0)),
            float(hp.get("exploration_final_eps", 0.05)),
            float(hp.get("exploration_fraction", 0.1)),
        )
    objects = {}
    for key, value in data.items():
        if isinstance(value, dict) and ":serialized:" in value:
            if key in known:
                objects[key] = known[key]
            elif key in RUNTIME_STATE:
                objects[key] = None
            else:
                raise ValueError(
                    f"{path}: SB3 entry {key!r} is stored as a pickle that this loader does not "
                    "rebuild; refusing to unpickle it"
                )
    objects["policy_kwargs"] = known["policy_kwargs"]
    return objects


def load_agent(
    path: str | os.PathLike,
    observation_space_for: Any,
    *,
    device: str = "cpu",
) -> LoadedAgent:
    """Load an agent file without executing pickled code.

    ``observation_space_for(meta, estimator_bytes)`` returns the policy's observation space
    (rebuilt from the metadata, e.g. by wrapping a fresh environment); SB3 then checks the
    weights against it. Raises FileNotFoundError for a missing file and ValueError for a
    corrupt, altered or foreign one.
    """
    path = Path(path)
    meta = read_agent_meta(path)
    with zipfile.ZipFile(path) as zf:
        try:
            data = json.loads(zf.read("data"))
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise ValueError(f"{path}: SB3's data member is not valid JSON ({err})") from err
        if not isinstance(data, dict):
            raise ValueError(f"{path}: SB3's data member is not a JSON object")
        estimator_bytes = {
            role: zf.read(member) for role, member in (meta.get("estimators") or {}).items()
        }
    try:
        cls = _algorithm_class(meta.get("algorithm"))
        observation_space = observation_space_for(meta, estimator_bytes)
        objects = _custom_objects(data, meta, observation_space, gym.spaces.Discrete(3), path)
    except (ValueError, TypeError, KeyError) as err:
        raise _naming(path, err) from err
    try:
        with warnings.catch_warnings():
            # torch's note on a pickle protocol it was handed; the refusal below says it all
            warnings.filterwarnings("ignore", message="Detected pickle protocol")
            model = cls.load(path, custom_objects=objects, device=device)
    except pickle.UnpicklingError as err:
        raise ValueError(
            f"{path}: a .pth member holds pickled code or other bytes, not plain weights: it is "
            "not a scara-pdm agent file; refusing to load it"
        ) from err
    except (RuntimeError, KeyError, ValueError, TypeError, EOFError, zipfile.BadZipFile) as err:
        raise ValueError(f"{path}: the SB3 model cannot be loaded ({err})") from err
    return LoadedAgent(model=model, meta=meta, estimator_bytes=estimator_bytes, path=path)


def _naming(path: Path, err: Exception) -> ValueError:
    """``err`` as a ValueError whose message names ``path``."""
    text = str(err.args[0]) if isinstance(err, KeyError) and err.args else str(err)
    return ValueError(text if str(path) in text else f"{path}: {text}")


def predict_action(model: Any, observation: dict[str, np.ndarray]) -> int:
    """The model's deterministic action for one (not vectorised) observation."""
    action, _ = model.predict(observation, deterministic=True)
    return int(np.asarray(action).reshape(-1)[0])


def load_role_estimator(role: str, path: str | os.PathLike) -> Any:
    """The estimator file of ``role`` (a key of :data:`ESTIMATOR_MEMBERS`), loaded and
    verified: a health estimator by its own format, the others as estimator files."""
    if role == "health":
        from predictors.health.estimator import load_health_estimator  # torch only here

        return load_health_estimator(path)
    from predictors.estimator import load_estimator

    return load_estimator(path)


def estimators_from_bytes(estimator_bytes: dict[str, bytes]) -> dict[str, Any]:
    """Load the estimators stored in an agent file (verified as any estimator file)."""
    out = {}
    with tempfile.TemporaryDirectory(prefix="scara-pdm-agent-") as tmp:
        for role, blob in estimator_bytes.items():
            file = Path(tmp) / f"{role}.safetensors"
            file.write_bytes(blob)
            try:
                out[role] = load_role_estimator(role, file)
            except ValueError as err:
                member = ESTIMATOR_MEMBERS.get(role, role)
                raise ValueError(str(err).replace(str(file), f"its {member}")) from err
    return out


class AgentPolicy:
    """A trained model as a :class:`agents.baselines.Policy`: it turns each raw observation
    into the policy's inputs (the stack :func:`agents.observation_stack.observation_wrappers` builds
    from the estimators and the feature settings, ``features.inputs`` included) and acts
    deterministically. It never reads ``info``."""

    def __init__(
        self,
        model: Any,
        env: gym.Env,
        estimators: dict[str, Any] | None,
        features: Any,
        name: str = "agent",
    ) -> None:
        self.model = model
        self.name = name
        self.estimators = dict(estimators or {})
        self.pipeline = ObservationPipeline(observation_wrappers(env, estimators, features))
        expected = model.observation_space
        if self.pipeline.observation_space != expected:
            raise ValueError(
                "the agent's observation space does not match the one its configuration "
                f"builds on this environment: {expected} vs {self.pipeline.observation_space}"
            )

    def reset(self) -> None:
        self.pipeline.reset()

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> int:
        return predict_action(self.model, self.pipeline(obs))


def check_environment(path: str | os.PathLike, meta: dict[str, Any], env: gym.Env) -> None:
    """Refuse ``env`` where it differs from the agent's own environment (its stored
    ``env_kwargs``, defaults where not given) in one of :data:`OBSERVATION_ARGUMENTS`; the
    ``ValueError`` names the file, the argument and both values. Other environments than
    ScaraCurrent-v0 are left to the observation-space check."""
    base = getattr(env, "unwrapped", env)
    if not isinstance(base, ScaraCurrentEnv):
        return
    saved = meta.get("env_kwargs") or {}
    if not isinstance(saved, dict):
        raise ValueError(f"{path}: its env_kwargs are not a table of arguments")
    defaults = inspect.signature(ScaraCurrentEnv.__init__).parameters
    for key in OBSERVATION_ARGUMENTS:
        trained = saved.get(key, defaults[key].default)
        given = getattr(base, key)
        if key == "adc_rate":
            trained = resolve_adc_rate(trained)  # a preset name stands for its rate
        elif key == "sensor_range" and not isinstance(trained, str):
            trained = tuple(trained)  # JSON gives a list
        if trained != given:
            raise ValueError(
                f"{path}: the agent was trained with {key}={trained!r}, the environment has "
                f"{key}={given!r} ({OBSERVATION_ARGUMENTS[key]} differ); give it an environment "
                f"with {key}={trained!r}"
            )
    trained_lead = _lead_time_s(saved.get("maintenance"))
    given_lead = base.maintenance_config.lead_time_s
    if (trained_lead > 0.0) != (given_lead > 0.0):
        raise ValueError(
            f"{path}: the agent was trained with a maintenance lead time of {trained_lead:g} s, "
            f"the environment has {given_lead:g} s (the observation's maintenance_call is there "
            f"only with a lead time); give it an environment with "
            f'maintenance={{"lead_time_s": {trained_lead:g}}}'
        )


def _lead_time_s(saved: Any) -> float:
    """The maintenance lead time [s] of a stored ``maintenance`` argument: a dict of
    :class:`MaintenanceConfig`'s fields, the ``repr`` of one, or absent (the default)."""
    if isinstance(saved, dict):
        return float(saved.get("lead_time_s", MaintenanceConfig().lead_time_s))
    if isinstance(saved, str):
        found = re.search(r"lead_time_s=([0-9.eE+-]+)", saved)
        return float(found.group(1)) if found else 0.0  # stored before there was a lead time
    return MaintenanceConfig().lead_time_s


def load_policy(path: str | os.PathLike, env: gym.Env, name: str | None = None) -> AgentPolicy:
    """Load an agent file as a policy acting in ``env`` (a ScaraCurrent-v0 environment that is
    not wrapped by the agent's observation stack); no pickled code is executed."""
    cache: dict[str, Any] = {}

    def space_for(meta: dict[str, Any], estimator_bytes: dict[str, bytes]) -> gym.Space:
        cache["features"] = FeatureConfig.from_dict(dict(meta.get("features") or {}))
        cache["estimators"] = estimators_from_bytes(estimator_bytes) if estimator_bytes else None
        return observation_wrappers(env, cache["estimators"], cache["features"])[
            -1
        ].observation_space

    check_environment(path, read_agent_meta(path), env)
    agent = load_agent(path, space_for)
    label = name or str(agent.meta.get("name") or Path(path).stem)
    try:
        return AgentPolicy(agent.model, env, cache["estimators"], cache["features"], name=label)
    except ValueError as err:
        raise _naming(Path(path), err) from err


def check_agent_file(path: str | os.PathLike, env_kwargs: dict[str, Any] | None = None) -> None:
    """Refuse a bad agent file before any work starts: load it completely, as a policy acting
    in a fresh ScaraCurrent-v0 of ``env_kwargs`` (default: the agent's own environment), so
    that every check of :func:`load_policy` runs (digests, no pickled code, the stored
    estimators, the weights against the observation the configuration builds). A second of
    work; raises FileNotFoundError or a ValueError naming the file."""
    if env_kwargs is None:
        env_kwargs = read_agent_meta(path).get("env_kwargs") or {}
        if not isinstance(env_kwargs, dict):
            raise ValueError(f"{path}: its env_kwargs are not a table of arguments")
        try:
            env = make_env(env_kwargs)
        except (TypeError, ValueError) as err:
            raise ValueError(f"{path}: its environment cannot be built ({err})") from err
    else:
        env = make_env(env_kwargs)
    try:
        load_policy(path, env)
    finally:
        env.close()


__all__ = [
    "ALGORITHMS",
    "ESTIMATOR_MEMBERS",
    "AgentPolicy",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "META_MEMBER",
    "LoadedAgent",
    "OBSERVATION_ARGUMENTS",
    "check_agent_file",
    "check_environment",
    "estimators_from_bytes",
    "load_agent",
    "load_policy",
    "load_role_estimator",
    "predict_action",
    "read_agent_meta",
    "save_agent",
]
