"""The supervisory layer: speed levels, maintenance, and the reward of the maintenance problem."""

from __future__ import annotations

from dataclasses import dataclass

ACTION_NOMINAL = 0
ACTION_SLOW = 1
ACTION_MAINTAIN = 2
ACTION_MEANINGS = ("run at nominal speed", "slow down", "flag maintenance")


@dataclass(frozen=True)
class MaintenanceConfig:
    """Speeds the actions select, and what a maintenance stop costs in time."""

    nominal_speed: float = 1.0  # fraction of each joint's maximum speed
    slow_speed: float = 0.5
    downtime_s: float = 30.0
    healthy_wear: float = 0.3  # below this on every joint, with nothing else wrong: a false alarm

    def __post_init__(self) -> None:
        for name in ("nominal_speed", "slow_speed"):
            v = getattr(self, name)
            if not 0.0 < v <= 1.0:
                raise ValueError(f"{name} must lie in (0, 1] (fraction of maximum speed), got {v}")
        if not self.downtime_s >= 0:
            raise ValueError(f"downtime_s must be >= 0, got {self.downtime_s}")
        if not 0.0 <= self.healthy_wear <= 1.0:
            raise ValueError(f"healthy_wear must lie in [0, 1], got {self.healthy_wear}")


@dataclass(frozen=True)
class RewardWeights:
    """Reward = throughput * cycles done - maintenance cost per stop - failure cost on failure."""

    throughput_per_cycle: float = 1.0
    maintenance_cost: float = 10.0
    failure_cost: float = 200.0

    def __post_init__(self) -> None:
        for name in ("throughput_per_cycle", "maintenance_cost", "failure_cost"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
