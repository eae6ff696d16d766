"""Faults of the measuring chain: a phase channel's offset drifts, or the channel drops out."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scara_gym._validation import check_pair, check_real
from scara_gym.sensors.current_sensor import SensorFaultState

FAULT_KINDS = ("drift", "dropout")
PHASE_NAMES = ("a", "b", "c")


@dataclass(frozen=True)
class SensorFaultConfig:
    """Per-episode chance and timing of a sensor fault."""

    probability: float = 0.1
    onset_s: tuple[float, float] = (20.0, 500.0)
    drift_rate_a_per_s: tuple[float, float] = (0.002, 0.01)

    def __post_init__(self) -> None:
        check_real("SensorFaultConfig.probability", self.probability, 0.0, 1.0)
        check_pair("SensorFaultConfig.onset_s", self.onset_s)
        check_pair("SensorFaultConfig.drift_rate_a_per_s", self.drift_rate_a_per_s)


@dataclass
class SensorFault:
    """One sensor fault: ``kind`` on (joint, phase) from ``start_s``."""

    kind: str
    joint: int
    phase: int
    start_s: float
    drift_rate_a_per_s: float = 0.0

    def apply(self, state: SensorFaultState, time_s: float) -> None:
        """Write the fault's effect at ``time_s`` into the sensor bank's fault state."""
        if time_s < self.start_s:
            return
        state.active = True
        if self.kind == "dropout":
            state.dropout[self.joint, self.phase] = True
        else:
            state.drift_a[self.joint, self.phase] = self.drift_rate_a_per_s * (
                time_s - self.start_s
            )

    def info(self) -> dict:
        return {
            "kind": self.kind,
            "joint": f"J{self.joint + 1}",
            "phase": PHASE_NAMES[self.phase],
            "start_s": float(self.start_s),
        }


def draw_sensor_fault(
    config: SensorFaultConfig, n_phases: int, rng: np.random.Generator
) -> SensorFault | None:
    """This episode's sensor fault, on a phase the sensor mode observes, or None."""
    if rng.random() >= config.probability:
        return None
    kind = FAULT_KINDS[int(rng.integers(len(FAULT_KINDS)))]
    return SensorFault(
        kind=kind,
        joint=int(rng.integers(4)),
        phase=int(rng.integers(n_phases)),
        start_s=rng.uniform(*config.onset_s),
        drift_rate_a_per_s=rng.uniform(*config.drift_rate_a_per_s),
    )
