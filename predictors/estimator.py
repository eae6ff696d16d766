"""Saved state estimators: one ``.safetensors`` file with the weights and everything needed to
use them (filter, window, scaling, channel and label names), loaded without pickle.

The file's string metadata holds ``"scara_pdm"``: JSON of the :class:`EstimatorSpec`, and
``"sha256"``: a digest of that JSON and every tensor's bytes, so that a tampered or truncated
file is refused instead of giving silently wrong predictions.

An :class:`Estimator` works on *filtered* samples (the anti-pulse filter with ``filter_n``
is applied upstream, as in the data sets). ``predict``/``predict_proba`` take windows;
``init_state``/``step`` stream sample by sample: causal models (RNN, LSTM read at the last
step) carry their hidden state, so streaming a sequence in chunks equals running it at once;
a BiLSTM or a ``last_mean`` readout re-runs on the last ``window`` samples for each new one.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from predictors.datasets import CurrentDataset, make_windows, run_ids, window_ends
from predictors.datasets.atomic import atomic_write
from predictors.datasets.container import package_version
from predictors.filters import JITTER_SUFFIX
from predictors.models import (
    LAYER_TYPES,
    ModelConfig,
    RecurrentEstimator,
    build_model,
    validate_layer,
    validate_task,
)
from predictors.streaming import StreamingNetwork
from predictors.training import (
    EpochCallback,
    TrainConfig,
    TrainResult,
    predict_batches,
    resolve_device,
    train_model,
)

#: The ``format`` value every estimator file carries.
FORMAT_NAME = "scara-pdm-estimator"
#: The layout version this code writes and reads.
FORMAT_VERSION = 1
_META_KEY = "scara_pdm"
_DIGEST_KEY = "sha256"

#: Window targets per task, as :func:`predictors.datasets.make_windows` names them.
TASK_TARGET: dict[str, str] = {"classification": "label", "regression": "next"}


# --------------------------------------------------------------------------------------
# Hyper-parameters: one point of the search space (model and training together)
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class HyperParams:
    """The study's tuned quantities: learning rate [1/step], sizes and counts, window [samples],
    and the network's readout (:data:`predictors.models.READOUTS`) and input changes."""

    learning_rate: float = 1e-3
    hidden_size: int = 256
    num_layers: int = 1
    dropout: float = 0.2
    batch_size: int = 64
    epochs: int = 40
    optimizer: str = "adam"
    window: int = 20
    readout: str = "last"
    input_diff: bool = False

    def __post_init__(self) -> None:
        if (
            isinstance(self.window, bool)
            or not isinstance(self.window, int)
            or not (1 <= self.window <= 100_000)
        ):
            raise ValueError(f"window must be an integer in 1..100000, got {self.window!r}")
        self.train_config()  # validates learning rate, batch size, epochs, optimiser
        ModelConfig(
            hidden_size=self.hidden_size,
            num_layers=self.num_layers,
            dropout=self.dropout,
            readout=self.readout,
            input_diff=self.input_diff,
        )

    def train_config(self, **overrides: Any) -> TrainConfig:
        """The :class:`TrainConfig` of these values (``overrides`` for the rest)."""
        return TrainConfig(
            learning_rate=float(self.learning_rate),
            batch_size=self.batch_size,
            epochs=self.epochs,
            optimizer=self.optimizer,
            **overrides,
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> HyperParams:
        """Inverse of :meth:`to_dict`; unknown keys raise ValueError."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown hyper-parameter keys {unknown}; known: {sorted(known)}")
        return cls(**data)


# --------------------------------------------------------------------------------------
# Scaling and windows over one or several data sets
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Scaling:
    """Per-channel affine scaling ``(x - mean) / std`` in the currents' unit (A)."""

    mean: tuple[float, ...]
    std: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.mean) != len(self.std) or not self.mean:
            raise ValueError("scaling mean and std must have the same length >= 1")
        if not all(math.isfinite(v) for v in (*self.mean, *self.std)) or min(self.std) <= 0:
            raise ValueError("scaling mean must be finite and std finite and > 0")

    @classmethod
    def fit(cls, x: np.ndarray) -> Scaling:
        """Mean and standard deviation per channel of ``x`` (T, C); a constant channel gets 1."""
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[0] < 1:
            raise ValueError(f"x must have shape (T, C) with T >= 1, got {x.shape}")
        std = x.std(axis=0)
        std = np.where(std > 1e-9 * np.maximum(1.0, np.abs(x.mean(axis=0))), std, 1.0)
        return cls(tuple(float(v) for v in x.mean(axis=0)), tuple(float(v) for v in std))

    def apply(self, x: np.ndarray) -> np.ndarray:
        """Scaled copy of ``x`` (..., C) as float32."""
        mean = np.asarray(self.mean, dtype=np.float32)
        std = np.asarray(self.std, dtype=np.float32)
        return ((np.asarray(x, dtype=np.float32) - mean) / std).astype(np.float32)

    def invert(self, z: np.ndarray) -> np.ndarray:
        """Back to the currents' unit."""
        mean = np.asarray(self.mean, dtype=np.float32)
        std = np.asarray(self.std, dtype=np.float32)
        return (np.asarray(z, dtype=np.float32) * std + mean).astype(np.float32)


def _as_list(datasets: CurrentDataset | Sequence[CurrentDataset]) -> list[CurrentDataset]:
    items = [datasets] if isinstance(datasets, CurrentDataset) else list(datasets)
    if not items:
        raise ValueError("datasets must hold at least one CurrentDataset")
    first = items[0]
    for ds in items[1:]:
        if tuple(ds.channel_names) != tuple(first.channel_names):
            raise ValueError(
                f"datasets disagree on channel names: {ds.channel_names} vs {first.channel_names}"
            )
        if tuple(ds.label_names) != tuple(first.label_names):
            raise ValueError(
                f"datasets disagree on label names: {ds.label_names} vs {first.label_names}"
            )
    return items


def fit_scaling(datasets: CurrentDataset | Sequence[CurrentDataset]) -> Scaling:
    """Per-channel scaling from the training rows (split 0) of the data sets."""
    rows = [ds.x[ds.split == 0] for ds in _as_list(datasets)]
    x = np.concatenate(rows)
    if x.shape[0] < 2:
        raise ValueError("the data sets have fewer than 2 training rows to fit a scaling on")
    return Scaling.fit(x)


def build_windows(
    datasets: CurrentDataset | Sequence[CurrentDataset],
    window: int,
    task: str,
    split: int,
    *,
    max_windows: int | None = None,
    return_keys: bool = False,
) -> tuple[np.ndarray, ...]:
    """Unscaled windows ``X`` (N, window, C), targets and a group id per window (one per run
    of equal segment and split, distinct across data sets), over one split of all data sets.

    ``max_windows`` keeps an evenly spaced subset (time order preserved) when there are more.
    ``return_keys`` adds a fourth array: a key per window naming its target sample
    (data set index and row), the same for any window length, so that models with different
    windows can be scored on the same targets.
    """
    task = validate_task(task)
    target = TASK_TARGET[task]
    horizon = 1 if target == "next" else 0
    xs, ys, gs, ks = [], [], [], []
    offset = 0
    for i, ds in enumerate(_as_list(datasets)):
        X, y = make_windows(ds, window, target=target, split=split)
        runs = run_ids(ds.segment, ds.split)
        ends = window_ends(runs, window, horizon)
        ends = ends[ds.split[ends] == split]
        if ends.size != X.shape[0]:
            raise RuntimeError("window bookkeeping disagrees with make_windows")
        xs.append(X)
        ys.append(y)
        gs.append(runs[ends] + offset)
        ks.append((np.int64(i) << 40) + ends.astype(np.int64))
        offset += int(runs.max()) + 1 if runs.size else 0
    X = np.concatenate(xs)
    y = np.concatenate(ys)
    g = np.concatenate(gs)
    k = np.concatenate(ks)
    if max_windows is not None and X.shape[0] > max_windows:
        if max_windows < 1:
            raise ValueError(f"max_windows must be >= 1, got {max_windows}")
        keep = np.unique(np.linspace(0, X.shape[0] - 1, max_windows).round().astype(np.int64))
        X, y, g, k = X[keep], y[keep], g[keep], k[keep]
    return (X, y, g, k) if return_keys else (X, y, g)


def overlap_gap(groups: np.ndarray, keys: np.ndarray, window: int) -> int:
    """Windows to drop between training and validation so that no two overlap in time.

    Windows ``window`` rows long overlap up to ``window - 1`` rows apart; after an even
    subsample (``max_windows``) consecutive windows of a group lie ``step`` rows apart, so
    ``ceil((window - 1) / step)`` windows cover that distance.
    """
    same = np.diff(groups) == 0
    steps = np.diff(keys)[same]
    step = max(1, int(np.min(steps))) if steps.size else 1
    return math.ceil((window - 1) / step)


def _dataset_facts(
    ds: CurrentDataset,
) -> tuple[int | None, str | None, int | None, tuple[str, ...]]:
    """Filter block length, sensor mode, self-calibration reference steps and the channels
    whose jitter follows the averaged ones, of a data set."""
    meta = ds.meta or {}
    filt = meta.get("filter")
    n = filt.get("n") if isinstance(filt, dict) else meta.get("filter_n")
    jitter = tuple(str(c) for c in filt.get("jitter") or ()) if isinstance(filt, dict) else ()
    env = meta.get("env_config") if isinstance(meta.get("env_config"), dict) else {}
    mode = env.get("sensor_mode", meta.get("sensor_mode"))
    calibration = meta.get("self_calibration")
    steps = calibration.get("reference_steps") if isinstance(calibration, dict) else None
    return (
        int(n) if isinstance(n, int | np.integer) else None,
        str(mode) if mode is not None else None,
        int(steps) if isinstance(steps, int | np.integer) else None,
        jitter,
    )


# --------------------------------------------------------------------------------------
# The estimator and its file
# --------------------------------------------------------------------------------------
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


@dataclass
class StreamState:
    """What :meth:`Estimator.step` carries: the recurrent state
    (:class:`~predictors.streaming.StreamingNetwork`'s) and the last scaled sample (causal
    models), or the last ``window - 1`` scaled samples (models that are not causal), and the
    number of samples seen."""

    hidden: np.ndarray | None = None
    buffer: np.ndarray | None = None
    n_seen: int = 0


def _digest(meta_json: str, tensors: dict[str, torch.Tensor]) -> str:
    h = hashlib.sha256(meta_json.encode("utf-8"))
    for name in sorted(tensors):
        t = tensors[name].detach().cpu().contiguous()
        h.update(name.encode("utf-8"))
        h.update(str(tuple(t.shape)).encode("ascii"))
        h.update(t.numpy().tobytes())
    return h.hexdigest()


class Estimator:
    """A trained Eq. 4 network with its scaling, window and names, ready for inference."""

    def __init__(self, model: RecurrentEstimator, spec: EstimatorSpec) -> None:
        if model.config != spec.model:
            raise ValueError("the network's architecture disagrees with the spec's")
        self.model = model.eval()
        self.spec = spec
        self.device = next(model.parameters()).device
        # Causal models stream in numpy, on a copy of the weights as they are now.
        self._streaming = StreamingNetwork(model) if spec.model.causal else None

    # -- facts ------------------------------------------------------------------------
    @property
    def task(self) -> str:
        """``"classification"`` or ``"regression"``."""
        return self.spec.task

    @property
    def layer(self) -> str:
        """``"rnn"``, ``"lstm"`` or ``"bilstm"``."""
        return self.spec.model.layer

    @property
    def window(self) -> int:
        """Training window length [samples]."""
        return self.spec.window

    @property
    def channel_names(self) -> tuple[str, ...]:
        """Input channel names, in column order."""
        return self.spec.channel_names

    @property
    def label_names(self) -> tuple[str, ...]:
        """State names, in output order."""
        return self.spec.label_names

    # -- batch inference ---------------------------------------------------------------
    def _windows(self, windows: np.ndarray) -> np.ndarray:
        w = np.asarray(windows)
        if w.ndim == 2:
            w = w[None]
        c = len(self.channel_names)
        if w.ndim != 3 or w.shape[2] != c or w.shape[1] < 1:
            raise ValueError(
                f"windows must have shape (N, T, {c}) or (T, {c}) with T >= 1, got "
                f"{np.shape(windows)}"
            )
        if not np.all(np.isfinite(w)):
            raise ValueError("windows must be finite (no NaN or inf)")
        return self.spec.scaling.apply(w)

    def _outputs(self, raw: np.ndarray) -> np.ndarray:
        if self.task == "classification":
            e = np.exp(raw - raw.max(axis=-1, keepdims=True))
            return (e / e.sum(axis=-1, keepdims=True)).astype(np.float32, copy=False)
        return self.spec.scaling.invert(raw)

    def predict_proba(self, windows: np.ndarray) -> np.ndarray:
        """State probabilities (N, K) for filtered windows (N, T, C) [A]."""
        if self.task != "classification":
            raise ValueError("predict_proba needs a classification estimator")
        return self._outputs(predict_batches(self.model, self._windows(windows)))

    def predict(self, windows: np.ndarray) -> np.ndarray:
        """State indices (N,) for a classifier; next filtered sample (N, C) [A] for a regressor."""
        raw = predict_batches(self.model, self._windows(windows))
        if self.task == "classification":
            return raw.argmax(axis=1).astype(np.int64)
        return self._outputs(raw)

    # -- streaming -----------------------------------------------------------------------
    def init_state(self) -> StreamState:
        """The state before the first sample."""
        return StreamState()

    def step(self, samples: np.ndarray, state: StreamState) -> tuple[np.ndarray, StreamState]:
        """Outputs after each of the filtered ``samples`` (n, C) [A], and the state after them.

        Outputs are probabilities (n, K) for a classifier and next-sample predictions (n, C) [A]
        for a regressor. ``state`` is not modified.
        """
        if not isinstance(state, StreamState):
            raise ValueError(f"state must come from init_state() or step(), got {type(state)}")
        s = np.asarray(samples)
        c = len(self.channel_names)
        if s.ndim != 2 or s.shape[1] != c:
            raise ValueError(f"samples must have shape (n, {c}), got {s.shape}")
        k = self.spec.model.n_outputs
        if s.shape[0] == 0:
            return np.zeros((0, k), dtype=np.float32), state
        if not np.all(np.isfinite(s)):
            raise ValueError("samples must be finite (no NaN or inf)")
        z = self.spec.scaling.apply(s)
        if self.spec.model.causal:
            previous = state.buffer[-1] if state.buffer is not None else None
            raw, hidden = self._streaming.run(z, state.hidden, previous)
            return self._outputs(raw), StreamState(
                hidden=hidden, buffer=z[-1:].copy(), n_seen=state.n_seen + s.shape[0]
            )
        # Not causal (BiLSTM, mean readout): each output comes from the last `window` samples.
        w = self.window
        prev = state.buffer if state.buffer is not None else np.zeros((0, c), np.float32)
        full = np.concatenate([prev, z])
        start = prev.shape[0]
        raws = []
        if full.shape[0] - start > 0:
            # Windows shorter than `window` (the first samples of a stream) run one by one.
            for end in range(start, min(full.shape[0], w - 1)):
                raws.append(predict_batches(self.model, full[None, : end + 1]))
            first_full = max(start, w - 1)
            if full.shape[0] > first_full:
                view = np.lib.stride_tricks.sliding_window_view(full, w, axis=0)
                wins = view[first_full - w + 1 :].transpose(0, 2, 1)
                raws.append(predict_batches(self.model, np.ascontiguousarray(wins)))
        raw = np.concatenate(raws)
        new_buffer = full[-(w - 1) :].copy() if w > 1 else np.zeros((0, c), np.float32)
        return self._outputs(raw), StreamState(buffer=new_buffer, n_seen=state.n_seen + s.shape[0])

    # -- files -----------------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> Path:
        """Write the estimator file atomically (see :func:`save_estimator`)."""
        return save_estimator(path, self)


def save_estimator(path: str | os.PathLike, estimator: Estimator) -> Path:
    """Write ``estimator`` to one ``.safetensors`` file; a temporary file is renamed onto
    ``path`` only once complete."""
    from safetensors.torch import save

    path = Path(path)
    tensors = {k: v.detach().cpu().contiguous() for k, v in estimator.model.state_dict().items()}
    meta_json = estimator.spec.to_json()
    blob = save(tensors, metadata={_META_KEY: meta_json, _DIGEST_KEY: _digest(meta_json, tensors)})
    with atomic_write(path) as handle:
        handle.write(blob)
    return path


def load_estimator(
    path: str | os.PathLike,
    *,
    layer: str | None = None,
    task: str | None = None,
    device: str = "cpu",
) -> Estimator:
    """Load and verify an estimator file; no pickled code is executed.

    ``layer``/``task``, when given, must match the file's. Raises FileNotFoundError for a
    missing file and ValueError for a corrupt or tampered file, another format or version, or
    a mismatch of architecture.
    """
    from safetensors import SafetensorError
    from safetensors.torch import load

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"estimator file not found: {path}")
    data = path.read_bytes()
    try:
        tensors = load(data)
        header_len = int.from_bytes(data[:8], "little")
        header = json.loads(data[8 : 8 + header_len])
    except (SafetensorError, ValueError, OverflowError, json.JSONDecodeError) as err:
        raise ValueError(f"{path} is not a readable safetensors file (corrupt?): {err}") from err
    meta = header.get("__metadata__") or {}
    if _META_KEY not in meta:
        raise ValueError(f"{path} is not a {FORMAT_NAME} file (no '{_META_KEY}' metadata)")
    try:
        spec = EstimatorSpec.from_json(meta[_META_KEY])
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from err
    if meta.get(_DIGEST_KEY) != _digest(meta[_META_KEY], tensors):
        raise ValueError(f"{path} fails its integrity check (sha256): the file was altered")
    if layer is not None and validate_layer(layer) != spec.model.layer:
        raise ValueError(f"{path} holds a {spec.model.layer!r} estimator, not {layer!r}")
    if task is not None and validate_task(task) != spec.task:
        raise ValueError(f"{path} holds a {spec.task!r} estimator, not {task!r}")
    model = build_model(spec.model)
    expected = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    found = {k: tuple(v.shape) for k, v in tensors.items()}
    if expected != found:
        missing = sorted(set(expected) - set(found))
        extra = sorted(set(found) - set(expected))
        wrong = sorted(k for k in set(expected) & set(found) if expected[k] != found[k])
        raise ValueError(
            f"{path}: weights do not fit the declared {spec.model.layer!r} architecture "
            f"(missing {missing}, unexpected {extra}, wrong shape {wrong})"
        )
    model.load_state_dict(tensors)
    return Estimator(model.to(resolve_device(device)), spec)


def check_estimator_file(
    path: str | os.PathLike, *, layer: str | None = None, task: str | None = None
) -> EstimatorSpec:
    """Refuse a bad estimator file before any work starts: every check of
    :func:`load_estimator` (format, metadata, digest, the weights against the declared
    architecture, ``layer``/``task`` when given), at the cost of loading a small network.
    Returns the file's spec; raises FileNotFoundError or a ValueError naming the file."""
    return load_estimator(path, layer=layer, task=task).spec


# --------------------------------------------------------------------------------------
# Fitting: data sets -> trained estimator
# --------------------------------------------------------------------------------------
@dataclass
class FitResult:
    """A fitted estimator and its training record."""

    estimator: Estimator
    train: TrainResult


def fit_estimator(
    datasets: CurrentDataset | Sequence[CurrentDataset],
    layer: str,
    task: str,
    hyperparams: HyperParams,
    *,
    seed: int = 0,
    max_windows: int | None = None,
    train_overrides: dict[str, Any] | None = None,
    residual: bool = False,
    callback: EpochCallback | None = None,
    progress: bool = False,
    desc: str | None = None,
) -> FitResult:
    """Train an estimator on the training part (split 0) of ``datasets``.

    The validation split is the chronological tail of each training segment; scaling comes
    from the training rows. ``max_windows`` subsamples the training windows evenly.
    """
    layer = validate_layer(layer)
    task = validate_task(task)
    items = _as_list(datasets)
    if task == "classification" and any(ds.y is None for ds in items):
        raise ValueError("task='classification' needs labelled data sets (y is None)")
    scaling = fit_scaling(items)
    X, y, groups, keys = build_windows(
        items, hyperparams.window, task, 0, max_windows=max_windows, return_keys=True
    )
    if X.shape[0] < 4:
        raise ValueError(
            f"only {X.shape[0]} training windows of length {hyperparams.window}: too few"
        )
    Xs = scaling.apply(X)
    ys = y if task == "classification" else scaling.apply(y)
    first = items[0]
    n_ch = first.n_channels
    model_cfg = ModelConfig(
        layer=layer,
        task=task,
        n_inputs=n_ch,
        n_outputs=len(first.label_names) if task == "classification" else n_ch,
        hidden_size=hyperparams.hidden_size,
        num_layers=hyperparams.num_layers,
        dropout=hyperparams.dropout,
        residual=residual,
        readout=hyperparams.readout,
        input_diff=hyperparams.input_diff,
    )
    train_cfg = hyperparams.train_config(seed=seed, **(train_overrides or {}))
    result = train_model(
        model_cfg,
        Xs,
        ys,
        train_cfg,
        groups=groups,
        gap=overlap_gap(groups, keys, X.shape[1]),
        callback=callback,
        progress=progress,
        desc=desc or f"{layer} {task}",
    )
    filter_n, sensor_mode, reference_steps, jitter = _dataset_facts(first)
    spec = EstimatorSpec(
        model=model_cfg,
        hyperparams=hyperparams,
        scaling=scaling,
        channel_names=tuple(first.channel_names),
        label_names=tuple(first.label_names),
        sample_rate_hz=float(first.sample_rate_hz),
        filter_n=filter_n,
        sensor_mode=sensor_mode,
        reference_steps=reference_steps,
        jitter=jitter,
        info={
            "seed": seed,
            "best_epoch": result.best_epoch,
            "epochs_trained": result.epochs_trained,
            "best_val_loss": result.best_val_loss if math.isfinite(result.best_val_loss) else None,
            "n_train_windows": int(X.shape[0]),
            "train_overrides": dict(train_overrides or {}),
            "source": (first.meta or {}).get("source"),
        },
    )
    return FitResult(Estimator(result.model, spec), result)


__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "LAYER_TYPES",
    "Estimator",
    "EstimatorSpec",
    "FitResult",
    "HyperParams",
    "Scaling",
    "StreamState",
    "build_windows",
    "check_estimator_file",
    "fit_estimator",
    "fit_scaling",
    "load_estimator",
    "save_estimator",
]
