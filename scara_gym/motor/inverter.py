"""The PWM inverter's voltage limit and the steady-state torque–speed envelope it sets.

A two-level inverter on a DC link of U_DC volts, modulated by space-vector PWM, can apply any
stator voltage vector up to |u_dq| = U_DC / sqrt(3) (phase peak) in its linear range. With
i_d = 0 the steady-state dq voltages of a surface-mounted PMSM are

    u_d = -w_e L i_q,    u_q = R i_q + w_e Psi_f,

so the limit bounds i_q to the roots of (R^2 + w_e^2 L^2) i_q^2 + 2 R w_e Psi_f i_q
+ w_e^2 Psi_f^2 - U^2 <= 0: the envelope of :func:`q_current_envelope`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scara_gym._validation import check_real
from scara_gym.motor.pmsm import JointDrive, PMSMParams

SQRT3 = np.sqrt(3.0)


@dataclass(frozen=True)
class InverterParams:
    """A two-level SVPWM inverter on a DC link.

    The default, 283 V, is a 200 V AC supply rectified (sqrt(2) * 200 V), as the 200 V
    servo class the motors of :mod:`scara_gym.motor.pmsm` belong to.
    """

    dc_link_v: float = 283.0  # U_DC [V]

    def __post_init__(self) -> None:
        check_real("InverterParams.dc_link_v", self.dc_link_v, 0.0, low_open=True, unit="V")

    @property
    def voltage_limit_v(self) -> float:
        """Largest phase-peak stator voltage |u_dq| in SVPWM's linear range: U_DC / sqrt(3) [V]."""
        return self.dc_link_v / SQRT3


def steady_state_voltage(
    motor: PMSMParams,
    omega_e_rad_s: np.ndarray | float,
    i_q_a: np.ndarray | float,
    i_d_a: np.ndarray | float = 0.0,
    flux_scale: np.ndarray | float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """(u_d, u_q) [V] that hold constant currents at electrical speed ``omega_e_rad_s``.

    ``flux_scale`` scales Psi_f (demagnetisation lowers the back-EMF).
    """
    r, ind = motor.stator_resistance_ohm, motor.inductance_h
    psi = motor.flux_linkage_wb * np.asarray(flux_scale, dtype=float)
    w, i_d, i_q = (np.asarray(x, dtype=float) for x in (omega_e_rad_s, i_d_a, i_q_a))
    return r * i_d - w * ind * i_q, r * i_q + w * (ind * i_d + psi)


def q_current_envelope(
    motor: PMSMParams,
    inverter: InverterParams,
    omega_e_rad_s: np.ndarray | float,
    flux_scale: np.ndarray | float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The steady-state q-axis current range (low, high) [A] the voltage limit allows with i_d = 0.

    Motoring at positive speed is bounded by ``high``, braking by ``low``. Where the back-EMF
    alone exceeds what the limit leaves (no steady state with i_d = 0), both are NaN. The drive's
    current limit is not applied here (see :func:`torque_speed_envelope`).
    """
    r, ind = motor.stator_resistance_ohm, motor.inductance_h
    psi = motor.flux_linkage_wb * np.asarray(flux_scale, dtype=float)
    w = np.asarray(omega_e_rad_s, dtype=float)
    u = inverter.voltage_limit_v
    z2 = r**2 + (w * ind) ** 2
    discriminant = z2 * u**2 - w**4 * ind**2 * psi**2
    root = np.sqrt(np.where(discriminant >= 0.0, discriminant, np.nan))
    return (-r * w * psi - root) / z2, (-r * w * psi + root) / z2


@dataclass
class TorqueSpeedEnvelope:
    """Steady-state motor torque limits against motor speed, arrays (joints, speeds)."""

    motor_speed_rad_s: np.ndarray  # (speeds,)
    motoring_torque_nm: np.ndarray  # largest T_e (positive speed: driving the load)
    braking_torque_nm: np.ndarray  # smallest T_e (negative at positive speed)


def torque_speed_envelope(
    drives: tuple[JointDrive, ...],
    inverter: InverterParams,
    motor_speed_rad_s: np.ndarray,
    flux_scale: np.ndarray | float = 1.0,
) -> TorqueSpeedEnvelope:
    """Each joint motor's achievable electromagnetic torque at each motor speed: the voltage
    envelope of :func:`q_current_envelope` and the drive's peak current, whichever binds.

    ``flux_scale`` is a number or one per joint. Speeds with no steady state give NaN.
    """
    speed = np.asarray(motor_speed_rad_s, dtype=float)
    scale = np.broadcast_to(np.asarray(flux_scale, dtype=float), (len(drives),))
    high, low = [], []
    for drive, s in zip(drives, scale, strict=True):
        m = drive.motor
        lo, hi = q_current_envelope(m, inverter, m.pole_pairs * speed, s)
        kt = m.torque_constant_nm_per_a * s
        high.append(kt * np.minimum(hi, m.peak_current_a))
        low.append(kt * np.maximum(lo, -m.peak_current_a))
    return TorqueSpeedEnvelope(speed, np.array(high), np.array(low))
