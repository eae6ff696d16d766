"""A trained health estimator: the network with the facts it needs to run on an environment
(channels, filter, scaling), streaming period by period, and its file.

The file is one ``.safetensors`` with the weights and, in its string metadata, the
:class:`HealthSpec`'s JSON and a SHA-256 digest of that JSON and every tensor
(:func:`predictors.estimator_file.digest`), written atomically and loaded without pickle.
"""

from __future__ import annotations

import dataclasses
import json
import os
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
FORMAT_VERSION = 1
_META_KEY = "scara_pdm_health"
_DIGEST_KEY = "sha256"


@dataclass(frozen=True)
class HealthSpec:
    """What a health estimator was trained on: the network's config, the scaling of its
    inputs (``mean``, ``std`` per input of :func:`predictors.health.inputs.input_names`), the
    filtered channels' names, the anti-pulse filter's block length, the decision period [s],
    the sensor mode, the raw channels whose block jitter it reads, the self-calibration's
    ``reference_steps`` (None: none), whether it reads the commanded joint velocity
    (``command``: the last four channels), its hyper-parameters and free-form facts."""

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

    def __post_init__(self) -> None:
        c = self.config.n_inputs
        names = input_names(self.channel_names, self.reference_steps)
        if not (len(self.mean) == len(self.std) == len(names) == c):
            raise ValueError(
                f"mean, std and the inputs {names} must each have n_inputs={c} entries, got "
                f"{len(self.mean)}, {len(self.std)}, {len(names)}"
            )
        if any(not s > 0 for s in self.std):
            raise ValueError(f"std must be > 0 for every channel, got {self.std}")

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
        if version != FORMAT_VERSION:
            raise ValueError(f"format version {version}, this code reads {FORMAT_VERSION}")
        d["config"] = HealthConfig.from_dict(d["config"])
        for k in ("mean", "std", "channel_names", "jitter"):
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


class HealthEstimator:
    """A :class:`HealthNet` with its :class:`HealthSpec`, in eval mode on the CPU."""

    def __init__(self, model: HealthNet, spec: HealthSpec) -> None:
        if model.config != spec.config:
            raise ValueError("the model's config differs from the spec's")
        self.model = model.eval()
        self.spec = spec
        self._numpy = NumpyHealthStep(model) if spec.config.inner == "pool" else None
        self._mean = np.asarray(spec.mean, np.float32)
        self._inv_std = (1.0 / np.asarray(spec.std, np.float32)).astype(np.float32)

    def scale(self, x: np.ndarray) -> np.ndarray:
        """Filtered samples (..., channels) in the network's units."""
        return (np.asarray(x, np.float32) - self._mean) * self._inv_std

    def init_state(self) -> Any:
        """The state at the start of an episode: the outer layer's (None: zeros) and the
        self-calibration's references."""
        k = self.spec.reference_steps
        return (None, None if k is None else ReferenceLevels(k))

    @torch.no_grad()
    def step(
        self, x: np.ndarray, speed: float, stop: bool, state: Any
    ) -> tuple[HealthEstimate, Any]:
        """One period: its filtered samples ``x`` (samples, channels), speed setting and
        whether the robot is in a maintenance stop; ``state`` from :meth:`init_state` or the
        last step. A pooled inner encoder runs in numpy
        (:class:`~predictors.health.streaming.NumpyHealthStep`), a recurrent one in torch. A stop ends the life: the estimate is the fresh state's and the state
        returned is the start of the next life."""
        rnn_state, levels = self.init_state() if state is None else state
        inputs = period_inputs(x, float(speed), bool(stop), levels)
        if self._numpy is not None:  # the pooled encoder: numpy, a fraction of torch's cost
            if stop:
                fresh = self._numpy.head(np.zeros(self.spec.config.outer_hidden, np.float32))
                return HealthEstimate(**fresh), (None, levels)
            out, rnn_state = self._numpy.step(self.scale(inputs), float(speed), rnn_state)
            return HealthEstimate(**out), (rnn_state, levels)
        if stop:
            h = torch.zeros(self.spec.config.outer_hidden)
            return HealthEstimate(**_estimate(self.model.head_outputs(h))), (None, levels)
        z = torch.from_numpy(self.scale(inputs))[None]
        summary = self.model.summarise(z, torch.tensor([float(speed)]))
        h, rnn_state = self.model.outer(summary[None], rnn_state)
        estimate = HealthEstimate(**_estimate(self.model.head_outputs(h[0, 0])))
        return estimate, (rnn_state, levels)

    @torch.no_grad()
    def predict(self, ds: HealthDataset) -> dict[str, np.ndarray]:
        """Estimates for every period of ``ds``, each life from its start (as streaming
        gives them); stop periods get the fresh state's. Arrays (P, 4) and (P, 4, 2)."""
        p = ds.n_periods
        result = {
            "wear": np.zeros((p, 4), np.float32),
            "rul_s": np.zeros((p, 4), np.float32),
            "rul_s_interval": np.zeros((p, 4, 2), np.float32),
            "obstruction_probs": np.zeros((p, 4), np.float32),
        }
        fresh = _estimate(self.model.head_outputs(torch.zeros(self.spec.config.outer_hidden)))
        for k, v in fresh.items():
            result[k][ds.stop] = v
        life = ds.life
        z = self.scale(
            recorded_inputs(ds.x, ds.speed, ds.stop, ds.episode, self.spec.reference_steps)
        )
        for lid in np.unique(life[life >= 0]):
            idx = np.flatnonzero(life == lid)
            out, _ = self.model(
                torch.from_numpy(z[idx])[None], torch.from_numpy(ds.speed[idx])[None]
            )
            for k, v in _estimate(out, 0).items():
                result[k][idx] = v
        return result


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

    tensors = {k: v.detach().cpu().contiguous() for k, v in estimator.model.state_dict().items()}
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
    model = HealthNet(spec.config)
    expected = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    if expected != {k: tuple(v.shape) for k, v in tensors.items()}:
        raise ValueError(f"{path}: the weights do not fit the declared network {spec.config}")
    model.load_state_dict(tensors)
    return HealthEstimator(model, spec)


__all__ = [
    "FORMAT_NAME",
    "HealthEstimate",
    "HealthEstimator",
    "HealthSpec",
    "load_health_estimator",
    "save_health_estimator",
    "untrained_estimator",
]
