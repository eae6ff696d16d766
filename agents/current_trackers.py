"""Per-joint statistics of the currents since the last maintenance, each with its reference.

The engineered features of :class:`agents.engineered_features.PolicyFeatures` read them: a
joint's RMS level (:class:`LevelTracker`), quantiles of its filtered absolute current pooled
over recent periods (:func:`quantile_tracker`), its friction current fitted on the commanded
motion (:class:`DragTracker`, :func:`friction_current`) and the jitter of its q current where it
moves (:func:`moving_changes`, :func:`ripple_level`). Each is kept per speed setting, and its
reference is taken over the first periods at that speed after a maintenance.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import Any, Generic, TypeVar

import numpy as np

from agents.feature_config import FeatureConfig
from predictors.reference import (
    LEVEL_FLOOR_A,
    ReferenceLevels,
    channel_levels,
    speed_key,
    usual_periods,
)

Period, Reference = TypeVar("Period"), TypeVar("Reference")
#: A joint moves (:func:`moving_samples`, for the drag and the ripple) where its commanded
#: speed exceeds this share of its top commanded speed over the periods read.
MOVING_SHARE = 0.05
#: Periods after a maintenance (or a start) before the drag's reference periods: the
#: program's first cycles from rest differ (from the second period on, a sound elbow's drag
#: ratio reads 0.13 high over 12 robots; from the fourth on, within 0.05; ad hoc).
DRAG_REFERENCE_SKIP = 3
#: The quantile of the absolute sample-to-sample change of the raw q current where the joint
#: moves, behind the ripple features: an EMI spike (two changes in a period) barely moves it.
#: Over 16 randomised robots at a wear of 0.9 its rise spreads by 0.02-0.03 of a unit of wear
#: on J1-J4 at 0.75, 0.03-0.04 at the median, 0.12-0.79 for the median over all samples,
#: whose dwells hold it near the noise (ad hoc).
RIPPLE_QUANTILE = 0.75


def moving_samples(command_velocity: np.ndarray) -> np.ndarray:
    """Where each joint moves (joints, n): its commanded speed above :data:`MOVING_SHARE` of
    its top commanded speed over ``command_velocity`` (joints, n); nowhere if it stands."""
    speed = np.abs(np.asarray(command_velocity, dtype=np.float64))
    top = speed.max(axis=-1, keepdims=True)
    return (speed > MOVING_SHARE * top) & (top > 0.0)


def moving_changes(current_q: np.ndarray, command_velocity: np.ndarray) -> list[np.ndarray]:
    """Per joint, the absolute sample-to-sample changes of ``current_q`` (joints, n) [A] where
    the joint moves at both samples (:func:`moving_samples` of ``command_velocity`` (joints,
    n), sampled alike): what the ripple features take their quantile of."""
    moving = moving_samples(command_velocity)
    both = moving[:, 1:] & moving[:, :-1]
    changes = np.abs(np.diff(np.asarray(current_q, dtype=np.float64), axis=1))
    return [c[m] for c, m in zip(changes, both, strict=True)]


def friction_current(
    current_q: np.ndarray, command_velocity: np.ndarray, typical_speed: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Per joint, the q current that friction draws at the joint's typical speed [A], and that
    speed: a least-squares fit of ``current_q`` (joints, n) [A] on the commanded motion
    ``command_velocity`` (joints, n), sampled alike: a Coulomb term (the direction of motion,
    where the joint moves, :data:`MOVING_SHARE`), a viscous term (the velocity), an inertia term
    (its change per sample) and a constant (gravity, the sensor's offset). The friction
    current is the Coulomb term plus the viscous one at ``typical_speed`` (joints,), by default
    the mean commanded speed where the joint moves.

    The inertia's current, which the payload and the arm make differ from robot to robot, goes
    to its own term, so the friction that wear raises is read apart from it."""
    current_q = np.asarray(current_q, dtype=np.float64)
    command = np.asarray(command_velocity, dtype=np.float64)
    friction, speeds = np.zeros(len(command)), np.zeros(len(command))
    for j, (q, v, moving) in enumerate(
        zip(current_q, command, moving_samples(command), strict=True)
    ):
        if moving.sum() < 4:
            continue
        x = np.column_stack([np.sign(v) * moving, v, np.gradient(v), np.ones_like(v)])
        coef = np.linalg.lstsq(x, q, rcond=None)[0]
        speeds[j] = np.abs(v[moving]).mean() if typical_speed is None else typical_speed[j]
        friction[j] = coef[0] + coef[1] * speeds[j]
    return friction, speeds


def ema_alpha(steps: float) -> float:
    """The weight of the newest value in an exponential average over ``steps`` values."""
    return 1.0 - math.exp(-1.0 / steps)


class LevelTracker:
    """One per-joint statistic since the last maintenance: per speed, its RMS over the last
    ``ema_steps`` and ``fast_ema_steps`` periods (exponential averages of its square) and
    its log-ratios to the :class:`ReferenceLevels` reference (0 until that is complete)."""

    def __init__(self, config: FeatureConfig) -> None:
        self.alpha, self.alpha_fast = ema_alpha(config.ema_steps), ema_alpha(config.fast_ema_steps)
        self._reference = ReferenceLevels(config.reference_steps)
        self._slow: dict[float, np.ndarray] = {}
        self._fast: dict[float, np.ndarray] = {}

    def update(
        self, value: np.ndarray, speed: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """Feed one operating period's ``value`` [A]; returns (level, ratio, fast ratio, this
        period's ratio), the ratios 0 and this period's None until the reference is complete."""
        key, square = speed_key(speed), value * value
        slow = ema_update(self._slow.get(key), square, self.alpha)
        fast = ema_update(self._fast.get(key), square, self.alpha_fast)
        self._slow[key], self._fast[key] = slow, fast
        level = np.sqrt(slow)
        reference = self._reference.update(value, speed, 0.0)
        if reference is None:
            zero = np.zeros_like(level)
            return level, zero, zero, None
        return (
            level,
            np.log((level + LEVEL_FLOOR_A) / reference),
            np.log((np.sqrt(fast) + LEVEL_FLOOR_A) / reference),
            np.log((value + LEVEL_FLOOR_A) / reference),
        )


class _ReferencePeriods(Generic[Period, Reference]):
    """Per speed, one statistic's last ``window`` periods and its reference: ``summarise`` of
    the ``steps`` periods at this speed after the first ``skip`` since the last maintenance."""

    def __init__(
        self,
        window: int,
        steps: int,
        skip: int,
        summarise: Callable[[list[Period]], Reference],
    ) -> None:
        self.window, self.steps, self.skip, self.summarise = window, steps, skip, summarise
        self._recent: dict[float, deque[Period]] = {}
        self._seen: dict[float, int] = {}
        self._first: dict[float, list[Period]] = {}
        self._reference: dict[float, Reference] = {}

    def update(self, period: Period, speed: float) -> tuple[list[Period], Reference] | None:
        """Feed one operating period's statistic; returns (the recent periods at this speed,
        oldest first, and the reference), None until the reference is complete."""
        key = speed_key(speed)
        recent = self._recent.setdefault(key, deque(maxlen=self.window))
        recent.append(period)
        if key not in self._reference:
            self._seen[key] = self._seen.get(key, 0) + 1
            if self._seen[key] <= self.skip:
                return None
            first = self._first.setdefault(key, [])
            first.append(period)
            if len(first) < self.steps:
                return None
            self._reference[key] = self.summarise(first)
            del self._first[key]
        return list(recent), self._reference[key]


def ripple_level(periods: list[list[np.ndarray]]) -> np.ndarray:
    """(joints,) :data:`RIPPLE_QUANTILE` of each joint's :func:`moving_changes`, given per
    period, pooled over ``periods`` [A]; 0 for a joint that did not move."""
    pooled = [np.concatenate(changes) for changes in zip(*periods, strict=True)]
    return np.array([np.quantile(x, RIPPLE_QUANTILE) if x.size else 0.0 for x in pooled])


class PooledTracker(Generic[Period]):
    """Per speed, a statistic ``pool`` of the last ``ema_steps`` and ``fast_ema_steps`` periods
    (rounded), and ``reference`` (``pool`` if not given) of the reference periods: the
    ``reference_steps`` periods at this speed since the last maintenance after its first
    ``reference_skip`` (the robot starts from rest, which lowers the low quantiles)."""

    def __init__(
        self,
        config: FeatureConfig,
        pool: Callable[[list[Period]], np.ndarray],
        reference: Callable[[list[Period]], np.ndarray] | None = None,
    ) -> None:
        self.pool = pool
        self.fast_steps = max(1, round(config.fast_ema_steps))
        window = max(self.fast_steps, round(config.ema_steps))
        self._periods = _ReferencePeriods(
            window, config.reference_steps, config.reference_skip, reference or pool
        )

    def update(
        self, period: Period, speed: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Feed one operating period's data; returns the pooled statistic (slow, fast,
        reference), None until the reference is complete."""
        got = self._periods.update(period, speed)
        if got is None:
            return None
        periods, reference = got
        return self.pool(periods), self.pool(periods[-self.fast_steps :]), reference


def quantile_tracker(config: FeatureConfig, quantiles: tuple[float, ...]) -> PooledTracker:
    """A tracker of each joint's absolute filtered current (fed as (joints, n) [A]): its
    (joints, quantiles) ``quantiles`` pooled over the periods [A]; the reference leaves out
    the periods :func:`usual_periods` leaves out."""
    q = np.asarray(quantiles, dtype=np.float64)

    def pooled(periods: list[np.ndarray]) -> np.ndarray:
        return np.quantile(np.concatenate(periods, axis=1), q, axis=1).T

    def reference(first: list[np.ndarray]) -> np.ndarray:
        stacked = np.stack(first)  # (periods, joints, n)
        keep = usual_periods(np.stack([channel_levels(period.T) for period in first]))
        return np.stack([np.quantile(stacked[keep[:, j], j], q) for j in range(keep.shape[1])])

    return PooledTracker(config, pooled, reference)


def ema_update(previous: Any, value: Any, alpha: float) -> Any:
    return value if previous is None else previous + alpha * (value - previous)


class DragTracker:
    """Per speed, each joint's :func:`friction_current` [A] fitted over the last ``ema_steps``
    periods (rounded) and over its reference: the ``reference_steps`` periods at this speed
    after the first :data:`DRAG_REFERENCE_SKIP` since the last maintenance."""

    def __init__(self, config: FeatureConfig) -> None:
        self._periods = _ReferencePeriods(
            max(1, round(config.ema_steps)), config.reference_steps, DRAG_REFERENCE_SKIP, self._fit
        )

    @staticmethod
    def _fit(periods: list[tuple[np.ndarray, np.ndarray]], speed: np.ndarray | None = None):
        q = np.concatenate([p[0] for p in periods], axis=1)
        v = np.concatenate([p[1] for p in periods], axis=1)
        return friction_current(q, v, speed)

    def update(
        self, current_q: np.ndarray, command: np.ndarray, speed: float
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Feed one operating period's filtered q currents and commanded velocities (joints,
        n); returns the (joints,) friction currents (recent, reference) [A], None until the
        reference is complete."""
        got = self._periods.update((current_q, command), speed)
        if got is None:
            return None
        periods, (reference, typical) = got
        return self._fit(periods, typical)[0], reference


__all__ = [
    "DRAG_REFERENCE_SKIP",
    "MOVING_SHARE",
    "RIPPLE_QUANTILE",
    "DragTracker",
    "LevelTracker",
    "PooledTracker",
    "ema_alpha",
    "ema_update",
    "friction_current",
    "moving_changes",
    "moving_samples",
    "quantile_tracker",
    "ripple_level",
]
