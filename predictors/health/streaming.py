"""One period of a health estimator with a pooled inner encoder, in numpy.

A wrapper steps the estimator once per environment step on a period's few samples; through
torch that costs its per-operator dispatch many times over (as
:mod:`predictors.streaming` found for the state estimators). :class:`NumpyHealthStep`
copies the weights of one or more :class:`~predictors.health.model.HealthNet` members
(``inner="pool"``, one config) stacked along a leading member axis, and evaluates the same
period for all of them in one batched product per layer: the pooled summary, one step of the
outer cell, Eq. 4's head. It equals the torch networks to float32 rounding.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.special import expit

from predictors.health.model import N_JOINTS, OUTPUTS_PER_JOINT, HealthNet


def _stack(tensors) -> np.ndarray:
    return np.ascontiguousarray(
        np.stack([t.detach().cpu().numpy().astype(np.float32) for t in tensors])
    )


def _softplus(x: np.ndarray) -> np.ndarray:
    return np.logaddexp(0.0, x).astype(np.float32)


class NumpyHealthStep:
    """The period step of pooled-inner :class:`HealthNet` members (module docstring). Its
    state is the outer layers' (M, 2, H) for an LSTM (``h``, ``c``), (M, 1, H) else; None:
    zeros. Estimates are per member, with the member axis first."""

    def __init__(self, members: HealthNet | Sequence[HealthNet]) -> None:
        members = (members,) if isinstance(members, HealthNet) else tuple(members)
        if not members or any(m.config != members[0].config for m in members):
            raise ValueError("NumpyHealthStep needs at least one member, all of one config")
        config = members[0].config
        if config.inner != "pool":
            raise ValueError(f"NumpyHealthStep needs inner='pool', got {config.inner!r}")
        self.layer = config.layer
        self.hidden = config.outer_hidden
        self.n_members = len(members)
        self.w_in = _stack(m.inner.weight.T for m in members)
        self.b_in = _stack(m.inner.bias for m in members)[:, None]
        self.a_in = _stack(m.inner_act.weight for m in members)[:, None]
        self.w_ih = _stack(m.outer.weight_ih_l0.T for m in members)
        self.w_hh = _stack(m.outer.weight_hh_l0.T for m in members)
        self.b = _stack(m.outer.bias_ih_l0 for m in members)
        self.b_hh = _stack(m.outer.bias_hh_l0 for m in members)
        if self.layer != "gru":  # the GRU's candidate reads its hidden bias apart
            self.b, self.b_hh = self.b + self.b_hh, None
        self.a_out = _stack(m.act.weight for m in members)[:, None]
        self.w_head = _stack(m.head.weight.T for m in members)
        self.b_head = _stack(m.head.bias for m in members)

    def _cell(self, s: np.ndarray, state: np.ndarray | None) -> np.ndarray:
        n, m = self.hidden, self.n_members
        h = np.zeros((m, n), np.float32) if state is None else state[:, 0]
        gi = np.einsum("md,mdg->mg", s, self.w_ih)
        gh = np.einsum("mh,mhg->mg", h, self.w_hh)
        if self.layer == "lstm":
            c = np.zeros((m, n), np.float32) if state is None else state[:, 1]
            g = gi + gh + self.b
            i, f, o = expit(g[:, :n]), expit(g[:, n : 2 * n]), expit(g[:, 3 * n :])
            c = f * c + i * np.tanh(g[:, 2 * n : 3 * n])
            return np.stack([o * np.tanh(c), c], axis=1).astype(np.float32)
        if self.layer == "gru":
            gi, gh = gi + self.b, gh + self.b_hh
            r = expit(gi[:, :n] + gh[:, :n])
            z = expit(gi[:, n : 2 * n] + gh[:, n : 2 * n])
            cand = np.tanh(gi[:, 2 * n :] + r * gh[:, 2 * n :])
            return ((1.0 - z) * cand + z * h)[:, None].astype(np.float32)
        return np.tanh(gi + gh + self.b)[:, None].astype(np.float32)

    def head(self, h: np.ndarray) -> dict[str, np.ndarray]:
        """The members' estimates of their outer states ``h`` (M, H)."""
        a = np.where(h >= 0.0, h, self.a_out[:, 0] * h)
        y = np.einsum("mh,mho->mo", a, self.w_head) + self.b_head
        y = y.reshape(self.n_members, N_JOINTS, OUTPUTS_PER_JOINT)
        median = y[..., 1]
        low, high = median - _softplus(y[..., 2]), median + _softplus(y[..., 3])
        rul = np.exp(np.stack([low, median, high], axis=-1))
        return {
            "wear": expit(y[..., 0]).astype(np.float32),
            "rul_s": rul[..., 1].astype(np.float32),
            "rul_s_interval": rul[..., [0, 2]].astype(np.float32),
            "obstruction_probs": expit(y[..., 4]).astype(np.float32),
        }

    def step(
        self, z: np.ndarray, speed: float, state: np.ndarray | None
    ) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """One period of scaled inputs ``z`` (samples, inputs) at ``speed``: the members'
        estimates and their outer states after it."""
        pre = np.matmul(z, self.w_in) + self.b_in
        h = np.where(pre >= 0.0, pre, self.a_in * pre)
        speeds = np.full((self.n_members, 1), speed, np.float32)
        s = np.concatenate([h.mean(axis=1), h.max(axis=1), speeds], axis=1)
        state = self._cell(s.astype(np.float32), state)
        return self.head(state[:, 0]), state


__all__ = ["NumpyHealthStep"]
