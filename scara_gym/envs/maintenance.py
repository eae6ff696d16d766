"""The supervisory layer: speed levels, maintenance, and the reward of the maintenance problem."""

from __future__ import annotations

from dataclasses import dataclass

from scara_gym._validation import check_real

ACTION_NOMINAL = 0
ACTION_SLOW = 1
ACTION_MAINTAIN = 2
ACTION_MEANINGS = ("run at nominal speed", "slow down", "flag maintenance")


@dataclass(frozen=True)
class MaintenanceConfig:
    """Speeds the actions select, and what a maintenance costs in time.

    ``lead_time_s``: flagging maintenance calls a technician, who arrives that long after the
    flag; the robot works on meanwhile, at the speed the actions select, and the stop of
    ``downtime_s`` starts on arrival. Slowing a worn joint down can then carry it to the stop.
    0 starts the stop at the flag.
    """

    nominal_speed: float = 1.0  # fraction of each joint's maximum speed
    slow_speed: float = 0.5
    downtime_s: float = 30.0
    healthy_wear: float = 0.3  # below this on every joint, with nothing else wrong: a false alarm
    lead_time_s: float = 60.0

    def __post_init__(self) -> None:
        for name in ("nominal_speed", "slow_speed"):
            check_real(
                f"MaintenanceConfig.{name}",
                getattr(self, name),
                0.0,
                1.0,
                low_open=True,
                unit="(fraction of maximum speed)",
            )
        check_real("MaintenanceConfig.downtime_s", self.downtime_s, 0.0, unit="s")
        check_real("MaintenanceConfig.lead_time_s", self.lead_time_s, 0.0, unit="s")
        check_real("MaintenanceConfig.healthy_wear", self.healthy_wear, 0.0, 1.0)


@dataclass(frozen=True)
class RewardWeights:
    """Reward = throughput * cycles done - maintenance cost per stop - failure cost on failure."""

    throughput_per_cycle: float = 1.0
    maintenance_cost: float = 10.0
    failure_cost: float = 200.0

    def __post_init__(self) -> None:
        for name in ("throughput_per_cycle", "maintenance_cost", "failure_cost"):
            check_real(f"RewardWeights.{name}", getattr(self, name), 0.0)
