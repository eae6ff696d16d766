"""Saved estimators as Gymnasium observation wrappers.

:class:`EstimatorObservation` runs a classifier and/or a regressor (files written by
:func:`predictors.estimator.save_estimator`) on the raw currents of every step, through the
anti-pulse filter and scaling each was trained with, and adds to the observation Dict:

* ``"state_probs"`` (K,): the classifier's state probabilities, averaged over the step's
  filtered samples (``reduce="mean"``) or those after its last sample (``reduce="last"``);
* ``"anomaly_score"`` (1,): the regressor's one-step-ahead residual, the RMS over the step's
  samples and channels of ``(x[t] - x_hat[t]) / std`` (std: the estimator's per-channel
  scaling), so 1 means "as far off as the training data vary".

An estimator whose file says ``jitter`` reads each channel's sample-to-sample change within the
filter's blocks after the averaged channels (:func:`predictors.filters.estimator_inputs`), as
its data set was recorded. An estimator trained on self-calibrated currents
(``spec.reference_steps`` set) gets them here the same way as in its data set:
:func:`predictors.reference.self_calibrate`, with the reference kept from the observation's
``"speed"`` and ``"maintenance"`` entries.

Causal models (RNN, LSTM read at the last step) stream: the hidden state is carried from step
to step (reset on ``reset()``), so each step costs only its own samples and streaming equals
running the whole episode at once; the network runs in numpy there
(:class:`predictors.streaming.StreamingNetwork`), which costs less than torch on a step's few
samples. A BiLSTM, or a cell with the ``last_mean`` readout, runs on
a sliding window of its last ``window`` samples.
"""

from __future__ import annotations

import math
import os
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from predictors.estimator import EnsembleEstimator, Estimator, StreamState, load_estimator
from predictors.filters import estimator_channel_names, estimator_inputs
from predictors.reference import ReferenceLevels, self_calibrate

#: How a classifier's per-sample probabilities become one per step.
REDUCTIONS: tuple[str, ...] = ("mean", "last")


def env_sensor_facts(env: gym.Env) -> dict[str, Any]:
    """The facts an estimator must agree with: channel names, sensor mode, ADC rate [Hz] and
    raw samples per step, read from the environment (``env.unwrapped``)."""
    base = env.unwrapped
    missing = [a for a in ("channel_names", "adc_rate", "samples_per_step") if not hasattr(base, a)]
    if missing:
        raise ValueError(
            f"the environment {type(base).__name__} does not report {missing}; "
            "EstimatorObservation needs a ScaraCurrent-v0-like environment"
        )
    return {
        "channel_names": tuple(str(c) for c in base.channel_names),
        "sensor_mode": getattr(base, "sensor_mode", None),
        "adc_rate_hz": float(base.adc_rate),
        "samples_per_step": int(base.samples_per_step),
    }


def check_compatible(estimator: Estimator, facts: dict[str, Any], role: str) -> int:
    """Raise ValueError naming both sides if ``estimator`` cannot run on an environment with
    ``facts`` (see :func:`env_sensor_facts`); returns the filter block length (1: none)."""
    spec = estimator.spec
    expected = estimator_channel_names(facts["channel_names"], jitter_indices(spec, facts))
    if tuple(spec.channel_names) != expected:
        raise ValueError(
            f"{role} channels {list(spec.channel_names)} do not match the environment's "
            f"channels {list(expected)}"
        )
    if (
        spec.sensor_mode is not None
        and facts["sensor_mode"] is not None
        and (spec.sensor_mode != facts["sensor_mode"])
    ):
        raise ValueError(
            f"{role} was trained on sensor mode {spec.sensor_mode!r}, the environment's sensor "
            f"mode is {facts['sensor_mode']!r}"
        )
    n = spec.filter_n or 1
    env_rate = facts["adc_rate_hz"] / n
    if not math.isclose(spec.sample_rate_hz, env_rate, rel_tol=1e-6):
        raise ValueError(
            f"{role} expects samples at {spec.sample_rate_hz:g} Hz (filter n = {spec.filter_n}), "
            f"the environment gives {env_rate:g} Hz (ADC {facts['adc_rate_hz']:g} Hz / {n})"
        )
    if facts["samples_per_step"] % n:
        raise ValueError(
            f"{role}'s filter n = {n} does not divide the environment's "
            f"{facts['samples_per_step']} samples per step"
        )
    return n


def jitter_indices(spec: Any, facts: dict[str, Any]) -> tuple[int, ...]:
    """The indices of ``spec.jitter``'s channels among the environment's (``facts``), for
    :func:`predictors.filters.estimator_inputs`; ValueError naming both if one is missing."""
    channels = facts["channel_names"]
    missing = [c for c in spec.jitter if c not in channels]
    if missing:
        raise ValueError(
            f"the estimator reads the jitter of channels {missing}, which the environment's "
            f"channels {list(channels)} lack"
        )
    return tuple(channels.index(c) for c in spec.jitter)


def _load(
    source: Estimator | EnsembleEstimator | str | os.PathLike | None, task: str, role: str
) -> Estimator | EnsembleEstimator | None:
    if source is None:
        return None
    if not isinstance(source, Estimator | EnsembleEstimator | str | os.PathLike):
        raise TypeError(
            f"{role} must be a path to a .safetensors estimator file or an Estimator, got "
            f"{type(source).__name__}"
        )
    est = source if isinstance(source, Estimator | EnsembleEstimator) else load_estimator(source)
    if est.task != task:
        raise ValueError(f"the {task} estimator must have task {task!r}, got {est.task!r}")
    return est


class EstimatorObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Adds a saved estimator's ``"state_probs"`` and/or ``"anomaly_score"`` to a Dict
    observation that holds the raw ``"currents"`` (samples, channels) of one step."""

    def __init__(
        self,
        env: gym.Env,
        classifier: Estimator | str | os.PathLike | None = None,
        regressor: Estimator | str | os.PathLike | None = None,
        *,
        reduce: str = "mean",
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, classifier=classifier, regressor=regressor, reduce=reduce
        )
        gym.ObservationWrapper.__init__(self, env)
        if reduce not in REDUCTIONS:
            raise ValueError(f"reduce must be one of {REDUCTIONS}, got {reduce!r}")
        self.classifier = _load(classifier, "classification", "classifier")
        self.regressor = _load(regressor, "regression", "regressor")
        if self.classifier is None and self.regressor is None:
            raise ValueError("EstimatorObservation needs a classifier, a regressor or both")
        space = env.observation_space
        if not isinstance(space, spaces.Dict) or "currents" not in space.spaces:
            raise ValueError(
                "EstimatorObservation needs a Dict observation space with a 'currents' entry, "
                f"got {space}"
            )
        taken = {"state_probs", "anomaly_score"} & set(space.spaces)
        if taken:
            raise ValueError(f"the observation already holds {sorted(taken)}: wrapped twice?")
        needs_reference = [
            est
            for est in (self.classifier, self.regressor)
            if est is not None and est.spec.reference_steps is not None
        ]
        missing = sorted({"speed", "maintenance"} - set(space.spaces))
        if needs_reference and missing:
            raise ValueError(
                "the estimator was trained on self-calibrated currents (reference_steps="
                f"{needs_reference[0].spec.reference_steps}), which needs the observation's "
                f"'speed' and 'maintenance'; the environment's observation lacks {missing}"
            )
        self.facts = env_sensor_facts(env)
        self.reduce = reduce
        entries = dict(space.spaces)
        self._cls_n = self._reg_n = 0
        if self.classifier is not None:
            self._cls_n = check_compatible(self.classifier, self.facts, "the classifier")
            entries["state_probs"] = spaces.Box(
                0.0, 1.0, (len(self.classifier.label_names),), np.float32
            )
        if self.regressor is not None:
            self._reg_n = check_compatible(self.regressor, self.facts, "the regressor")
            entries["anomaly_score"] = spaces.Box(0.0, np.inf, (1,), np.float32)
            std = np.asarray(self.regressor.spec.scaling.std, dtype=np.float32)
            self._inv_std = (1.0 / std).astype(np.float32)
        self.observation_space = spaces.Dict(entries)
        self._jitter = {
            role: jitter_indices(est.spec, self.facts)
            for role, est in (("classifier", self.classifier), ("regressor", self.regressor))
            if est is not None
        }
        self.reset_state()

    @property
    def label_names(self) -> tuple[str, ...]:
        """The classifier's state names, in ``state_probs`` order (empty without one)."""
        return self.classifier.label_names if self.classifier is not None else ()

    def reset_state(self) -> None:
        """Forget the episode: the estimators' carried state and last prediction."""
        self._cls_state: StreamState | None = (
            self.classifier.init_state() if self.classifier is not None else None
        )
        self._reg_state: StreamState | None = (
            self.regressor.init_state() if self.regressor is not None else None
        )
        self._last_prediction: np.ndarray | None = None
        self._levels = {
            role: ReferenceLevels(est.spec.reference_steps)
            for role, est in (("classifier", self.classifier), ("regressor", self.regressor))
            if est is not None and est.spec.reference_steps is not None
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset the environment and the estimators' carried state."""
        self.reset_state()
        return super().reset(seed=seed, options=options)

    def _inputs(
        self,
        observation: dict[str, np.ndarray],
        role: str,
        n: int,
        cache: dict[tuple[int, tuple[int, ...]], np.ndarray],
    ) -> np.ndarray:
        """This step's filtered samples (with their jitter, and self-calibrated, if the
        estimator wants them)."""
        key = (n, self._jitter[role])
        if key not in cache:
            currents = np.asarray(observation["currents"], dtype=np.float32)
            cache[key] = currents if n == 1 else estimator_inputs(currents, n, key[1])
        if role not in self._levels:
            return cache[key]
        return self_calibrate(
            cache[key],
            float(observation["speed"][0]),
            float(observation["maintenance"][0]),
            self._levels[role],
        )

    def observation(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The observation with the estimators' outputs for this step's currents."""
        out = dict(observation)
        cache: dict[tuple[int, tuple[int, ...]], np.ndarray] = {}
        if self.classifier is not None:
            x = self._inputs(observation, "classifier", self._cls_n, cache)
            probs, self._cls_state = self.classifier.step(x, self._cls_state)
            p = probs.mean(axis=0) if self.reduce == "mean" else probs[-1]
            out["state_probs"] = np.asarray(p, dtype=np.float32)
        if self.regressor is not None:
            x = self._inputs(observation, "regressor", self._reg_n, cache)
            pred, self._reg_state = self.regressor.step(x, self._reg_state)
            out["anomaly_score"] = np.array([self._residual_score(x, pred)], dtype=np.float32)
        return out

    def _residual_score(self, x: np.ndarray, pred: np.ndarray) -> float:
        """RMS of the scaled one-step-ahead residuals of this step's samples ``x``; ``pred[i]``
        predicts ``x[i + 1]`` and the previous step's last prediction predicts ``x[0]``."""
        if self._last_prediction is not None:
            expected = np.concatenate([self._last_prediction[None], pred[:-1]])
            actual = x
        else:
            expected, actual = pred[:-1], x[1:]
        self._last_prediction = pred[-1].copy()
        if actual.shape[0] == 0:
            return 0.0
        z = (actual - expected) * self._inv_std
        return float(np.sqrt(np.mean(z * z)))


__all__ = [
    "REDUCTIONS",
    "EstimatorObservation",
    "check_compatible",
    "env_sensor_facts",
    "jitter_indices",
]
