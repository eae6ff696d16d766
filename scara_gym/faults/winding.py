"""Stator winding faults drawn per episode: an inter-turn short in one phase of a motor, or an
open phase.

Which fault an episode gets and when; what it does to the currents and the torque is
:func:`scara_gym.motor.winding_faults.winding_fault_currents`. A fault, once started, stays
for the episode (a winding does not heal; maintenance replaces the motor).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scara_gym._validation import check_choice, check_int, check_pair, check_real
from scara_gym.mechanics.robot import JOINT_NAMES
from scara_gym.motor.winding_faults import PHASE_NAMES, WINDING_FAULT_KINDS


@dataclass(frozen=True)
class WindingFaultConfig:
    """Per-episode chance, timing and severity of a winding fault.

    ``shorted_fraction`` and ``fault_resistance_ohm`` are the uniform ranges of an inter-turn
    short's shorted-turn fraction (in (0, 1)) and fault-loop resistance [ohm];
    ``open_phase_share`` is the share of the drawn faults that are an open phase instead.
    The default ranges run from an incipient short (1 % of the turns through 2 ohm: a loop
    current of about 0.6 A and a negative-sequence ratio below 0.1 % on a 100 W motor at
    6000 rpm) to a developed one (10 % through 0.2 ohm: some 19 A in the loop, a ratio near
    25 % and about half the torque lost at 6000 rpm and 1.2 A).
    """

    probability: float = 0.05
    onset_s: tuple[float, float] = (20.0, 500.0)
    shorted_fraction: tuple[float, float] = (0.01, 0.1)
    fault_resistance_ohm: tuple[float, float] = (0.2, 2.0)
    open_phase_share: float = 0.2

    def __post_init__(self) -> None:
        check_real("WindingFaultConfig.probability", self.probability, 0.0, 1.0)
        check_pair("WindingFaultConfig.onset_s", self.onset_s)
        low, high = check_pair("WindingFaultConfig.shorted_fraction", self.shorted_fraction)
        if not 0.0 < low <= high < 1.0:
            raise ValueError(
                "WindingFaultConfig.shorted_fraction must satisfy 0 < low <= high < 1, got "
                f"{self.shorted_fraction!r}"
            )
        check_pair("WindingFaultConfig.fault_resistance_ohm", self.fault_resistance_ohm)
        check_real("WindingFaultConfig.open_phase_share", self.open_phase_share, 0.0, 1.0)


@dataclass(frozen=True)
class WindingFault:
    """One winding fault: ``kind`` in phase ``phase`` (0..2 for a, b, c) of joint ``joint``'s
    motor from ``start_s`` on. ``shorted_fraction`` and ``fault_resistance_ohm`` describe an
    inter-turn short and stay 0 for an open phase."""

    kind: str
    joint: int
    phase: int
    shorted_fraction: float = 0.0
    fault_resistance_ohm: float = 0.0  # R_f [ohm]
    start_s: float = 0.0

    def __post_init__(self) -> None:
        check_choice("WindingFault.kind", self.kind, WINDING_FAULT_KINDS)
        check_int("WindingFault.joint", self.joint, 0, len(JOINT_NAMES) - 1)
        check_int("WindingFault.phase", self.phase, 0, len(PHASE_NAMES) - 1)
        check_real("WindingFault.start_s", self.start_s, 0.0, unit="s")
        if self.kind == "inter_turn":
            check_real(
                "WindingFault.shorted_fraction",
                self.shorted_fraction,
                0.0,
                1.0,
                low_open=True,
                high_open=True,
            )
            check_real(
                "WindingFault.fault_resistance_ohm", self.fault_resistance_ohm, 0.0, unit="ohm"
            )
        elif self.shorted_fraction != 0.0 or self.fault_resistance_ohm != 0.0:
            raise ValueError(
                "WindingFault.shorted_fraction and fault_resistance_ohm apply to an inter_turn "
                f"fault only and must be 0 for an open_phase, got {self.shorted_fraction!r} and "
                f"{self.fault_resistance_ohm!r}"
            )

    def active(self, time_s: np.ndarray | float) -> np.ndarray | bool:
        """Whether the fault is present at ``time_s`` (an array gives an array)."""
        started = np.asarray(time_s, dtype=float) >= self.start_s
        return bool(started) if started.ndim == 0 else started

    def info(self) -> dict:
        out = {
            "kind": self.kind,
            "joint": JOINT_NAMES[self.joint],
            "phase": PHASE_NAMES[self.phase],
            "start_s": float(self.start_s),
        }
        if self.kind == "inter_turn":
            out["shorted_fraction"] = float(self.shorted_fraction)
            out["fault_resistance_ohm"] = float(self.fault_resistance_ohm)
        return out


def draw_winding_fault(config: WindingFaultConfig, rng: np.random.Generator) -> WindingFault | None:
    """This episode's winding fault on a uniformly drawn joint and phase, or None.

    Every field is drawn whatever the kind, so the rest of the episode's draws do not depend
    on it.
    """
    if rng.random() >= config.probability:
        return None
    open_phase = rng.random() < config.open_phase_share
    joint = int(rng.integers(len(JOINT_NAMES)))
    phase = int(rng.integers(len(PHASE_NAMES)))
    start = float(rng.uniform(*config.onset_s))
    shorted = float(rng.uniform(*config.shorted_fraction))
    resistance = float(rng.uniform(*config.fault_resistance_ohm))
    if open_phase:
        return WindingFault("open_phase", joint, phase, start_s=start)
    return WindingFault("inter_turn", joint, phase, shorted, resistance, start)
