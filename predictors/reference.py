"""Self-calibration of a robot's currents: levels relative to its own state after maintenance.

Across robots of one class, payload and friction move the current's level as much as wear
does, so an absolute level says little about a robot's condition; its level over the robot's
own level just after its last maintenance does. :class:`ReferenceLevels` keeps that
reference per speed setting: the quadratic mean (RMS) of the first ``reference_steps``
periods' levels after a maintenance stop (the start of an episode counts as one), which is the
RMS over those periods together. A period is not a whole number of cycles, so one period's
level depends on where in the cycle it falls; a median of such levels is biased (by 10 % on a
joint whose torque peaks briefly), the RMS over several cycles is not. Periods louder than
:data:`OUTLIER_RATIO` times the lower quartile of the periods are left out of that RMS: a brief
obstruction's reaction force can make one period ten times as loud as the others, and the RMS
over squares would follow it. The quartile, not the median: on the wrist, whose current is a
few per cent of the sensor's full scale, two EMI spikes of one filter block of opposite
polarity survive the anti-pulse filter, and one period in five reads more than twice as loud
(``studies/reference_levels.py``); three such periods out of five moved a median. The
RMS-threshold baseline, the agents' features and the estimators' self-calibrated input all
take their reference from it, so they agree on what "as after maintenance" means.

:func:`self_calibrate` applies it to an estimator's input: every channel's filtered samples
over that channel's reference RMS [dimensionless], so that 1 means "as loud as after the last
maintenance". Until the reference is complete, the RMS of the periods seen so far stands in.
"""

from __future__ import annotations

import numpy as np

#: Added to a reference level [A] so that a channel that reads zero stays finite when divided.
LEVEL_FLOOR_A = 1e-3
#: A period louder than this times :data:`OUTLIER_ANCHOR_QUANTILE` of the reference periods is
#: an event, not the robot's condition: where in the cycle a period falls moves its level by
#: less than 2.2x over the lower quartile of five periods but in one window in a thousand (the
#: elbow, J2, up to 2.25x; 60 randomised robots, ``studies/reference_levels.py``), while
#: the wrist's EMI-loud periods read 2.3-6x.
OUTLIER_RATIO = 2.2
#: The quantile of the reference periods' levels that :data:`OUTLIER_RATIO` is taken over: the
#: lower quartile, so that the rule holds while up to three periods in four are loud.
OUTLIER_ANCHOR_QUANTILE = 0.25


def speed_key(speed: float) -> float:
    """The speed setting as a dictionary key (rounded, so equal settings compare equal)."""
    return round(float(speed), 4)


class ReferenceLevels:
    """Per speed setting, the RMS of the first ``reference_steps`` operating periods' levels
    since the last maintenance (see the module)."""

    def __init__(self, reference_steps: int) -> None:
        if (
            isinstance(reference_steps, bool)
            or not isinstance(reference_steps, int | np.integer)
            or reference_steps < 1
        ):
            raise ValueError(f"reference_steps must be an integer >= 1, got {reference_steps!r}")
        self.reference_steps = int(reference_steps)
        self.reset()

    def reset(self) -> None:
        """Forget every reference (a maintenance stop: the robot's condition starts afresh)."""
        self._history: dict[float, list[np.ndarray]] = {}
        self._reference: dict[float, np.ndarray] = {}

    def update(self, level: np.ndarray, speed: float, downtime_s: float) -> np.ndarray | None:
        """Feed one period's ``level`` [A] run at ``speed`` with ``downtime_s`` of maintenance
        left; returns the complete reference at this speed (None while it is still forming,
        during a stop and at standstill). A stop resets every reference."""
        if downtime_s > 0.0:
            self.reset()
            return None
        if speed <= 0.0:
            return None
        key = speed_key(speed)
        if key not in self._reference:
            history = self._history.setdefault(key, [])
            history.append(np.asarray(level, dtype=np.float64))
            if len(history) >= self.reference_steps:
                self._reference[key] = quadratic_mean(history) + LEVEL_FLOOR_A
        return self._reference.get(key)

    def provisional(self, speed: float) -> np.ndarray | None:
        """The reference at ``speed`` if complete, else the RMS of the periods seen so far
        (None before the first)."""
        key = speed_key(speed)
        if key in self._reference:
            return self._reference[key]
        history = self._history.get(key)
        if not history:
            return None
        return quadratic_mean(history) + LEVEL_FLOOR_A


def usual_periods(levels: np.ndarray) -> np.ndarray:
    """Which periods (rows of ``levels``: periods x channels, RMS levels) are not louder than
    :data:`OUTLIER_RATIO` times their :data:`OUTLIER_ANCHOR_QUANTILE`, per channel (at least a
    quarter are)."""
    stacked = np.asarray(levels, dtype=np.float64)
    return stacked <= OUTLIER_RATIO * np.quantile(stacked, OUTLIER_ANCHOR_QUANTILE, axis=0)


def quadratic_mean(levels: list[np.ndarray]) -> np.ndarray:
    """The RMS over several periods, from each period's RMS levels (same length each), per
    channel over the :func:`usual_periods`."""
    stacked = np.asarray(levels, dtype=np.float64)
    keep = usual_periods(stacked)
    squares = np.where(keep, stacked * stacked, 0.0)
    return np.sqrt(squares.sum(axis=0) / np.maximum(keep.sum(axis=0), 1))


def channel_levels(filtered: np.ndarray) -> np.ndarray:
    """RMS [A] of each channel of one period's filtered samples (samples, channels)."""
    x = np.asarray(filtered, dtype=np.float64)
    return np.sqrt(np.mean(x * x, axis=0))


def self_calibrate(
    filtered: np.ndarray, speed: float, downtime_s: float, levels: ReferenceLevels
) -> np.ndarray:
    """One period's filtered samples (samples, channels) [A] over each channel's reference RMS
    (updating ``levels``); during a stop or at standstill the samples pass over 1 A."""
    x = np.asarray(filtered, dtype=np.float32)
    levels.update(channel_levels(x), speed, downtime_s)
    reference = levels.provisional(speed)  # None during a stop and at standstill
    if reference is None:
        return x.copy()
    return (x / reference.astype(np.float32)).astype(np.float32)


__all__ = [
    "LEVEL_FLOOR_A",
    "OUTLIER_ANCHOR_QUANTILE",
    "OUTLIER_RATIO",
    "ReferenceLevels",
    "channel_levels",
    "quadratic_mean",
    "self_calibrate",
    "usual_periods",
    "speed_key",
]
