"""What a saved estimator holds besides its weights: the architecture, hyper-parameters,
scaling, filter, window, channel and label names, as the canonical JSON that an estimator
file's metadata carries and that is validated when read back."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

from predictors.datasets.container import package_version
from predictors.filters import JITTER_SUFFIX
from predictors.hyperparams import HyperParams
from predictors.models import ModelConfig, validate_layer
from predictors.scaling import Scaling

#: The ``format`` value every estimator file carries.
FORMAT_NAME = "scara-pdm-estimator"
#: The layout version this code writes and reads.
FORMAT_VERSION = 1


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
    ``channel_names``.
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

    def __post_init__(self) -> None:
        c = len(self.channel_names)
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

    @property
    def task(self) -> str:
        """``"classification"`` or ``"regression"``."""
        return self.model.task

    @property
    def window(self) -> int:
        """Training window length [samples]."""
        return self.hyperparams.window

    def to_json(self) -> str:
        """The canonical JSON stored in the file's metadata."""
        payload = {
            "format": FORMAT_NAME,
            "format_version": FORMAT_VERSION,
            "task": self.task,
            "architecture": self.model.to_dict(),
            "hyperparameters": self.hyperparams.to_dict(),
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
        if d.get("format_version") != FORMAT_VERSION:
            raise ValueError(
                f"estimator format_version {d.get('format_version')!r} is not supported "
                f"(this code reads version {FORMAT_VERSION})"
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
            )
        except (KeyError, TypeError) as err:
            raise ValueError(f"estimator metadata is incomplete or malformed: {err!r}") from err
