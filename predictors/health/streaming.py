"""One period of a health estimator with a pooled inner encoder, in numpy.

A wrapper steps the estimator once per environment step on a period's few samples; through
torch that costs its per-operator dispatch many times over (as
:mod:`predictors.streaming` found for the state estimators). :class:`NumpyHealthStep`
copies the weights of a :class:`~predictors.health.model.HealthNet` (``inner="pool"``, any
outer layer) and evaluates the same period: the pooled summary, one step of the outer cell,
Eq. 4's head. It equals the torch network to float32 rounding.
"""

from __future__ import annotations

import numpy as np
from scipy.special import expit

from predictors.health.model import N_JOINTS, OUTPUTS_PER_JOINT, HealthNet


def _a(t) -> np.ndarray:
    return t.detach().cpu().numpy().astype(np.float32)


def _softplus(x: np.ndarray) -> np.ndarray:
    return np.logaddexp(0.0, x).astype(np.float32)


class NumpyHealthStep:
    """The period step of a pooled-inner :class:`HealthNet` (module docstring). Its state is
    the outer layer's (2, H) for an LSTM (``h``, ``c``), (1, H) else; None: zeros."""

    def __init__(self, model: HealthNet) -> None:
        config = model.config
        if config.inner != "pool":
            raise ValueError(f"NumpyHealthStep needs inner='pool', got {config.inner!r}")
        self.layer = config.layer
        self.hidden = config.outer_hidden
        self.w_in = np.ascontiguousarray(_a(model.inner.weight).T)
        self.b_in = _a(model.inner.bias)
        self.a_in = _a(model.inner_act.weight)
        outer = model.outer
        self.w_ih = np.ascontiguousarray(_a(outer.weight_ih_l0).T)
        self.w_hh = np.ascontiguousarray(_a(outer.weight_hh_l0).T)
        self.b_ih, self.b_hh = _a(outer.bias_ih_l0), _a(outer.bias_hh_l0)
        self.a_out = _a(model.act.weight)
        self.w_head = np.ascontiguousarray(_a(model.head.weight).T)
        self.b_head = _a(model.head.bias)

    def _cell(self, s: np.ndarray, state: np.ndarray | None) -> np.ndarray:
        n = self.hidden
        h = np.zeros(n, np.float32) if state is None else state[0]
        if self.layer == "lstm":
            c = np.zeros(n, np.float32) if state is None else state[1]
            g = s @ self.w_ih + self.b_ih + h @ self.w_hh + self.b_hh
            i, f, o = expit(g[:n]), expit(g[n : 2 * n]), expit(g[3 * n :])
            c = f * c + i * np.tanh(g[2 * n : 3 * n])
            return np.stack([o * np.tanh(c), c]).astype(np.float32)
        if self.layer == "gru":
            gi, gh = s @ self.w_ih + self.b_ih, h @ self.w_hh + self.b_hh
            r, z = expit(gi[:n] + gh[:n]), expit(gi[n : 2 * n] + gh[n : 2 * n])
            cand = np.tanh(gi[2 * n :] + r * gh[2 * n :])
            return ((1.0 - z) * cand + z * h)[None].astype(np.float32)
        return np.tanh(s @ self.w_ih + self.b_ih + h @ self.w_hh + self.b_hh)[None]

    def head(self, h: np.ndarray) -> dict[str, np.ndarray]:
        """The estimate of an outer state ``h`` (H,)."""
        y = np.where(h >= 0.0, h, self.a_out * h) @ self.w_head + self.b_head
        y = y.reshape(N_JOINTS, OUTPUTS_PER_JOINT)
        median = y[:, 1]
        low, high = median - _softplus(y[:, 2]), median + _softplus(y[:, 3])
        rul = np.exp(np.stack([low, median, high], axis=-1))
        return {
            "wear": expit(y[:, 0]).astype(np.float32),
            "rul_s": rul[:, 1].astype(np.float32),
            "rul_s_interval": rul[:, [0, 2]].astype(np.float32),
            "obstruction_probs": expit(y[:, 4]).astype(np.float32),
        }

    def step(
        self, z: np.ndarray, speed: float, state: np.ndarray | None
    ) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """One period of scaled inputs ``z`` (samples, inputs) at ``speed``: its estimate and
        the outer state after it."""
        pre = z @ self.w_in + self.b_in
        h = np.where(pre >= 0.0, pre, self.a_in * pre)
        s = np.concatenate([h.mean(axis=0), h.max(axis=0), np.float32([speed])])
        state = self._cell(s.astype(np.float32), state)
        return self.head(state[0]), state


__all__ = ["NumpyHealthStep"]
