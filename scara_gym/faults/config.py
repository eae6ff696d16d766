"""What can go wrong in an episode: obstructions, wear, sensor and winding faults, switched as a
whole."""

from __future__ import annotations

from dataclasses import dataclass, field

from scara_gym._validation import check_instance, check_real
from scara_gym.faults.obstruction import ObstructionConfig
from scara_gym.faults.sensor_faults import SensorFaultConfig
from scara_gym.faults.wear import WearConfig
from scara_gym.faults.winding import WindingFaultConfig


@dataclass(frozen=True)
class FaultConfig:
    """The episode's fault processes; each part can be switched off on its own.

    ``winding`` comes last, so calls that give the older fields by position keep their meaning.
    """

    obstruction: ObstructionConfig | None = field(default_factory=ObstructionConfig)
    wear: WearConfig | None = field(default_factory=WearConfig)
    sensor: SensorFaultConfig | None = field(default_factory=SensorFaultConfig)
    overcurrent_s: float = 0.5  # saturated current for this long fails the drive
    winding: WindingFaultConfig | None = field(default_factory=WindingFaultConfig)

    def __post_init__(self) -> None:
        check_instance("FaultConfig.obstruction", self.obstruction, ObstructionConfig, True)
        check_instance("FaultConfig.wear", self.wear, WearConfig, True)
        check_instance("FaultConfig.sensor", self.sensor, SensorFaultConfig, True)
        check_instance("FaultConfig.winding", self.winding, WindingFaultConfig, True)
        check_real("FaultConfig.overcurrent_s", self.overcurrent_s, 0.0, low_open=True, unit="s")
