"""The spread of a robot of the class: what ``randomize=True`` draws for each episode.

A current-based estimator that works must work across robots of the class, so each episode
may draw its own payload, friction, motor constants, current-loop bandwidths and DC-link
voltage (and, in the sensor bank, each sensor's gain and offset errors).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scara_gym._validation import check_pair
from scara_gym.mechanics.robot import N_JOINTS, PAYLOAD_RANGE_KG
from scara_gym.motor.pmsm import scale_drive

MIN_RANDOM_SCALE = 1e-6  # smallest lower bound of a randomised scale factor


@dataclass(frozen=True)
class RandomizationRanges:
    """Per-episode spread of a robot of the class when ``randomize=True`` (uniform draws)."""

    payload_kg: tuple[float, float] = (0.0, 4.0)
    friction_scale: tuple[float, float] = (0.8, 1.25)
    flux_scale: tuple[float, float] = (0.97, 1.03)
    rotor_inertia_scale: tuple[float, float] = (0.9, 1.1)
    resistance_scale: tuple[float, float] = (0.9, 1.1)
    #: the drives' tuning spread (each drive's current-loop bandwidth)
    current_loop_bandwidth_scale: tuple[float, float] = (0.8, 1.2)
    #: the supply's tolerance (200 V mains -10 % / +5 %, the DC link with it)
    dc_link_scale: tuple[float, float] = (0.9, 1.05)

    def __post_init__(self) -> None:
        check_pair("RandomizationRanges.payload_kg", self.payload_kg, *PAYLOAD_RANGE_KG)
        for name in (
            "friction_scale",
            "flux_scale",
            "rotor_inertia_scale",
            "resistance_scale",
            "current_loop_bandwidth_scale",
            "dc_link_scale",
        ):
            # a scale of zero would leave a joint without friction, torque or inertia
            check_pair(f"RandomizationRanges.{name}", getattr(self, name), MIN_RANDOM_SCALE)


@dataclass(frozen=True)
class DrawnRobot:
    """One robot of the class."""

    payload_kg: float
    friction_scale: np.ndarray  # per joint
    drives: tuple  # JointDrive per joint, with the drawn motor constants
    dc_link_scale: float


def draw_robot(rng: np.random.Generator, ranges: RandomizationRanges, drives: tuple) -> DrawnRobot:
    """One robot of the class: its payload [kg], per-joint friction scale, drives with scaled
    flux linkage, rotor inertia, stator resistance and current-loop bandwidth, and its DC link
    (uniform draws from ``ranges``)."""
    payload_kg = float(rng.uniform(*ranges.payload_kg))
    friction_scale = rng.uniform(*ranges.friction_scale, N_JOINTS)
    scaled = tuple(
        scale_drive(
            d,
            flux_linkage_wb=d.motor.flux_linkage_wb * rng.uniform(*ranges.flux_scale),
            rotor_inertia_kgm2=d.motor.rotor_inertia_kgm2
            * rng.uniform(*ranges.rotor_inertia_scale),
            stator_resistance_ohm=d.motor.stator_resistance_ohm
            * rng.uniform(*ranges.resistance_scale),
        )
        for d in drives
    )
    # drawn after the rest, so a robot's other constants are those of earlier versions
    scaled = tuple(
        scale_drive(
            d,
            current_loop_bandwidth_hz=d.motor.current_loop_bandwidth_hz
            * rng.uniform(*ranges.current_loop_bandwidth_scale),
        )
        for d in scaled
    )
    return DrawnRobot(payload_kg, friction_scale, scaled, float(rng.uniform(*ranges.dc_link_scale)))
