"""What a saved estimator holds besides its weights: the architecture, hyper-parameters,
scaling, filter, window, channel and label names, as the canonical JSON that an estimator
file's metadata carries and that is validated when read back.

Version 2 of the layout adds the normalisation per recording and the seeds of an ensemble
(several networks of one architecture in one file); a version-1 file reads back as the plain,
single model it was."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from predictors.datasets.container import package_version
from predictors.filters import JITTER_SUFFIX
from predictors.hyperparams import HyperParams
from predictors.models import ModelConfig, validate_layer
from predictors.scaling import RecordingNorm, Scaling

#: The ``format`` value every estimator file carries.
FORMAT_NAME = "scara-pdm-estimator"
#: The newest layout version this code writes (a plain, single model is written as version 1).
FORMAT_VERSION = 2
#: The layout versions this code reads (1: before recording normalisation and ensembles).
READ_VERSIONS: tuple[int, ...] = (1, 2)
#: Architecture and hyper-parameter keys that version 2 added (the front-end's sizes).
_V2_MODEL_KEYS: tuple[str, ...] = ("front_channels", "front_kernel", "front_stride", "front_layers")


@dataclass(frozen=True)
class EstimatorSpec:
    """Everything besides the weights that a saved estimator needs.

    ``filter_n`` is the anti-pulse block length applied to the raw samples upstream (None for
    a log used as recorded); ``window`` [samples] the training window; ``sample_rate_hz`` the
    rate of the filtered samples [Hz]. ``reference_steps``, when set, says the inputs are
    self-calibrated (:func:`predictors.reference.self_calibrate` with that many reference
    periods): each channel over its level after the robot's last maintenance. ``jitter`` names
    the raw channels whose :func:`predictors.filters.block_jitter` follows the averaged
    channels (:func:`predictors.filters.estimator_inputs`), as ``<name>_jitter`` at the end of
    ``channel_names``. ``recording_norm`` is the normalisation per recording applied to
    the samples before the scaling (None when ``hyperparams.recording_norm`` is ``"none"``);
    ``ensemble_seeds`` the training seeds of an ensemble's members (empty: one network).
    """

    model: ModelConfig
    hyperparams: HyperParams
    scaling: Scaling
    channel_names: tuple[str, ...]
    label_names: tuple[str, ...]
    sample_rate_hz: float
    filter_n: int | None = None
    sensor_mode: str | None = None
    info: dict[str, Any] = field(default_factory=dict)
    reference_steps: int | None = None
    jitter: tuple[str, ...] = ()
    recording_norm: RecordingNorm | None = None
    ensemble_seeds: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        c = len(self.channel_names)
        self._check_recording_norm(c)
        seeds = tuple(self.ensemble_seeds)
        if len(seeds) == 1 or any(
            isinstance(s, bool) or not isinstance(s, int) or s < 0 for s in seeds
        ):
            raise ValueError(
                f"ensemble_seeds must be empty or two or more integers >= 0, got {seeds!r}"
            )
        object.__setattr__(self, "ensemble_seeds", seeds)
        object.__setattr__(self, "jitter", tuple(str(j) for j in self.jitter))
        if self.jitter:
            base = self.channel_names[: c - len(self.jitter)]
            named = tuple(f"{j}{JITTER_SUFFIX}" for j in self.jitter)
            if (
                self.filter_n is None
                or not set(self.jitter) <= set(base)
                or (self.channel_names[len(base) :] != named)
            ):
                raise ValueError(
                    "jitter channels need a filter (filter_n) and must be raw channels whose "
                    f"'<name>{JITTER_SUFFIX}' columns end channel_names; got jitter="
                    f"{list(self.jitter)}, filter_n={self.filter_n}, channels "
                    f"{list(self.channel_names)}"
                )
        if self.model.n_inputs != c or len(self.scaling.mean) != c:
            raise ValueError(
                f"model inputs ({self.model.n_inputs}), scaling ({len(self.scaling.mean)}) and "
                f"channel names ({c}) must agree"
            )
        if self.model.task == "classification" and self.model.n_outputs != len(self.label_names):
            raise ValueError(
                f"a classifier needs one output per label: {self.model.n_outputs} outputs, "
                f"{len(self.label_names)} labels"
            )
        if self.model.task == "regression" and self.model.n_outputs != c:
            raise ValueError("a regressor needs one output per channel")
        if not (isinstance(self.sample_rate_hz, int | float) and self.sample_rate_hz > 0):
            raise ValueError(f"sample_rate_hz must be > 0, got {self.sample_rate_hz!r}")
        if self.filter_n is not None and not 3 <= self.filter_n <= 14:
            raise ValueError(f"filter_n must be None or in 3..14, got {self.filter_n!r}")
        steps = self.reference_steps
        if steps is not None and (
            isinstance(steps, bool) or not isinstance(steps, int) or steps < 1
        ):
            raise ValueError(f"reference_steps must be None or an integer >= 1, got {steps!r}")

    def _check_recording_norm(self, n_channels: int) -> None:
        mode = self.hyperparams.recording_norm
        norm = self.recording_norm
        if (mode == "none") != (norm is None) or (norm is not None and norm.mode != mode):
            raise ValueError(
                f"recording_norm ({None if norm is None else norm.mode!r}) must be given exactly "
                f"when hyperparams.recording_norm ({mode!r}) is not 'none', with that mode"
            )
        if norm is not None and len(norm.population.mean) != n_channels:
            raise ValueError(
                f"recording_norm has {len(norm.population.mean)} channels, the spec {n_channels}"
            )

    def normalise_recording(self, x: np.ndarray) -> np.ndarray:
        """One whole recording's samples (T, C) [A], in time order, as the network's windows
        must be cut from them: through :attr:`recording_norm` when there is one, else as
        given (a copy as float32)."""
        if self.recording_norm is None:
            return np.asarray(x, dtype=np.float32).copy()
        return self.recording_norm.apply(x)

    @property
    def n_members(self) -> int:
        """Networks in the file: the ensemble's size, 1 for a single network."""
        return max(1, len(self.ensemble_seeds))

    @property
    def task(self) -> str:
        """``"classification"`` or ``"regression"``."""
        return self.model.task

    @property
    def window(self) -> int:
        """Training window length [samples]."""
        return self.hyperparams.window

    @property
    def format_version(self) -> int:
        """The layout its file is written in: 1 (readable by code that predates version 2)
        for a single network without a front-end or recording normalisation, else 2."""
        plain = (
            not self.model.front_end.enabled
            and self.recording_norm is None
            and not self.ensemble_seeds
        )
        return 1 if plain else FORMAT_VERSION

    def to_json(self) -> str:
        """The canonical JSON stored in the file's metadata (version 1 leaves out the keys
        that version 2 added, all at their defaults then)."""
        architecture = self.model.to_dict()
        hyperparameters = self.hyperparams.to_dict()
        version = self.format_version
        if version == 1:
            for key in _V2_MODEL_KEYS:
                architecture.pop(key)
            for key in (*_V2_MODEL_KEYS, "recording_norm"):
                hyperparameters.pop(key)
        payload = {
            "format": FORMAT_NAME,
            "format_version": version,
            "task": self.task,
            "architecture": architecture,
            "hyperparameters": hyperparameters,
            "filter_n": self.filter_n,
            "window": self.window,
            "scaling": {"mean": list(self.scaling.mean), "std": list(self.scaling.std)},
            "channel_names": list(self.channel_names),
            "label_names": list(self.label_names),
            "sample_rate_hz": float(self.sample_rate_hz),
            "sensor_mode": self.sensor_mode,
            "reference_steps": self.reference_steps,
            "jitter": list(self.jitter),
            "package_version": package_version(),
            "info": self.info,
        }
        if version > 1:
            norm = self.recording_norm
            payload["recording_norm"] = None if norm is None else norm.to_dict()
            payload["ensemble_seeds"] = list(self.ensemble_seeds)
        return json.dumps(payload, sort_keys=True, allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> EstimatorSpec:
        """Parse and validate the metadata JSON; any problem raises ValueError."""
        try:
            d = json.loads(text)
        except json.JSONDecodeError as err:
            raise ValueError(f"estimator metadata is not valid JSON: {err}") from err
        if not isinstance(d, dict) or d.get("format") != FORMAT_NAME:
            raise ValueError(f"not a {FORMAT_NAME} file (metadata 'format' is missing or other)")
        version = d.get("format_version")
        if isinstance(version, bool) or version not in READ_VERSIONS:
            raise ValueError(
                f"estimator format_version {version!r} is not supported "
                f"(this code reads versions {list(READ_VERSIONS)})"
            )
        if version == 1 and (
            {"recording_norm", "ensemble_seeds"} & set(d)
            or set(_V2_MODEL_KEYS) & set(d.get("architecture") or {})
        ):
            raise ValueError(
                "a format_version 1 file cannot hold a front-end, recording_norm or an ensemble"
            )
        try:
            arch = dict(d["architecture"])
            validate_layer(arch.get("layer"))
            model = ModelConfig.from_dict(arch)
            if d["task"] != model.task:
                raise ValueError(f"task {d['task']!r} disagrees with the architecture's")
            hp = HyperParams.from_dict(dict(d["hyperparameters"]))
            if d["window"] != hp.window:
                raise ValueError("window disagrees with the hyper-parameters'")
            scale = d["scaling"]
            return cls(
                model=model,
                hyperparams=hp,
                scaling=Scaling(tuple(map(float, scale["mean"])), tuple(map(float, scale["std"]))),
                channel_names=tuple(str(c) for c in d["channel_names"]),
                label_names=tuple(str(c) for c in d["label_names"]),
                sample_rate_hz=float(d["sample_rate_hz"]),
                filter_n=None if d["filter_n"] is None else int(d["filter_n"]),
                sensor_mode=None if d["sensor_mode"] is None else str(d["sensor_mode"]),
                info=dict(d.get("info") or {}),
                reference_steps=(
                    None if d.get("reference_steps") is None else int(d["reference_steps"])
                ),
                jitter=tuple(d.get("jitter") or ()),
                recording_norm=(
                    None
                    if d.get("recording_norm") is None
                    else RecordingNorm.from_dict(dict(d["recording_norm"]))
                ),
                ensemble_seeds=tuple(d.get("ensemble_seeds") or ()),
            )
        except (KeyError, TypeError) as err:
            raise ValueError(f"estimator metadata is incomplete or malformed: {err!r}") from err
