"""What an estimator believes: ``estimator/state_probs/<label>`` and ``estimator/anomaly_score``.

Logged when an estimator wrapper inside the recorder adds ``state_probs`` or ``anomaly_score``
to the observation; the labels come from a ``label_names`` attribute in the wrapper chain
where there is one (else ``state_0``, ``state_1``, ...).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from scara_gym.recording.entities import ANOMALY_SCORE, STATE_PROBS
from scara_gym.recording.series import SeriesRows

BELIEF_LINE_WIDTH = 2.0


class EstimatorBeliefs:
    """The estimator series of a recording; ``env``: the wrapper chain that holds the estimator."""

    def __init__(self, env: gym.Env) -> None:
        self._env = env
        self._labels: tuple[str, ...] | None = None

    def add(self, rows: SeriesRows, obs: dict, end_ns: np.ndarray, step: int) -> None:
        """The period's beliefs at its end ``end_ns``, opening their series on first sight."""
        if "state_probs" in obs:
            probs = np.asarray(obs["state_probs"], dtype=np.float64).reshape(-1)
            if self._labels is None:
                self._labels = self._label_names(probs.size)
                for label in self._labels:
                    rows.style(f"{STATE_PROBS}/{label}", [f"p({label})"], None, BELIEF_LINE_WIDTH)
            for label, p in zip(self._labels, probs, strict=True):
                rows[f"{STATE_PROBS}/{label}"].add(end_ns, step, [p])
        if "anomaly_score" in obs:
            if ANOMALY_SCORE not in rows:
                rows.style(ANOMALY_SCORE, ["anomaly score"], None, BELIEF_LINE_WIDTH)
            score = np.array(obs["anomaly_score"], dtype=np.float64).reshape(-1)[:1]
            rows[ANOMALY_SCORE].add(end_ns, step, score)

    def _label_names(self, size: int) -> tuple[str, ...]:
        try:
            names = tuple(str(n) for n in self._env.get_wrapper_attr("label_names"))
        except AttributeError:
            names = ()
        return names if len(names) == size else tuple(f"state_{i}" for i in range(size))
