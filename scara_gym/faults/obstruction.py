"""Obstructions: a reaction force or torque opposing a joint's motion, or an object on the path.

A reaction obstruction pushes against one joint for its duration with a force of constant
magnitude that opposes the joint's motion, and, while the joint rests, keeps pushing against
the direction it last moved in (as a preloaded fixture or a hand pushing back would), so the
servo must hold against it: the study's S2/S3 (reaction force on J2 / J4). A contact
obstruction places a compliant object on the transfer path, which the quill strikes and pushes
through.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from scara_gym._validation import ParameterTypeError, check_pair, check_real
from scara_gym.mechanics.robot import JOINT_NAMES
from scara_gym.motor.pmsm import JointDrive

#: The largest reaction obstruction, in multiples of the joint's peak drive force (motor peak
#: torque x transmission ratio). Up to a few times the peak an obstruction is a load the drive
#: can meet, and lose against: it saturates and the overcurrent trip ends the episode (without
#: faults the joint is pushed back, stably). Far beyond, the joint is flung at many times its
#: top speed and MuJoCo's integrator goes unstable, which says nothing about the robot.
MAX_OBSTRUCTION_PEAK_MULTIPLE = 3.0


def joint_index(name: str, option: str = "joint") -> int:
    """Index of a joint name ``"J1"``..``"J4"``; ValueError naming ``option`` otherwise."""
    if not isinstance(name, str) or name not in JOINT_NAMES:
        raise ValueError(f"{option} must be one of {JOINT_NAMES}, got {name!r}")
    return JOINT_NAMES.index(name)


def obstruction_limit(drive: JointDrive) -> float:
    """The largest reaction obstruction on a joint with ``drive`` [N·m; N for J3]:
    :data:`MAX_OBSTRUCTION_PEAK_MULTIPLE` x its motor's peak torque x its transmission ratio."""
    peak_motor_torque = drive.motor.peak_current_a * drive.motor.torque_constant_nm_per_a
    return MAX_OBSTRUCTION_PEAK_MULTIPLE * peak_motor_torque * drive.transmission.ratio


@dataclass(frozen=True)
class ObstructionConfig:
    """Distributions of the episodic obstructions (drawn per episode from the env's RNG)."""

    probability: float = 0.35  # chance that an episode has a reaction obstruction
    joints: tuple[str, ...] = ("J2", "J4")
    onset_s: tuple[float, float] = (20.0, 400.0)
    duration_s: tuple[float, float] = (10.0, 60.0)
    magnitude_fraction: tuple[float, float] = (0.15, 0.4)  # of the joint's rated torque / force
    contact_probability: float = 0.1  # chance of an object on the transfer path
    contact_onset_s: tuple[float, float] = (20.0, 400.0)

    def __post_init__(self) -> None:
        for name in ("probability", "contact_probability"):
            check_real(f"ObstructionConfig.{name}", getattr(self, name), 0.0, 1.0)
        if not isinstance(self.joints, tuple | list):
            raise ParameterTypeError(
                f"ObstructionConfig.joints must be a tuple of joint names such as ('J2', 'J4'), "
                f"got {type(self.joints).__name__} {self.joints!r}"
            )
        for j in self.joints:
            joint_index(j, "ObstructionConfig.joints")
        for name in ("onset_s", "duration_s", "magnitude_fraction", "contact_onset_s"):
            check_pair(f"ObstructionConfig.{name}", getattr(self, name))


def opposing_direction(velocity: np.ndarray, last: float) -> tuple[np.ndarray, float]:
    """Sign of motion per instant, holding the last non-zero sign through rests.

    ``last`` is the sign held from before the first instant; returns the signs and the sign to
    hold afterwards.
    """
    sign = np.sign(velocity)
    index = np.maximum.accumulate(np.where(sign != 0.0, np.arange(sign.size), -1))
    held = np.where(index >= 0, sign[np.maximum(index, 0)], last)
    return held, float(held[-1])


@dataclass
class Obstruction:
    """One obstruction of an episode."""

    kind: str  # "reaction" or "contact"
    joint: int  # the joint it opposes (for a contact: the joint that strikes, J1)
    magnitude: float  # [N·m] or [N]; for a contact, unused
    start_s: float
    end_s: float  # np.inf: until maintenance

    def active(self, time_s: float) -> bool:
        return self.start_s <= time_s < self.end_s

    def info(self, time_s: float) -> dict:
        return {
            "active": self.active(time_s),
            "kind": self.kind,
            "joint": JOINT_NAMES[self.joint],
            "magnitude": float(self.magnitude),
            "start_s": float(self.start_s),
            "end_s": float(self.end_s),
        }


NO_OBSTRUCTION_INFO = {
    "active": False,
    "kind": "none",
    "joint": "none",
    "magnitude": 0.0,
    "start_s": 0.0,
    "end_s": 0.0,
}


def draw_obstructions(
    config: ObstructionConfig, rated_joint_force: np.ndarray, rng: np.random.Generator
) -> list[Obstruction]:
    """This episode's obstructions."""
    drawn: list[Obstruction] = []
    if config.joints and rng.random() < config.probability:
        joint = joint_index(config.joints[int(rng.integers(len(config.joints)))])
        start = rng.uniform(*config.onset_s)
        magnitude = rng.uniform(*config.magnitude_fraction) * rated_joint_force[joint]
        drawn.append(
            Obstruction(
                "reaction", joint, magnitude, start, start + rng.uniform(*config.duration_s)
            )
        )
    if rng.random() < config.contact_probability:
        start = rng.uniform(*config.contact_onset_s)
        drawn.append(Obstruction("contact", 0, 0.0, start, np.inf))
    return drawn


#: Mixed into a seed for the draw of its forced obstruction (:func:`forced_obstruction`).
OBSTRUCTION_STREAM = 1


def check_obstructed_fraction(option: str, value: object) -> float:
    """``value`` as the share of extra episodes with a :func:`forced_obstruction`, in [0, 1];
    ValueError naming ``option`` otherwise."""
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0.0 <= value <= 1.0:
        raise ValueError(f"{option} must be a number in [0, 1], got {value!r}")
    return float(value)


def forced_obstruction(env: Any, seed: int) -> dict[str, Any]:
    """Reset options for ``env`` with one reaction obstruction drawn, for the episode of
    ``seed``, from the environment's own obstruction distributions (joint, magnitude, onset,
    duration) as though the episode's chance of one were 1: for data that must meet the rare
    obstructions (the warm start's teacher runs, the maintenance estimator's recording)."""
    base = env.unwrapped
    faults = base.fault_config
    if faults is None or faults.obstruction is None or not faults.obstruction.joints:
        raise ValueError(
            "obstructed_fraction > 0 needs an environment whose faults include reaction "
            "obstructions (faults.obstruction with joints): a forced obstruction is drawn "
            "from them"
        )
    certain = replace(faults.obstruction, probability=1.0, contact_probability=0.0)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), OBSTRUCTION_STREAM]))
    (drawn,) = draw_obstructions(certain, base.rated_joint_force, rng)
    return {
        "obstruction": {
            "kind": drawn.kind,
            "joint": JOINT_NAMES[drawn.joint],
            "magnitude": float(drawn.magnitude),
            "onset_s": float(drawn.start_s),
            "duration_s": float(drawn.end_s - drawn.start_s),
        }
    }
