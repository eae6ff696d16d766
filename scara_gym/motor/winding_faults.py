"""Stator winding faults of one surface PMSM under its PI current loops: the currents and torque.

Quasi-static: at each sample the healthy drive's delivered current i_h = i_d + j i_q and the
electrical speed w are held and the faulted drive's periodic steady state at (i_h, w) is
returned (the transient after onset, a few L/R, is not modelled). Complex vectors (dq: d + j q,
alpha-beta: alpha + j beta), amplitude-invariant as in :mod:`scara_gym.motor.transforms`. The
faulted phase k has its axis at gamma_k = 2 pi k / 3; theta' = theta_e - gamma_k.

Assumptions: sinusoidal windings, linear magnetics, no leakage (phase self-inductance 2L/3,
mutual -L/3, so the shorted turns link mu of their phase's flux), floating star point, the
drive's decoupled PI loops (K_p = w_c L, K_i = w_c R), voltage limit not reached.

**Inter-turn short** (fraction mu of phase k's turns shorted through R_f, loop current i_f).
Phase k's MMF current is i_k - mu i_f, so the machine obeys the healthy equations in
m = i - (2/3) mu i_f e^(j gamma_k): u = R m + L dm/dt + e, T = 3/2 n_p Psi Im(m_dq). The
shorted turns: R_f i_f = mu R (i_k - i_f) + mu d(lambda_k)/dt, lambda_k = L Re(m e^(-j gamma_k))
+ Psi cos(theta'). In dq the terminal equation is the healthy one plus
v_f = -(2/3) mu e^(-j theta') (R i_f + L di_f/dt), which the closed loop answers with
i = w_c / (s + w_c) i* - Y(s) v_f, Y(s) = s / ((s + w_c)(R + s L)). With
i_f = Re(F e^(j theta')), v_f sits at DC (rejected: Y(0) = 0) and at -2 w in dq:
i = i_h + I_2 e^(-2j theta'), I_2 = (mu/3) Y(-2jw) conj(Z F), Z = R + jwL; phase k's current
phasor is i_h + conj(I_2), and the loop equation solves to

    F = mu (Z i_h + jw Psi) / (R_f + mu R + (2/3) mu^2 jwL - (mu^2/3) Z^2 Y(2jw)).

**Open phase** (line k open): i_k = 0 and the other two are opposite, Re(i_ab e^(-j gamma_k)) =
0. The dq integrators hold the DC part of the dq current at i_h; the constraint sets the rest:
i = i_h - conj(i_h) e^(-2j theta'), i.e. twice the reference's component along the remaining
winding axis, phase currents sqrt(3) |i_h|, the mean torque kept with a 2 f_e ripple (100 % at
i_d = 0). Near standstill the loop settles there slowly and a real drive's integrators swing by
about K_i |i_h| / (2 |w|) on the open axis; neither is modelled.

Both faults change the stator voltage by (R - jwL) I_2 e^(-2j theta') + v_f (v_f = 0 for an
open phase). ``tests/test_winding_faults.py`` checks the steady state against a time-domain
integration of the phase circuits under the same loop.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from scara_gym._validation import check_choice, check_int, check_real
from scara_gym.motor.pmsm import TWO_PI, PMSMParams
from scara_gym.motor.transforms import dq_to_abc

WINDING_FAULT_KINDS = ("inter_turn", "open_phase")
PHASE_NAMES = ("a", "b", "c")
PHASE_ANGLE_RAD = TWO_PI / 3.0  # between the phase axes a, b, c
_THIRD = 1.0 / 3.0


class WindingFaultLike(Protocol):
    """What the model reads of a fault (:class:`scara_gym.faults.winding.WindingFault`)."""

    kind: str
    phase: int
    shorted_fraction: float
    fault_resistance_ohm: float
    start_s: float


@dataclass
class WindingFaultEffect:
    """The faulted drive's steady state at each sample; arrays of the inputs' shape."""

    i_d_a: np.ndarray  # d-axis line current the phase sensors see [A]
    i_q_a: np.ndarray  # q-axis line current [A]
    phase_currents_a: np.ndarray  # line currents (..., 3) [A]
    fault_current_a: np.ndarray  # i_f in the shorted turns' loop (0 for an open phase) [A]
    torque_nm: np.ndarray  # electromagnetic torque the faulted motor produces [N·m]
    voltage_change_d_v: np.ndarray  # stator voltage minus the healthy drive's, d axis [V]
    voltage_change_q_v: np.ndarray
    positive_sequence_a: np.ndarray  # complex: coefficient of e^(j theta_e) in i_alpha + j i_beta
    negative_sequence_a: np.ndarray  # complex: coefficient of e^(-j theta_e) [A]
    fault_current_amplitude_a: np.ndarray  # |F|, the peak of i_f at the sample's speed [A]

    @property
    def negative_sequence_ratio(self) -> np.ndarray:
        """|I_neg| / |I_pos| (0 where the current is zero)."""
        pos = np.abs(self.positive_sequence_a)
        neg = np.abs(self.negative_sequence_a)
        return np.divide(neg, pos, out=np.zeros_like(neg), where=pos > 0.0)

    def summary(self) -> dict[str, float]:
        """Scalars over the samples, for ``info``: the largest fault-loop current and the mean
        negative-sequence ratio."""
        return {
            "fault_current_peak_a": float(np.max(self.fault_current_amplitude_a, initial=0.0)),
            "negative_sequence_ratio": float(np.mean(self.negative_sequence_ratio))
            if self.negative_sequence_a.size
            else 0.0,
        }


def loop_disturbance_admittance(
    s: np.ndarray, resistance_ohm: float, inductance_h: float, bandwidth_rad_s: float
) -> np.ndarray:
    """Y(s) = s / ((s + w_c)(R + s L)) [A/V]: the dq current a voltage disturbance of complex
    frequency s drives against the decoupled PI loop (K_p = w_c L, K_i = w_c R)."""
    return s / ((s + bandwidth_rad_s) * (resistance_ohm + s * inductance_h))


def winding_fault_currents(
    fault: WindingFaultLike,
    i_d: np.ndarray,
    i_q: np.ndarray,
    theta_e: np.ndarray,
    omega_e: np.ndarray,
    motor: PMSMParams,
    flux_scale: float = 1.0,
    loop_bandwidth_rad_s: float | None = None,
    time_s: np.ndarray | None = None,
) -> WindingFaultEffect:
    """One joint's currents and torque under ``fault``, from its healthy drive's.

    :param i_d, i_q: the healthy drive's delivered dq currents [A] (any shape, broadcast).
    :param theta_e, omega_e: electrical angle [rad] and speed [rad/s] at the samples.
    :param motor: the joint's motor (R, L, Psi_f, n_p).
    :param flux_scale: the plant's Psi_f over the nominal (demagnetisation).
    :param loop_bandwidth_rad_s: the current loops' w_c; None takes the motor's.
    :param time_s: sample times [s]; where given, samples before ``fault.start_s`` are healthy.
    """
    kind = check_choice("fault.kind", fault.kind, WINDING_FAULT_KINDS)
    check_int("fault.phase", fault.phase, 0, len(PHASE_NAMES) - 1)
    scale = check_real("flux_scale", flux_scale, 0.0)
    w_c = (
        TWO_PI * motor.current_loop_bandwidth_hz
        if loop_bandwidth_rad_s is None
        else check_real("loop_bandwidth_rad_s", loop_bandwidth_rad_s, 0.0, low_open=True)
    )
    i_d, i_q, theta, w = np.broadcast_arrays(
        *(np.asarray(x, dtype=float) for x in (i_d, i_q, theta_e, omega_e))
    )
    active = (
        np.ones(theta.shape, dtype=bool)
        if time_s is None
        else np.broadcast_to(np.asarray(time_s, dtype=float) >= fault.start_s, theta.shape)
    )
    r, ind = motor.stator_resistance_ohm, motor.inductance_h
    psi = motor.flux_linkage_wb * scale
    i_h = i_d + 1j * i_q
    gamma = PHASE_ANGLE_RAD * fault.phase
    theta_f = theta - gamma
    rot = np.exp(-2j * theta_f)  # e^(-2j theta'): the negative sequence seen in dq
    z = r + 1j * w * ind
    if kind == "inter_turn":
        mu = np.where(active, fault.shorted_fraction, 0.0)
        y2 = loop_disturbance_admittance(2j * w, r, ind, w_c)
        denominator = (
            fault.fault_resistance_ohm
            + mu * r
            + (2.0 / 3.0) * mu**2 * 1j * w * ind
            - _THIRD * mu**2 * z**2 * y2
        )
        denominator = np.where(active, denominator, 1.0)
        f = mu * (z * i_h + 1j * w * psi) / denominator  # the fault-loop phasor F
        zf = z * f
        i_2 = _THIRD * mu * np.conj(y2) * np.conj(zf)  # Y(-2jw) = conj(Y(2jw))
        v_f = -_THIRD * mu * (zf + np.conj(zf) * rot)
        i_f = np.real(f * np.exp(1j * theta_f))
        mmf_offset = _THIRD * mu * (f + np.conj(f) * rot)  # (2/3) mu i_f e^(-j theta') in dq
    else:
        i_2 = np.where(active, -np.conj(i_h), 0.0)
        f = v_f = mmf_offset = np.zeros_like(i_h)
        i_f = np.zeros_like(theta)
    i_line = i_h + i_2 * rot
    du = (r - 1j * w * ind) * i_2 * rot + v_f
    torque = 1.5 * motor.pole_pairs * psi * np.imag(i_line - mmf_offset)
    return WindingFaultEffect(
        i_d_a=np.real(i_line),
        i_q_a=np.imag(i_line),
        phase_currents_a=dq_to_abc(np.stack((np.real(i_line), np.imag(i_line)), axis=-1), theta),
        fault_current_a=i_f,
        torque_nm=torque,
        voltage_change_d_v=np.real(du),
        voltage_change_q_v=np.imag(du),
        positive_sequence_a=i_h,
        negative_sequence_a=i_2 * np.exp(2j * gamma),
        fault_current_amplitude_a=np.abs(f),
    )
