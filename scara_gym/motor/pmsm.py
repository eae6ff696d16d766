"""Surface-mounted PMSM joint drives: the motors, their transmissions and what they report.

Stage 4 of the signal chain starts here: the motor and transmission parameters
(:class:`PMSMParams`, :class:`Transmission`, :class:`JointDrive`), the motion MuJoCo hands on
(:class:`JointMotion`) and the motor quantities the sensors sample (:class:`MotorOutput`). The
torque account is :mod:`scara_gym.motor.torque_ledger`, the electrical machine
:mod:`scara_gym.motor.electrical`, both driven by :mod:`scara_gym.motor.motor_bank`.

Currents are amplitudes (peak values of the phase current) unless a name says ``rms``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from scara_gym._validation import check_instance, check_int, check_real
from scara_gym.motor.transforms import dq_to_abc

SQRT2 = np.sqrt(2.0)
TWO_PI = 2.0 * np.pi
_POSITIVE_MOTOR_FIELDS = (
    "rated_power_w",
    "flux_linkage_wb",
    "stator_resistance_ohm",
    "inductance_h",
    "rotor_inertia_kgm2",
    "rated_current_rms_a",
    "peak_current_rms_a",
    "max_speed_rad_s",
    "current_loop_bandwidth_hz",
    "friction_smoothing_rad_s",
)


@dataclass(frozen=True)
class PMSMParams:
    """A surface-mounted permanent-magnet synchronous servo motor (L_d = L_q).

    Defaults are of the 100 W, 200 V low-inertia AC servo class (rated 0.318 N·m at
    3000 rpm, 6000 rpm maximum, 0.84 A rms rated, 2.9 A rms peak).
    """

    rated_power_w: float = 100.0
    pole_pairs: int = 4
    flux_linkage_wb: float = 0.0446  # Psi_f, peak phase flux linkage of the magnets
    stator_resistance_ohm: float = 4.0  # R_s, per phase
    inductance_h: float = 8.0e-3  # L = L_d = L_q
    rotor_inertia_kgm2: float = 0.065e-4
    rated_current_rms_a: float = 0.84
    peak_current_rms_a: float = 2.9
    max_speed_rad_s: float = 6000.0 * TWO_PI / 60.0
    current_loop_bandwidth_hz: float = 400.0
    viscous_friction_nms: float = 2.0e-6  # motor-side, N·m per rad/s
    coulomb_friction_nm: float = 0.004  # motor-side, N·m
    friction_smoothing_rad_s: float = 0.5  # motor speed over which Coulomb friction changes sign
    cogging_fraction: float = 0.005  # 6th-harmonic torque ripple, fraction of rated torque

    def __post_init__(self) -> None:
        check_int("PMSMParams.pole_pairs", self.pole_pairs, 1)
        for name in _POSITIVE_MOTOR_FIELDS:
            check_real(f"PMSMParams.{name}", getattr(self, name), 0.0, low_open=True)
        for name in ("viscous_friction_nms", "coulomb_friction_nm", "cogging_fraction"):
            check_real(f"PMSMParams.{name}", getattr(self, name), 0.0)

    @property
    def torque_constant_nm_per_a(self) -> float:
        """N·m per ampere of q-axis current (amplitude-invariant): 3/2 * n_p * Psi_f."""
        return 1.5 * self.pole_pairs * self.flux_linkage_wb

    @property
    def rated_torque_nm(self) -> float:
        return self.torque_constant_nm_per_a * self.rated_current_rms_a * SQRT2

    @property
    def peak_current_a(self) -> float:
        """Peak q-axis current (phase amplitude) the drive allows."""
        return self.peak_current_rms_a * SQRT2

    @property
    def current_loop_time_constant_s(self) -> float:
        return 1.0 / (TWO_PI * self.current_loop_bandwidth_hz)


def servo_200w() -> PMSMParams:
    """The 200 W class (J1): rated 0.637 N·m, 1.6 A rms, 5.8 A rms peak, 6000 rpm maximum."""
    return PMSMParams(
        rated_power_w=200.0,
        flux_linkage_wb=0.0469,
        stator_resistance_ohm=1.6,
        inductance_h=4.5e-3,
        rotor_inertia_kgm2=0.17e-4,
        rated_current_rms_a=1.6,
        peak_current_rms_a=5.8,
        viscous_friction_nms=4.0e-6,
        coulomb_friction_nm=0.008,
    )


def servo_100w() -> PMSMParams:
    """The 100 W class (J2, J3, J4)."""
    return PMSMParams()


@dataclass(frozen=True)
class Transmission:
    """Motor angle per joint unit (rad/rad for a gearbox, rad/m for a ball screw) and efficiency."""

    ratio: float
    efficiency: float

    def __post_init__(self) -> None:
        check_real("Transmission.ratio", self.ratio, 0.0, low_open=True)
        check_real("Transmission.efficiency", self.efficiency, 0.0, 1.0, low_open=True)

    @classmethod
    def gearbox(cls, ratio: float, efficiency: float) -> Transmission:
        return cls(ratio=ratio, efficiency=efficiency)

    @classmethod
    def ball_screw(cls, lead_m: float, efficiency: float) -> Transmission:
        return cls(ratio=TWO_PI / lead_m, efficiency=efficiency)


@dataclass(frozen=True)
class JointDrive:
    """One joint's motor and transmission."""

    motor: PMSMParams
    transmission: Transmission

    def __post_init__(self) -> None:
        check_instance("JointDrive.motor", self.motor, PMSMParams)
        check_instance("JointDrive.transmission", self.transmission, Transmission)

    @property
    def max_joint_speed(self) -> float:
        """Joint speed [rad/s or m/s] at the motor's maximum speed."""
        return self.motor.max_speed_rad_s / self.transmission.ratio

    @property
    def reflected_inertia(self) -> float:
        """Rotor inertia seen at the joint (MuJoCo ``armature``) [kg·m² or kg]."""
        return self.motor.rotor_inertia_kgm2 * self.transmission.ratio**2

    @property
    def peak_joint_force(self) -> float:
        """Joint torque [N·m] or force [N] at the drive's peak current, motoring."""
        m, t = self.motor, self.transmission
        return m.peak_current_a * m.torque_constant_nm_per_a * t.ratio * t.efficiency


def default_drives() -> tuple[JointDrive, ...]:
    """J1: 200 W + 80:1 gear; J2: 100 W + 50:1; J3: 100 W + 12 mm-lead ball screw; J4: 100 W + 15:1.

    The ratios give the robot's maximum joint speeds at 6000 rpm: 450 °/s, 720 °/s, 1.2 m/s and
    2400 °/s.
    """
    return (
        JointDrive(servo_200w(), Transmission.gearbox(80.0, 0.75)),
        JointDrive(servo_100w(), Transmission.gearbox(50.0, 0.75)),
        JointDrive(servo_100w(), Transmission.ball_screw(0.012, 0.90)),
        JointDrive(servo_100w(), Transmission.gearbox(15.0, 0.80)),
    )


def joint_column(values) -> np.ndarray:
    """Per-joint constants as a (joints, 1) column: the stages work on (joints, steps) arrays."""
    return np.array(values, dtype=float)[:, None]


def scale_drive(drive: JointDrive, **motor_changes: float) -> JointDrive:
    """A copy of ``drive`` with some motor parameters replaced."""
    return replace(drive, motor=replace(drive.motor, **motor_changes))


@dataclass
class JointMotion:
    """Joint motion and servo force, arrays (joints, instants)."""

    q: np.ndarray  # [rad; m for J3]
    qd: np.ndarray
    qdd: np.ndarray
    force: np.ndarray  # servo force at the joint [N·m; N]

    def columns(self, index: np.ndarray | slice) -> JointMotion:
        """The motion at some instants (column ``index``)."""
        return JointMotion(
            self.q[:, index], self.qd[:, index], self.qdd[:, index], self.force[:, index]
        )


@dataclass
class MotorOutput:
    """Motor quantities at the ADC's sample instants, arrays (joints, samples)."""

    torque_nm: np.ndarray  # electromagnetic torque demand T_e [N·m]
    i_q_command_a: np.ndarray  # the demand as q current, before the drive's limits
    i_q_a: np.ndarray  # q-axis current (phase amplitude) delivered by the current loop
    i_d_a: np.ndarray
    theta_e_rad: np.ndarray
    omega_e_rad_s: np.ndarray  # electrical speed
    u_d_v: np.ndarray | None = None  # stator voltage the inverter applies (phase peak) [V]
    u_q_v: np.ndarray | None = None
    terms: Any = None  # the torque ledger's terms (scara_gym.motor.torque_ledger.TorqueTerms)
    #: a winding fault's negative sequence: the complex coefficient of e^(-j theta_e) in
    #: i_alpha + j i_beta [A] (None for a healthy motor)
    negative_sequence_a: np.ndarray | None = None

    def phase_currents(self) -> np.ndarray:
        """Phase currents (joints, samples, 3) [A]."""
        return dq_to_abc(np.stack((self.i_d_a, self.i_q_a), axis=-1), self.theta_e_rad)
