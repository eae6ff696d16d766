"""Heuristic maintenance policies and the oracle.

A policy maps the environment's observation and the previous step's ``info`` to an action; it
is reset at the start of each episode. Only :class:`Oracle` reads ground truth (``info``): it
bounds what any current-based policy can reach.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from predictors.filters import anti_pulse_average
from predictors.reference import ReferenceLevels, channel_levels
from scara_gym.envs.maintenance import ACTION_MAINTAIN, ACTION_NOMINAL, ACTION_SLOW


class Policy(Protocol):
    """What the evaluation and the recorder drive."""

    name: str

    def reset(self) -> None: ...

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> int: ...


def joint_samples(currents: np.ndarray, filter_n: int = 12) -> np.ndarray:
    """One period's EMI-filtered currents (samples, channels) per joint: (4, samples x
    channels of a joint), the channels of a joint (1 RMS, 3 phases or d/q) pooled, joints in
    channel order."""
    filtered = anti_pulse_average(np.asarray(currents, dtype=np.float64), filter_n)
    return filtered.reshape(filtered.shape[0], 4, -1).transpose(1, 0, 2).reshape(4, -1)


def joint_rms_levels(currents: np.ndarray, filter_n: int = 12) -> np.ndarray:
    """Per-joint RMS [A] of one period's EMI-filtered currents (samples, channels)."""
    return channel_levels(joint_samples(currents, filter_n).T)


def _in_maintenance(obs: dict[str, np.ndarray]) -> bool:
    return float(obs["maintenance"][0]) > 0.0


@dataclass
class ConstantAction:
    """Always the same action: run-to-failure (0), always-slow (1), maintain every step (2)."""

    action: int
    name: str = ""

    def __post_init__(self) -> None:
        if self.action not in (ACTION_NOMINAL, ACTION_SLOW, ACTION_MAINTAIN):
            raise ValueError(f"action must be 0, 1 or 2, got {self.action}")
        self.name = (
            self.name or {0: "run_to_failure", 1: "always_slow", 2: "always_maintain"}[self.action]
        )

    def reset(self) -> None:
        return None

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> int:
        return self.action


@dataclass
class FixedInterval:
    """Maintain every ``interval_steps`` steps of operation (time-based preventive maintenance)."""

    interval_steps: int
    name: str = "fixed_interval"
    _since: int = field(default=0, repr=False)

    def __post_init__(self) -> None:
        if self.interval_steps < 1:
            raise ValueError(f"interval_steps must be >= 1, got {self.interval_steps}")

    def reset(self) -> None:
        self._since = 0

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> int:
        if _in_maintenance(obs):
            self._since = 0
            return ACTION_NOMINAL
        self._since += 1
        if self._since >= self.interval_steps:
            self._since = 0
            return ACTION_MAINTAIN
        return ACTION_NOMINAL


@dataclass
class CurrentRMSThreshold:
    """Maintain when a joint's filtered current RMS exceeds ``threshold`` times its own level
    over the first ``reference_steps`` steps after the last maintenance (a self-calibrating
    condition-monitoring rule on the currents alone)."""

    threshold: float
    reference_steps: int = 10
    filter_n: int = 12
    name: str = "rms_threshold"
    _levels: ReferenceLevels = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not self.threshold > 1.0:
            raise ValueError(
                f"threshold must be > 1 (a ratio to the reference level), got {self.threshold}"
            )
        self._levels = ReferenceLevels(self.reference_steps)

    def reset(self) -> None:
        self._levels.reset()

    def level(self, currents: np.ndarray) -> np.ndarray:
        """Per-joint RMS of the EMI-filtered currents of one period."""
        return joint_rms_levels(currents, self.filter_n)

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> int:
        speed = float(obs["speed"][0])
        if _in_maintenance(obs) or speed == 0.0:
            self._levels.reset()
            return ACTION_NOMINAL
        level = self.level(obs["currents"])
        reference = self._levels.update(level, speed, 0.0)
        if reference is not None and np.any(level > self.threshold * reference):
            return ACTION_MAINTAIN
        return ACTION_NOMINAL


@dataclass
class Oracle:
    """Reads the true wear from ``info``: it bounds what a policy on the currents can reach.

    Without a lead time it maintains when any joint's wear reaches ``threshold``. With one
    (``lead_time_s`` > 0: the technician arrives that long after the call) it knows each
    joint's wear rate at each speed and calls when a joint's wear, projected to the
    technician's arrival at the slow speed, reaches ``threshold``. While it waits it runs at
    the nominal speed as long as the wear projected to the arrival at that speed stays below
    ``safe_wear``, and slows down otherwise: slowing a worn joint carries it to the stop.

    A rate is the larger of the last period's change of ``info["health"]`` at that speed and
    its average over the periods since the last maintenance (an exponential one, weight
    ``rate_weight``): the work of one period swings with the phase of the program's cycle,
    and an obstruction's onset must show at once. The slow rate is at least the nominal one
    times ``slow_ratio`` (a joint's work per second falls at most in proportion to its
    speed as friction grows with wear); a nominal rate not seen yet is the slow one over
    ``slow_ratio`` squared. Each guess errs towards more wear.
    """

    threshold: float
    lead_time_s: float = 0.0
    decision_period_s: float = 1.0
    slow_ratio: float = 0.5
    safe_wear: float = 0.97
    rate_weight: float = 0.2
    name: str = "oracle"
    _rates: dict[int, tuple[np.ndarray, np.ndarray]] = field(
        default_factory=dict, init=False, repr=False
    )
    _last: tuple[np.ndarray, int, int] | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        if not 0.0 < self.threshold <= 1.0:
            raise ValueError(f"threshold must lie in (0, 1], got {self.threshold}")
        if not self.lead_time_s >= 0.0:
            raise ValueError(f"lead_time_s must be >= 0 [s], got {self.lead_time_s}")
        if not self.decision_period_s > 0.0:
            raise ValueError(f"decision_period_s must be > 0 [s], got {self.decision_period_s}")
        if not 0.0 < self.slow_ratio <= 1.0:
            raise ValueError(f"slow_ratio must lie in (0, 1], got {self.slow_ratio}")
        if not 0.0 < self.safe_wear <= 1.0:
            raise ValueError(f"safe_wear must lie in (0, 1], got {self.safe_wear}")
        if not 0.0 < self.rate_weight <= 1.0:
            raise ValueError(f"rate_weight must lie in (0, 1], got {self.rate_weight}")

    @classmethod
    def for_env(cls, threshold: float, env: Any, name: str = "oracle") -> Oracle:
        """The oracle of ``env``'s maintenance problem: its lead time, period and speeds."""
        base = env.unwrapped
        config = base.maintenance_config
        return cls(
            threshold,
            lead_time_s=config.lead_time_s,
            decision_period_s=base.decision_period,
            slow_ratio=config.slow_speed / config.nominal_speed,
            name=name,
        )

    def reset(self) -> None:
        self._rates, self._last = {}, None

    def _track(self, wear: np.ndarray, maintenances: int) -> None:
        """The wear rate [1/period] per joint at the speed the last period ran at."""
        if self._last is not None:
            before, done, speed = self._last
            if done != maintenances:
                self._rates = {}
            else:
                last = np.maximum(wear - before, 0.0)
                mean = self._rates.get(speed, (last, last))[1]
                self._rates[speed] = (last, mean + self.rate_weight * (last - mean))

    def _seen(self, speed: int) -> np.ndarray | None:
        """The wear per period seen at ``speed``: the larger of the last and the average."""
        if speed not in self._rates:
            return None
        return np.maximum(*self._rates[speed])

    def _rate(self, speed: int) -> np.ndarray:
        """The wear per period at ``speed`` (:data:`ACTION_NOMINAL` or :data:`ACTION_SLOW`)."""
        nominal, slow = self._seen(ACTION_NOMINAL), self._seen(ACTION_SLOW)
        if speed == ACTION_NOMINAL:
            if nominal is not None:
                return nominal
            return np.zeros(1) if slow is None else slow / self.slow_ratio**2
        floor = None if nominal is None else nominal * self.slow_ratio
        if slow is None or floor is None:
            return next((r for r in (slow, floor) if r is not None), np.zeros(1))
        return np.maximum(slow, floor)

    def _projected(self, wear: np.ndarray, speed: int, seconds: float) -> float:
        """The largest joint wear after ``seconds`` more at ``speed``."""
        return float(np.max(wear + self._rate(speed) * (seconds / self.decision_period_s)))

    def ran(self, action: int) -> None:
        """The action that ran this period, where it differs from the oracle's own (the oracle
        labelling another policy's states): its wear rates are then kept at that speed."""
        if self._last is not None:
            speed = ACTION_SLOW if action == ACTION_SLOW else ACTION_NOMINAL
            self._last = (*self._last[:2], speed)

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> int:
        health = info.get("health")
        if health is None or _in_maintenance(obs):
            self._last = None
            return ACTION_NOMINAL
        wear = np.asarray(health, dtype=np.float64)
        if self.lead_time_s == 0.0:
            return ACTION_MAINTAIN if float(np.max(wear)) >= self.threshold else ACTION_NOMINAL
        self._track(wear, int(info.get("maintenances", 0)))
        call_s = float(info.get("maintenance_call_s", 0.0))
        if call_s <= 0.0:
            calls = self._projected(wear, ACTION_SLOW, self.lead_time_s) >= self.threshold
            action, speed = (ACTION_MAINTAIN, ACTION_NOMINAL) if calls else (ACTION_NOMINAL,) * 2
        elif self._projected(wear, ACTION_NOMINAL, call_s) < self.safe_wear:
            action = speed = ACTION_NOMINAL
        else:
            action = speed = ACTION_SLOW
        self._last = (wear, int(info.get("maintenances", 0)), speed)
        return action
