"""A causal estimator's network run sample by sample in numpy, with its state carried.

An estimator wrapper feeds one period's few filtered samples (20 at the study's rates) per
environment step. For so few samples through so small a network, torch spends its time in
per-operator dispatch, and between two simulation steps its code is out of the caches, so a
step of the torch network costs several times its arithmetic. The same recursion in numpy
costs about half as much there (``benchmarks/estimator_overhead.py``).

:class:`StreamingNetwork` copies the weights of a causal :class:`~predictors.models.RecurrentEstimator`
(an RNN or LSTM read at the last step, any number of layers, ``input_diff`` and ``residual``
included) and evaluates Eq. 4 at every sample: the recurrent layers (eval mode: no dropout),
PReLU, the linear head. Its output at sample ``t`` equals the torch network's output for the
window ``x[: t + 1]`` to float32 rounding.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import expit

from predictors.models import DIFF_GAIN, RecurrentEstimator


def _array(t) -> np.ndarray:
    return t.detach().cpu().numpy().astype(np.float32)


@dataclass(frozen=True, eq=False)
class CellWeights:
    """One recurrent layer as matrices that multiply row vectors: ``w_ih`` (inputs, G H),
    ``w_hh`` (H, G H) and ``bias`` (G H,), both biases summed; G = 4 gates for an LSTM, ordered
    input, forget, output, cell (the three sigmoid gates first), 1 for an RNN."""

    w_ih: np.ndarray
    w_hh: np.ndarray
    bias: np.ndarray


class StreamingNetwork:
    """Eq. 4 of a causal network, sample by sample, on scaled inputs (T, C).

    The state is one array (layers, 2, H) for an LSTM (``h`` then ``c``), (layers, 1, H) for an
    RNN; :meth:`run` takes the state after the previous samples (None: the start) and, with
    ``input_diff``, the previous scaled sample.
    """

    def __init__(self, model: RecurrentEstimator) -> None:
        config = model.config
        if not config.causal:
            raise ValueError(
                "StreamingNetwork needs a causal model (layer 'rnn' or 'lstm', readout 'last'), "
                f"got layer {config.layer!r}, readout {config.readout!r}"
            )
        self.config = config
        self.lstm = config.layer == "lstm"
        h = config.hidden_size
        # torch orders an LSTM's gates input, forget, cell, output; sigmoid gates go first here.
        order = np.r_[0 : 2 * h, 3 * h : 4 * h, 2 * h : 3 * h] if self.lstm else np.arange(h)
        layer = model.layer
        self.cells = tuple(
            CellWeights(
                w_ih=np.ascontiguousarray(_array(getattr(layer, f"weight_ih_l{k}"))[order].T),
                w_hh=np.ascontiguousarray(_array(getattr(layer, f"weight_hh_l{k}"))[order].T),
                bias=(
                    _array(getattr(layer, f"bias_ih_l{k}"))
                    + _array(getattr(layer, f"bias_hh_l{k}"))
                )[order],
            )
            for k in range(config.num_layers)
        )
        self.prelu = _array(model.act.weight)
        self.head_w = np.ascontiguousarray(_array(model.head.weight).T)
        self.head_b = _array(model.head.bias)

    def init_state(self) -> np.ndarray:
        """The state before the first sample: zeros."""
        return np.zeros(
            (self.config.num_layers, 2 if self.lstm else 1, self.config.hidden_size), np.float32
        )

    def run(
        self, z: np.ndarray, state: np.ndarray | None = None, previous: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Outputs (T, n_outputs) after each scaled sample of ``z`` (T, C), and the state after
        the last; ``previous`` (C,) is the scaled sample before ``z[0]`` (None: no change)."""
        z = np.asarray(z, dtype=np.float32)
        if z.ndim != 2 or z.shape[1] != self.config.n_inputs or z.shape[0] < 1:
            raise ValueError(
                f"z must have shape (samples >= 1, {self.config.n_inputs}), got {z.shape}"
            )
        state = self.init_state() if state is None else state
        x = z
        if self.config.input_diff:
            before = z[:1] if previous is None else np.asarray(previous, np.float32)[None]
            x = np.concatenate([z, DIFF_GAIN * np.diff(z, axis=0, prepend=before)], axis=1)
        new_state = np.empty_like(state)
        for k, cell in enumerate(self.cells):
            x, new_state[k] = self._layer(cell, x, state[k])
        y = np.where(x >= 0.0, x, self.prelu * x) @ self.head_w + self.head_b
        if self.config.residual:
            y = y + z
        return y.astype(np.float32, copy=False), new_state

    def _layer(
        self, cell: CellWeights, x: np.ndarray, state: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """One recurrent layer over the samples ``x`` (T, inputs) from ``state`` (2 or 1, H)."""
        gates_in = x @ cell.w_ih + cell.bias
        h = state[0]
        out = np.empty((x.shape[0], self.config.hidden_size), np.float32)
        if not self.lstm:
            for t in range(x.shape[0]):
                h = np.tanh(gates_in[t] + h @ cell.w_hh)
                out[t] = h
            return out, h[None]
        # In place on one gate buffer: per sample the work is small, array allocations count.
        n = self.config.hidden_size
        h, c = h.copy(), state[1].copy()
        g = np.empty(4 * n, np.float32)
        sigmoid_gates, in_gate, forget_gate, out_gate, cell_gate = (
            g[: 3 * n],
            g[:n],
            g[n : 2 * n],
            g[2 * n : 3 * n],
            g[3 * n :],
        )
        for t in range(x.shape[0]):
            np.dot(h, cell.w_hh, out=g)
            g += gates_in[t]
            expit(sigmoid_gates, out=sigmoid_gates)
            np.tanh(cell_gate, out=cell_gate)
            c *= forget_gate
            cell_gate *= in_gate
            c += cell_gate
            np.multiply(out_gate, np.tanh(c), out=h)
            out[t] = h
        return out, np.stack([h, c])


__all__ = ["CellWeights", "StreamingNetwork"]
