"""A trained health estimator: the network with the facts it needs to run on an environment
(channels, filter, scaling), streaming period by period, and its file.

The estimator may be a seed ensemble: members of one config and scaling, trained with
distinct seeds, whose estimates are averaged (:func:`health_ensemble`). One network's
high-wear error moves with its training seed by more than most settings move it
(docs/health-estimator.md); the members' mean is steadier.

The file is one ``.safetensors`` with the weights (a member's under ``member{i}.``) and, in
its string metadata, the :class:`HealthSpec`'s JSON and a SHA-256 digest of that JSON and
every tensor (:func:`predictors.estimator_file.digest`), written atomically and loaded
without pickle.
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from predictors.datasets.atomic import atomic_write
from predictors.estimator_file import check_digest, digest, read_safetensors
from predictors.health.dataset import HealthDataset
from predictors.health.inputs import (
    COMMAND_CHANNELS,
    input_names,
    period_inputs,
    recorded_inputs,
)
from predictors.health.model import HealthConfig, HealthNet
from predictors.health.streaming import NumpyHealthStep
from predictors.reference import ReferenceLevels

FORMAT_NAME = "scara-pdm/health-estimator"
FORMAT_VERSION = 2
#: The versions this code reads (1: a single network, before ensembles).
READABLE_VERSIONS = (1, 2)
_META_KEY = "scara_pdm_health"
_DIGEST_KEY = "sha256"


@dataclass(frozen=True)
class HealthSpec:
    """What a health estimator was trained on: the network's config, the scaling of its
    inputs (``mean``, ``std`` per input of :func:`predictors.health.inputs.input_names`), the
    filtered channels' names, the anti-pulse filter's block length, the decision period [s],
    the sensor mode, the raw channels whose block jitter it reads, the self-calibration's
    ``reference_steps`` (None: none), whether it reads the commanded joint velocity
    (``command``: the last four channels), its hyper-parameters and free-form facts.
    ``ensemble_seeds`` names the training seed of every member of a seed ensemble (at least
    two, distinct); ``()`` is a single network."""

    config: HealthConfig
    mean: tuple[float, ...]
    std: tuple[float, ...]
    channel_names: tuple[str, ...]
    filter_n: int
    period_s: float
    sensor_mode: str | None = None
    jitter: tuple[str, ...] = ()
    reference_steps: int | None = None
    command: bool = False
    hyperparams: dict[str, Any] = field(default_factory=dict)
    facts: dict[str, Any] = field(default_factory=dict)
    ensemble_seeds: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        seeds = self.ensemble_seeds
        if seeds and (
            len(seeds) < 2
            or len(set(seeds)) < len(seeds)
            or any(isinstance(v, bool) or not isinstance(v, int) for v in seeds)
        ):
            raise ValueError(
                f"ensemble_seeds must be () or at least 2 distinct integers, got {seeds!r}"
            )
        c = self.config.n_inputs
        names = input_names(self.channel_names, self.reference_steps)
        if not (len(self.mean) == len(self.std) == len(names) == c):
            raise ValueError(
                f"mean, std and the inputs {names} must each have n_inputs={c} entries, got "
                f"{len(self.mean)}, {len(self.std)}, {len(names)}"
            )
        if any(not s > 0 for s in self.std):
            raise ValueError(f"std must be > 0 for every channel, got {self.std}")

    @property
    def n_members(self) -> int:
        """The networks the estimator averages (1: a single network)."""
        return max(1, len(self.ensemble_seeds))

    def to_json(self) -> str:
        d = dataclasses.asdict(self)
        d["format"], d["format_version"] = FORMAT_NAME, FORMAT_VERSION
        return json.dumps(d, sort_keys=True, allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> HealthSpec:
        d = json.loads(text)
        if d.pop("format", None) != FORMAT_NAME:
            raise ValueError(f"not a {FORMAT_NAME} file")
        version = d.pop("format_version", None)
        if version not in READABLE_VERSIONS:
            raise ValueError(f"format version {version}, this code reads {READABLE_VERSIONS}")
        d["config"] = HealthConfig.from_dict(d["config"])
        for k in ("mean", "std", "channel_names", "jitter", "ensemble_seeds"):
            if k in d:
                d[k] = tuple(d[k])
        return cls(**d)


@dataclass(frozen=True)
class HealthEstimate:
    """One period's estimate per joint: ``wear`` (4,) in [0, 1], ``rul_s`` (4,) the median
    remaining useful life [s], ``rul_s_interval`` (4, 2) its 90 % interval [s], and
    ``obstruction_probs`` (4,)."""

    wear: np.ndarray
    rul_s: np.ndarray
    rul_s_interval: np.ndarray
    obstruction_probs: np.ndarray


def _estimate(out, index: Any = ...) -> dict[str, np.ndarray]:
    rul = torch.exp(out.log_rul[index]).numpy()
    return {
        "wear": out.wear[index].numpy(),
        "rul_s": rul[..., 1],
        "rul_s_interval": rul[..., [0, 2]],
        "obstruction_probs": torch.sigmoid(out.obstruction_logit[index]).numpy(),
    }


def mean_of_members(estimates: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The ensemble's estimate of its members' (member axis first): the mean wear and
    obstruction probability, and the geometric mean of each RUL quantile (the mean of the
    log-quantiles the members' heads output)."""
    out = {}
    for k, v in estimates.items():
        v = np.asarray(v, np.float32)
        if v.shape[0] == 1:  # a single network's estimate, as it is
            out[k] = v[0]
        elif k.startswith("rul_s"):
            out[k] = np.exp(np.log(v).mean(axis=0)).astype(np.float32)
        else:
            out[k] = v.mean(axis=0).astype(np.float32)
    return out


def _stack_members(per_member: Sequence[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return {k: np.stack([p[k] for p in per_member]) for k in per_member[0]}


class HealthEstimator:
    """:class:`HealthNet` members (one, or a seed ensemble's) with their
    :class:`HealthSpec`, in eval mode on the CPU; its estimates are the members' mean
    (:func:`mean_of_members`)."""

    def __init__(self, members: HealthNet | Sequence[HealthNet], spec: HealthSpec) -> None:
        members = (members,) if isinstance(members, HealthNet) else tuple(members)
        if len(members) != spec.n_members:
            raise ValueError(
                f"the spec declares {spec.n_members} member(s) (ensemble_seeds="
                f"{spec.ensemble_seeds}), got {len(members)} network(s)"
            )
        if any(m.config != spec.config for m in members):
            raise ValueError("a member's config differs from the spec's")
        self.members = tuple(m.eval() for m in members)
        self.spec = spec
        self._numpy = NumpyHealthStep(self.members) if spec.config.inner == "pool" else None
        self._mean = np.asarray(spec.mean, np.float32)
        self._inv_std = (1.0 / np.asarray(spec.std, np.float32)).astype(np.float32)
        with torch.no_grad():  # a stop's estimate: the zero outer state's, fixed by the weights
            h = torch.zeros(spec.config.outer_hidden)
            per_member = [_estimate(m.head_outputs(h)) for m in self.members]
        self._fresh = mean_of_members(_stack_members(per_member))

    def scale(self, x: np.ndarray) -> np.ndarray:
        """Filtered samples (..., channels) in the network's units."""
        return (np.asarray(x, np.float32) - self._mean) * self._inv_std

    def init_state(self) -> Any:
        """The state at the start of an episode: the outer layers' (None: zeros) and the
        self-calibration's references."""
        k = self.spec.reference_steps
        return (None, None if k is None else ReferenceLevels(k))

    @torch.no_grad()
    def step(
        self, x: np.ndarray, speed: float, stop: bool, state: Any
    ) -> tuple[HealthEstimate, Any]:
        """One period: its filtered samples ``x`` (samples, channels), speed setting and
        whether the robot is in a maintenance stop; ``state`` from :meth:`init_state` or the
        last step. A pooled inner encoder runs in numpy for all members at once
        (:class:`~predictors.health.streaming.NumpyHealthStep`), a recurrent one in torch. A
        stop ends the life: the estimate is the fresh state's and the state returned is the
        start of the next life."""
        rnn_state, levels = self.init_state() if state is None else state
        inputs = period_inputs(x, float(speed), bool(stop), levels)
        if stop:
            return HealthEstimate(**{k: v.copy() for k, v in self._fresh.items()}), (None, levels)
        if self._numpy is not None:  # the pooled encoder: numpy, a fraction of torch's cost
            out, rnn_state = self._numpy.step(self.scale(inputs), float(speed), rnn_state)
            return HealthEstimate(**mean_of_members(out)), (rnn_state, levels)
        z = torch.from_numpy(self.scale(inputs))[None]
        s = torch.tensor([float(speed)])
        states = rnn_state or (None,) * len(self.members)
        per_member, after = [], []
        for model, member_state in zip(self.members, states, strict=True):
            h, member_state = model.outer(model.summarise(z, s)[None], member_state)
            per_member.append(_estimate(model.head_outputs(h[0, 0])))
            after.append(member_state)
        return HealthEstimate(**mean_of_members(_stack_members(per_member))), (tuple(after), levels)

    @torch.no_grad()
    def predict(self, ds: HealthDataset) -> dict[str, np.ndarray]:
        """Estimates for every period of ``ds``, each life from its start (as streaming
        gives them); stop periods get the fresh state's. Arrays (P, 4) and (P, 4, 2)."""
        if tuple(ds.channel_names) != tuple(self.spec.channel_names):
            raise ValueError(
                f"the data set's channels {tuple(ds.channel_names)} are not the ones the "
                f"estimator reads, {self.spec.channel_names}"
            )
        return mean_of_members(_stack_members([self._predict_member(m, ds) for m in self.members]))

    def _predict_member(self, model: HealthNet, ds: HealthDataset) -> dict[str, np.ndarray]:
        p = ds.n_periods
        result = {
            "wear": np.zeros((p, 4), np.float32),
            "rul_s": np.zeros((p, 4), np.float32),
            "rul_s_interval": np.zeros((p, 4, 2), np.float32),
            "obstruction_probs": np.zeros((p, 4), np.float32),
        }
        fresh = _estimate(model.head_outputs(torch.zeros(self.spec.config.outer_hidden)))
        for k, v in fresh.items():
            result[k][ds.stop] = v
        life = ds.life
        z = self.scale(
            recorded_inputs(ds.x, ds.speed, ds.stop, ds.episode, self.spec.reference_steps)
        )
        for lid in np.unique(life[life >= 0]):
            idx = np.flatnonzero(life == lid)
            out, _ = model(torch.from_numpy(z[idx])[None], torch.from_numpy(ds.speed[idx])[None])
            for k, v in _estimate(out, 0).items():
                result[k][idx] = v
        return result


def health_ensemble(
    estimators: Sequence[HealthEstimator], seeds: Sequence[int] | None = None
) -> HealthEstimator:
    """The seed ensemble of single-network ``estimators`` fitted on the same data with the
    same hyper-parameters and distinct training seeds (``seeds``; None: each one's
    ``facts["seed"]``). Its spec is the first one's, with every member's facts under
    ``facts["members"]``. Refused unless the members agree on everything but their weights
    and facts."""
    estimators = tuple(estimators)
    if len(estimators) < 2:
        raise ValueError(f"an ensemble needs at least 2 estimators, got {len(estimators)}")
    if any(e.spec.n_members != 1 for e in estimators):
        raise ValueError("the members of an ensemble must be single networks")
    if seeds is None:
        seeds = [e.spec.facts.get("seed") for e in estimators]
    seeds = tuple(seeds)
    if len(seeds) != len(estimators):
        raise ValueError(f"seeds must name one seed per estimator, got {len(seeds)} seeds")
    first = estimators[0].spec

    def shared(spec: HealthSpec) -> str:  # as the file holds it: tuples and lists alike
        return dataclasses.replace(spec, facts={}).to_json()

    for i, e in enumerate(estimators[1:], start=1):
        if shared(e.spec) != shared(first):
            raise ValueError(
                f"estimator {i} differs from estimator 0 in more than its weights and facts: "
                "the members of an ensemble share their config, scaling, channels and "
                "hyper-parameters"
            )
    members_facts = [dict(e.spec.facts, seed=s) for e, s in zip(estimators, seeds, strict=True)]
    spec = dataclasses.replace(
        first,
        ensemble_seeds=seeds,  # checked by HealthSpec
        facts={**first.facts, "seed": None, "members": members_facts},
    )
    return HealthEstimator([e.members[0] for e in estimators], spec)


def untrained_estimator(
    raw_channels: tuple[str, ...],
    *,
    jitter: tuple[str, ...] = (),
    filter_n: int = 12,
    period_s: float = 1.0,
    sensor_mode: str | None = "rms",
    config: HealthConfig | None = None,
    reference_steps: int | None = 5,
    command: bool = False,
    seed: int = 0,
) -> HealthEstimator:
    """An untrained estimator on ``raw_channels`` (with the block jitter of ``jitter``'s
    channels, and the commanded velocity with ``command``), unit scaling: what a step costs
    does not depend on the weights."""
    channels = tuple(raw_channels) + tuple(f"{c}_jitter" for c in jitter)
    if command:
        channels = channels + COMMAND_CHANNELS
    n = len(input_names(channels, reference_steps))
    config = dataclasses.replace(config or HealthConfig(), n_inputs=n)
    torch.manual_seed(seed)
    spec = HealthSpec(
        config=config,
        mean=(0.0,) * n,
        std=(1.0,) * n,
        channel_names=channels,
        filter_n=filter_n,
        period_s=period_s,
        sensor_mode=sensor_mode,
        jitter=tuple(jitter),
        reference_steps=reference_steps,
        command=command,
    )
    return HealthEstimator(HealthNet(config), spec)


def save_health_estimator(path: str | os.PathLike, estimator: HealthEstimator) -> Path:
    """Write ``estimator`` to one ``.safetensors`` file (atomically)."""
    from safetensors.torch import save

    tensors = {
        f"{prefix}{k}": v.detach().cpu().contiguous()
        for prefix, model in zip(_member_prefixes(estimator.spec), estimator.members, strict=True)
        for k, v in model.state_dict().items()
    }
    meta_json = estimator.spec.to_json()
    blob = save(tensors, metadata={_META_KEY: meta_json, _DIGEST_KEY: digest(meta_json, tensors)})
    with atomic_write(path) as handle:
        handle.write(blob)
    return Path(path)


def load_health_estimator(path: str | os.PathLike) -> HealthEstimator:
    """Load and verify a health estimator file; no pickled code is executed. Raises
    FileNotFoundError for a missing file and ValueError for a corrupt, altered or foreign one."""
    path = Path(path)
    tensors, meta = read_safetensors(path, _META_KEY, FORMAT_NAME, what="health estimator")
    check_digest(path, meta, tensors, _META_KEY)
    try:
        spec = HealthSpec.from_json(meta[_META_KEY])
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{path}: {err}") from err
    members = [HealthNet(spec.config) for _ in range(spec.n_members)]
    prefixes = _member_prefixes(spec)
    expected = {
        f"{prefix}{k}": tuple(v.shape)
        for prefix, model in zip(prefixes, members, strict=True)
        for k, v in model.state_dict().items()
    }
    if expected != {k: tuple(v.shape) for k, v in tensors.items()}:
        raise ValueError(
            f"{path}: the weights do not fit the declared network {spec.config} "
            f"({spec.n_members} member(s))"
        )
    for prefix, model in zip(prefixes, members, strict=True):
        own = {k.removeprefix(prefix): v for k, v in tensors.items() if k.startswith(prefix)}
        model.load_state_dict(own)
    return HealthEstimator(members, spec)


def _member_prefixes(spec: HealthSpec) -> list[str]:
    """The tensor-name prefix of each member in the file: none for a single network."""
    return [""] if spec.n_members == 1 else [f"member{i}." for i in range(spec.n_members)]


__all__ = [
    "FORMAT_NAME",
    "HealthEstimate",
    "HealthEstimator",
    "HealthSpec",
    "health_ensemble",
    "load_health_estimator",
    "mean_of_members",
    "save_health_estimator",
    "untrained_estimator",
]
