"""A trained estimator, ready for inference on *filtered* samples (the anti-pulse filter with
``filter_n`` is applied upstream, as in the data sets).

``predict``/``predict_proba`` take windows (of a recording normalised by
``spec.normalise_recording`` where the spec has a normalisation per recording);
``init_state``/``step`` stream sample by sample, normalising as they go:
causal models (RNN, LSTM read at the last step) carry their hidden state, so streaming a
sequence in chunks equals running it at once; a BiLSTM or a ``last_mean`` readout re-runs on
the last ``window`` samples for each new one.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from predictors.estimator_spec import EstimatorSpec
from predictors.models import RecurrentEstimator
from predictors.scaling import RecordingState
from predictors.streaming import StreamingNetwork
from predictors.training import predict_batches


@dataclass
class StreamState:
    """What :meth:`Estimator.step` carries: the recurrent state
    (:class:`~predictors.streaming.StreamingNetwork`'s) and the last scaled sample (causal
    models), or the last ``window - 1`` scaled samples (models that are not causal), and the
    number of samples seen."""

    hidden: np.ndarray | None = None
    buffer: np.ndarray | None = None
    n_seen: int = 0
    recording: RecordingState | None = None  # the normalisation per recording's running sums


class EstimatorFacts:
    """What an estimator is, read from its ``spec`` (:class:`Estimator` and the seed
    ensemble of :mod:`predictors.ensemble` share it)."""

    spec: EstimatorSpec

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


class Estimator(EstimatorFacts):
    """A trained Eq. 4 network with its scaling, window and names, ready for inference."""

    def __init__(self, model: RecurrentEstimator, spec: EstimatorSpec) -> None:
        if model.config != spec.model:
            raise ValueError("the network's architecture disagrees with the spec's")
        self.model = model.eval()
        self.spec = spec
        self.device = next(model.parameters()).device
        # Causal models stream in numpy, on a copy of the weights as they are now.
        self._streaming = StreamingNetwork(model) if spec.model.causal else None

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
        recording = state.recording
        norm = self.spec.recording_norm
        if norm is not None:
            s, recording = norm.step(s, recording or norm.init_state())
        z = self.spec.scaling.apply(s)
        if self.spec.model.causal:
            previous = state.buffer[-1] if state.buffer is not None else None
            raw, hidden = self._streaming.run(z, state.hidden, previous)
            return self._outputs(raw), StreamState(
                hidden=hidden,
                buffer=z[-1:].copy(),
                n_seen=state.n_seen + s.shape[0],
                recording=recording,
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
        return self._outputs(raw), StreamState(
            buffer=new_buffer, n_seen=state.n_seen + s.shape[0], recording=recording
        )

    # -- files -----------------------------------------------------------------------------
    def save(self, path: str | os.PathLike) -> Path:
        """Write the estimator file atomically
        (:func:`~predictors.estimator_file.save_estimator`)."""
        from predictors.estimator_file import save_estimator  # the file module builds on this one

        return save_estimator(path, self)
