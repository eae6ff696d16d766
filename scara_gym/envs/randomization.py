"""The spread of a robot of the class: what ``randomize=True`` draws for each episode.

A current-based estimator that works must work across robots of the class, so each episode
may draw its own payload, friction and motor constants (and, in the sensor bank, each
sensor's gain and offset errors).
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

    def __post_init__(self) -> None:
        check_pair("RandomizationRanges.payload_kg", self.payload_kg, *PAYLOAD_RANGE_KG)
        for name in ("friction_scale", "flux_scale", "rotor_inertia_scale", "resistance_scale"):
            # a scale of zero would leave a joint without friction, torque or inertia
            check_pair(f"RandomizationRanges.{name}", getattr(self, name), MIN_RANDOM_SCALE)


def draw_robot(
    rng: np.random.Generator, ranges: RandomizationRanges, drives: tuple
) -> tuple[float, np.ndarray, tuple]:
    """One robot of the class: its payload [kg], per-joint friction scale and drives with
    scaled flux linkage, rotor inertia and stator resistance (uniform draws from ``ranges``)."""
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
    return payload_kg, friction_scale, scaled
