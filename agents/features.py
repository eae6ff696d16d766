"""What a maintenance agent sees: compact per-period features of the currents (and estimator).

An MLP policy cannot use 240 x C raw samples per step well, and it has no memory. The
:class:`PolicyFeatures` wrapper turns each step's observation into a few numbers, computed from
the observation alone (never from ``info``):

* ``level`` (4,): log of each joint's EMI-filtered current RMS [log A] over the last
  ``ema_steps`` periods at the same speed (an exponential average of the mean square: a
  period is not a whole number of cycles, so one period's RMS depends on where in the cycle
  it falls, while the RMS over several cycles does not);
* ``level_ratio`` (4,): log of that level over the joint's own reference, its RMS over the
  first ``reference_steps`` periods at this speed after the last maintenance (0 until then):
  a self-calibration across robots of the class, as the RMS-threshold baseline does;
* ``level_ratio_fast`` (4,): the same ratio over the last ``fast_ema_steps`` periods: a worn
  joint's wear speeds up as its friction grows (the last 15 % of a wrist's life can pass in
  a few periods), which a level averaged over ``ema_steps`` shows too late; the two ratios
  together also give the trend;
* ``operating`` (2,): periods run at nominal and at slow speed since the last maintenance,
  over ``horizon_steps``;
* ``speed`` (1,): the speed setting over the nominal speed; ``maintenance`` (1,): the
  downtime left over the downtime of a stop;
* with an estimator (:class:`predictors.wrappers.EstimatorObservation` inside):
  ``state_probs`` (K,) as given and ``state_probs_ema`` (K,) smoothed over ``ema_steps``;
  ``anomaly`` (2,): log(1 + anomaly score), now and smoothed.

:class:`ObservationPipeline` applies the same wrappers' transforms to raw observations, so a
trained agent can act in an environment that is not wrapped (evaluation, recording).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from agents.baselines import joint_rms_levels
from predictors.filters import validate_filter_n
from predictors.reference import LEVEL_FLOOR_A, ReferenceLevels, speed_key

N_JOINTS = 4


@dataclass(frozen=True)
class FeatureConfig:
    """Settings of :class:`PolicyFeatures` (``ema_steps`` and the counts are in periods)."""

    filter_n: int = 12
    ema_steps: float = 8.0
    fast_ema_steps: float = 2.0
    reference_steps: int = 5
    horizon_steps: int = 600

    def __post_init__(self) -> None:
        validate_filter_n(self.filter_n)
        for name in ("ema_steps", "fast_ema_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and 1.0 <= v <= 1000.0):
                raise ValueError(f"{name} must be a number in [1, 1000] periods, got {v!r}")
        for name in ("reference_steps", "horizon_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FeatureConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise ValueError."""
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown feature settings {unknown}; known: {sorted(known)}")
        return cls(**data)


def _box(n: int, low: float = -np.inf, high: float = np.inf) -> spaces.Box:
    return spaces.Box(low, high, (n,), np.float32)


class PolicyFeatures(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Compact, self-calibrating features of a ScaraCurrent-v0 observation (see the module)."""

    def __init__(self, env: gym.Env, config: FeatureConfig | None = None) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, config=config)
        gym.ObservationWrapper.__init__(self, env)
        self.config = config or FeatureConfig()
        space = env.observation_space
        needed = {"currents", "speed", "maintenance"}
        if not isinstance(space, spaces.Dict) or not needed <= set(space.spaces):
            raise ValueError(
                f"PolicyFeatures needs a Dict observation with {sorted(needed)}, got {space}"
            )
        channels = space["currents"].shape[1]
        if channels % N_JOINTS:
            raise ValueError(
                f"currents must have a multiple of {N_JOINTS} channels, got {channels}"
            )
        samples = space["currents"].shape[0]
        if samples < self.config.filter_n:
            raise ValueError(
                f"filter_n={self.config.filter_n} exceeds the {samples} samples of one period"
            )
        base = env.unwrapped
        mc = getattr(base, "maintenance_config", None)
        self.nominal_speed = float(getattr(mc, "nominal_speed", 1.0))
        self.downtime_s = float(getattr(mc, "downtime_s", 1.0)) or 1.0
        self.alpha = 1.0 - math.exp(-1.0 / self.config.ema_steps)
        self.alpha_fast = 1.0 - math.exp(-1.0 / self.config.fast_ema_steps)
        bound = float(np.max(space["currents"].high))
        log_lo, log_hi = math.log(LEVEL_FLOOR_A), math.log(bound + LEVEL_FLOOR_A)
        entries: dict[str, spaces.Space] = {
            "level": _box(N_JOINTS, log_lo, log_hi),
            "level_ratio": _box(N_JOINTS, log_lo - log_hi, log_hi - log_lo),
            "level_ratio_fast": _box(N_JOINTS, log_lo - log_hi, log_hi - log_lo),
            "operating": _box(2, 0.0),
            "speed": _box(1, 0.0, 1.0 / self.nominal_speed),
            "maintenance": _box(1, 0.0, 1.0),
        }
        self.has_probs = "state_probs" in space.spaces
        self.has_anomaly = "anomaly_score" in space.spaces
        if self.has_probs:
            k = space["state_probs"].shape[0]
            entries["state_probs"] = _box(k, 0.0, 1.0)
            entries["state_probs_ema"] = _box(k, 0.0, 1.0)
        if self.has_anomaly:
            entries["anomaly"] = _box(2, 0.0)
        self.observation_space = spaces.Dict(entries)
        self.reset_state()

    def reset_state(self) -> None:
        """Forget the episode: references, smoothed values and operating time."""
        self._since_maintenance()
        self._probs_ema: np.ndarray | None = None
        self._anomaly_ema: float | None = None

    def _since_maintenance(self) -> None:
        self._mean_square: dict[float, np.ndarray] = {}
        self._mean_square_fast: dict[float, np.ndarray] = {}
        self._levels = ReferenceLevels(self.config.reference_steps)
        self._operating = np.zeros(2)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset the environment and the features' memory."""
        self.reset_state()
        return super().reset(seed=seed, options=options)

    def _smooth(self, previous: Any, value: Any, alpha: float | None = None) -> Any:
        a = self.alpha if alpha is None else alpha
        return value if previous is None else previous + a * (value - previous)

    def observation(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The features of one step's observation (updates the wrapper's memory)."""
        speed = float(observation["speed"][0])
        downtime = float(observation["maintenance"][0])
        level_now = joint_rms_levels(observation["currents"], self.config.filter_n)
        if downtime > 0.0:  # a maintenance stop: the robot's condition starts afresh
            self._since_maintenance()
            self._probs_ema = None
            self._anomaly_ema = None
        key = speed_key(speed)
        ratio, ratio_fast = np.zeros(N_JOINTS), np.zeros(N_JOINTS)
        if speed > 0.0 and downtime <= 0.0:
            square = level_now * level_now
            mean_square = self._smooth(self._mean_square.get(key), square)
            fast = self._smooth(self._mean_square_fast.get(key), square, self.alpha_fast)
            self._mean_square[key], self._mean_square_fast[key] = mean_square, fast
            level = np.sqrt(mean_square)
            self._operating[0 if speed >= self.nominal_speed else 1] += 1.0
            reference = self._levels.update(level_now, speed, downtime)
            if reference is not None:
                ratio = np.log((level + LEVEL_FLOOR_A) / reference)
                ratio_fast = np.log((np.sqrt(fast) + LEVEL_FLOOR_A) / reference)
        else:
            level = level_now
        out = {
            "level": np.log(level + LEVEL_FLOOR_A).astype(np.float32),
            "level_ratio": ratio.astype(np.float32),
            "level_ratio_fast": ratio_fast.astype(np.float32),
            "operating": (self._operating / self.config.horizon_steps).astype(np.float32),
            "speed": np.array([speed / self.nominal_speed], dtype=np.float32),
            "maintenance": np.array([min(downtime / self.downtime_s, 1.0)], dtype=np.float32),
        }
        if self.has_probs:
            p = np.asarray(observation["state_probs"], dtype=np.float64)
            self._probs_ema = self._smooth(self._probs_ema, p)
            out["state_probs"] = p.astype(np.float32)
            out["state_probs_ema"] = self._probs_ema.astype(np.float32)
        if self.has_anomaly:
            a = math.log1p(float(observation["anomaly_score"][0]))
            self._anomaly_ema = self._smooth(self._anomaly_ema, a)
            out["anomaly"] = np.array([a, self._anomaly_ema], dtype=np.float32)
        return out


class ObservationPipeline:
    """The transforms of a stack of observation wrappers, applied to raw observations.

    ``wrappers`` are innermost first; each must have ``observation(obs)`` and
    ``reset_state()``. Call :meth:`reset` at the start of every episode.
    """

    def __init__(self, wrappers: list[gym.ObservationWrapper]) -> None:
        for w in wrappers:
            if not hasattr(w, "reset_state"):
                raise ValueError(f"{type(w).__name__} has no reset_state(): cannot be replayed")
        self.wrappers = list(wrappers)

    @property
    def observation_space(self) -> spaces.Space:
        """The space of the transformed observations."""
        return self.wrappers[-1].observation_space

    def reset(self) -> None:
        """Forget the episode in every stage."""
        for w in self.wrappers:
            w.reset_state()

    def __call__(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        for w in self.wrappers:
            observation = w.observation(observation)
        return observation


def observation_wrappers(
    env: gym.Env,
    estimators: dict[str, Any] | None = None,
    features: FeatureConfig | None = None,
) -> list[gym.ObservationWrapper]:
    """The agent's observation stack over ``env``, innermost first: an
    :class:`~predictors.wrappers.EstimatorObservation` when ``estimators`` (roles
    ``"classifier"``/``"regressor"`` to estimators or files) are given, then
    :class:`PolicyFeatures`. ``stack[-1]`` is the environment the policy acts in."""
    stack: list[gym.ObservationWrapper] = []
    inner = env
    if estimators:
        from predictors.wrappers import EstimatorObservation

        unknown = sorted(set(estimators) - {"classifier", "regressor"})
        if unknown:
            raise ValueError(
                f"estimator roles must be 'classifier' and/or 'regressor', got {unknown}"
            )
        inner = EstimatorObservation(
            inner, estimators.get("classifier"), estimators.get("regressor")
        )
        stack.append(inner)
    stack.append(PolicyFeatures(inner, features))
    return stack


__all__ = ["FeatureConfig", "ObservationPipeline", "PolicyFeatures", "observation_wrappers"]
