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
    """Reads the true wear from ``info`` and maintains when any joint reaches ``threshold``."""

    threshold: float
    name: str = "oracle"

    def __post_init__(self) -> None:
        if not 0.0 < self.threshold <= 1.0:
            raise ValueError(f"threshold must lie in (0, 1], got {self.threshold}")

    def reset(self) -> None:
        return None

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> int:
        if _in_maintenance(obs):
            return ACTION_NOMINAL
        health = info.get("health")
        if health is not None and float(np.max(health)) >= self.threshold:
            return ACTION_MAINTAIN
        return ACTION_NOMINAL
