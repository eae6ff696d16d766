"""Surface-mounted PMSM joint drives under field-oriented control (i_d = 0).

Stage 4 of the signal chain: from the joint-side force of each servo (MuJoCo's actuator force)
to the motor's q-axis current, the electrical angle and the stator phase currents.

* Motor torque = link torque through the transmission (divided by the efficiency when the
  motor drives the load, multiplied when the load drives the motor, blended through
  standstill, where a held load costs no transmission loss) + rotor inertia and motor-side
  friction + disturbances the current loop compensates (cogging / ripple, and the
  fault-driven bearing ripple).
* ``i_q`` from T_e = 3/2 * n_p * Psi_f * i_q (the study's Eq. 2 with L_d = L_q), limited to the
  drive's peak current; the current loop is a first-order lag of bandwidth
  ``current_loop_bandwidth_hz``, whose time constant (0.4 ms) is far below the ADC period, so
  it enters as its delay.
* ``theta_e = n_p * ratio * q`` and the phase currents by the inverse of the study's Eq. 1.

Currents are amplitudes (peak values of the phase current) unless a name says ``rms``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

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


@dataclass
class MotorOutput:
    """Motor quantities at the ADC's sample instants, arrays (joints, samples)."""

    torque_nm: np.ndarray  # electromagnetic torque demand T_e [N·m]
    i_q_command_a: np.ndarray  # before the current limit
    i_q_a: np.ndarray  # q-axis current (phase amplitude) delivered by the current loop
    i_d_a: np.ndarray
    theta_e_rad: np.ndarray
    omega_e_rad_s: np.ndarray  # electrical speed

    def phase_currents(self) -> np.ndarray:
        """Phase currents (joints, samples, 3) [A]."""
        return dq_to_abc(np.stack((self.i_d_a, self.i_q_a), axis=-1), self.theta_e_rad)


class MotorBank:
    """The four joint motors as one vectorised stage.

    The current loop (first order, time constant tau_c well below the ADC period) is applied as
    its delay: the current at a sample instant t answers the demand at t - tau_c
    (``delay_steps`` physics steps earlier, interpolated by the caller).
    """

    def __init__(self, drives: tuple[JointDrive, ...], physics_dt: float) -> None:
        self.drives = drives
        self.physics_dt = physics_dt

        def column(values) -> np.ndarray:
            # Per-joint constants as (joints, 1): the stage works on (joints, samples) arrays.
            return np.array(values, dtype=float)[:, None]

        m = [d.motor for d in drives]
        t = [d.transmission for d in drives]
        self.ratio = column([x.ratio for x in t])
        self.efficiency = column([x.efficiency for x in t])
        self.pole_pairs = column([x.pole_pairs for x in m])
        self.flux_linkage = column([x.flux_linkage_wb for x in m])
        self.rotor_inertia = column([x.rotor_inertia_kgm2 for x in m])
        self.armature = self.rotor_inertia * self.ratio**2
        self.viscous = column([x.viscous_friction_nms for x in m])
        self.coulomb = column([x.coulomb_friction_nm for x in m])
        self.friction_smoothing = column([x.friction_smoothing_rad_s for x in m])
        self.rated_torque = column([x.rated_torque_nm for x in m])
        self.cogging = column([x.cogging_fraction for x in m]) * self.rated_torque
        self.peak_current = column([x.peak_current_a for x in m])
        tau = column([x.current_loop_time_constant_s for x in m])
        self.delay_steps = np.minimum(tau / physics_dt, 1.0)
        self._log_efficiency = np.log(self.efficiency)
        self._angle_gain = self.pole_pairs * self.ratio
        self._inertia_gain = self.rotor_inertia * self.ratio
        self._speed_to_clip = self.ratio / self.friction_smoothing

    @property
    def torque_constant(self) -> np.ndarray:
        return 1.5 * self.pole_pairs * self.flux_linkage

    def electrical_angle(self, q: np.ndarray) -> np.ndarray:
        """theta_e = n_p * ratio * q [rad]."""
        return self._angle_gain * q

    def transmission_gain(self, link_force: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """Motor torque per unit link force: 1 / (ratio * eta) driving the load, eta / ratio
        driven by it, 1 / ratio at standstill (blended over the friction smoothing speed)."""
        power_flow = np.clip(np.sign(link_force) * qd * self._speed_to_clip, -1.0, 1.0)
        return np.exp(-power_flow * self._log_efficiency) / self.ratio

    def run(
        self,
        delayed: JointMotion,
        q_now: np.ndarray,
        qd_now: np.ndarray,
        flux_scale: np.ndarray | None = None,
        disturbance_nm: np.ndarray | None = None,
    ) -> MotorOutput:
        """Currents at the sample instants.

        ``delayed`` is the motion a current-loop delay before the instants (what the delivered
        current answers); ``q_now``/``qd_now`` give the rotor angle and speed at the instants.
        ``flux_scale`` (joints, 1) scales Psi_f (demagnetisation); ``disturbance_nm`` is extra
        motor-side torque the current loop supplies (a bearing defect's ripple).
        """
        qd, qdd = delayed.qd, delayed.qdd
        link_force = delayed.force - self.armature * qdd
        theta_e = self._angle_gain * q_now
        torque = (
            link_force * self.transmission_gain(link_force, qd)
            + self._inertia_gain * qdd
            + self.viscous * self.ratio * qd
            + self.coulomb * np.clip(self._speed_to_clip * qd, -1.0, 1.0)
            + self.cogging * np.sin(6.0 * theta_e)
        )
        if disturbance_nm is not None:
            torque += disturbance_nm
        kt = self.torque_constant if flux_scale is None else self.torque_constant * flux_scale
        i_q_command = torque / kt
        i_q = np.clip(i_q_command, -self.peak_current, self.peak_current)
        return MotorOutput(
            torque_nm=torque,
            i_q_command_a=i_q_command,
            i_q_a=i_q,
            i_d_a=np.zeros_like(i_q),
            theta_e_rad=theta_e,
            omega_e_rad_s=self._angle_gain * qd_now,
        )
