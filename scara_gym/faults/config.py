"""What can go wrong in an episode: obstructions, wear and sensor faults, switched as a whole."""

from __future__ import annotations

from dataclasses import dataclass, field

from scara_gym.faults.obstruction import ObstructionConfig
from scara_gym.faults.sensor_faults import SensorFaultConfig
from scara_gym.faults.wear import WearConfig


@dataclass(frozen=True)
class FaultConfig:
    """The episode's fault processes; each part can be switched off on its own."""

    obstruction: ObstructionConfig | None = field(default_factory=ObstructionConfig)
    wear: WearConfig | None = field(default_factory=WearConfig)
    sensor: SensorFaultConfig | None = field(default_factory=SensorFaultConfig)
    overcurrent_s: float = 0.5  # saturated current for this long fails the drive

    def __post_init__(self) -> None:
        if not self.overcurrent_s > 0:
            raise ValueError(f"overcurrent_s must be > 0, got {self.overcurrent_s}")
