"""PI current loops of a field-oriented drive, and their reference integration through the limit.

Per axis the PI controller is tuned by pole-zero cancellation, K_p = w_c L and K_i = w_c R, so
the unsaturated closed loop (with decoupling) is first order of bandwidth w_c. The controller
is continuous-time: the limit of a digital loop at PWM rate, far above the physics rate.

The voltage command u* = K_p e + z + decoupling is limited to the inverter's circle with
d-axis priority (u_d first, u_q gets what is left: i_d stays at 0 and the q current meets the
envelope of :func:`scara_gym.motor.inverter.q_current_envelope`). Anti-windup is
back-calculation, dz/dt = K_i e + K_t (u - u*), with tracking gain K_t = K_i / K_p = R / L
(tracking time = integral time): then z - R i follows the same law in and out of saturation,
so the integrator never winds up and the loop leaves the limit as the first-order loop.

The limited loop's reference integrator is :func:`integrate_sequential`: classical RK4 on the
full state, one joint step by step (slow; also the path without decoupling or anti-windup, or
where u_d itself is limited). The fast path of :mod:`scara_gym.motor.electrical`, many flagged
sub-steps at once, is :mod:`scara_gym.motor.saturated_steps`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scara_gym._validation import check_bool, check_choice, check_real

ANTI_WINDUP_MODES = ("back_calculation", "none")
# RK4 micro-step: micro-step * (fastest rate of the loop) at most this; the truncation is
# ~3e-3 of a transient per micro-step, and none in steady state
_RK4_STEP_RATE = 0.8
# the fine reference (tests, benchmarks): 60-120 micro-steps per 960 Hz sub-step, within
# ~3e-5 A of the exact solution; its error sits at the kinks where the limit starts or stops
# binding inside a micro-step (RK4 assumes a smooth right-hand side)
REFERENCE_STEP_RATE = 0.05
# classical RK4 as (weight of the stage's rate, where the next stage evaluates: a fraction of h)
_RK4_STAGES = ((1.0, 0.5), (2.0, 0.5), (2.0, 1.0), (1.0, 0.0))


@dataclass(frozen=True)
class CurrentLoopParams:
    """The drive's d- and q-axis current loops.

    ``bandwidth_hz`` None takes each motor's ``PMSMParams.current_loop_bandwidth_hz``.
    ``anti_windup`` "back_calculation" (tracking gain K_i / K_p) or "none" (the integrator
    keeps integrating in saturation, for comparison). ``decoupling`` feeds the cross-coupling
    and back-EMF voltages forward; without it the loop is integrated step by step (slow: studies
    only).
    """

    bandwidth_hz: float | None = None  # closed-loop bandwidth w_c / 2 pi [Hz]
    anti_windup: str = "back_calculation"
    decoupling: bool = True

    def __post_init__(self) -> None:
        if self.bandwidth_hz is not None:
            check_real(
                "CurrentLoopParams.bandwidth_hz", self.bandwidth_hz, 0.0, low_open=True, unit="Hz"
            )
        check_choice("CurrentLoopParams.anti_windup", self.anti_windup, ANTI_WINDUP_MODES)
        check_bool("CurrentLoopParams.decoupling", self.decoupling)


@dataclass(frozen=True)
class LoopConstants:
    """One joint's plant and controller constants (SI units, floats)."""

    resistance: float  # R [ohm]
    inductance: float  # L [H]
    flux_control: float  # Psi_f the controller's feed-forward assumes [Wb]
    bandwidth: float  # w_c [rad/s]
    voltage_limit: float  # U_DC / sqrt(3) [V]
    decoupling: bool
    anti_windup: bool

    @property
    def kp(self) -> float:
        return self.bandwidth * self.inductance

    @property
    def ki(self) -> float:
        return self.bandwidth * self.resistance


def limit_voltage(ud_star: float, uq_star: float, limit: float) -> tuple[float, float]:
    """The voltage command limited to the circle of radius ``limit``, d axis first."""
    ud = min(max(ud_star, -limit), limit)
    rest = math.sqrt(max(limit * limit - ud * ud, 0.0))
    return ud, min(max(uq_star, -rest), rest)


def integrate_sequential(
    c: LoopConstants,
    state: list[float],
    i_q_ref: np.ndarray,
    omega_e: np.ndarray,
    flux_plant: float,
    dt: float,
    start: int,
    out: tuple[np.ndarray, ...],
    exit_when_unsaturated: bool,
    step_rate: float = _RK4_STEP_RATE,
) -> int:
    """Integrate steps ``start, start + 1, ...`` of one joint; returns the step to go on from.

    ``state`` is [i_d, i_q, z_d, z_q] (updated in place); ``i_q_ref`` and ``omega_e`` are the
    joint's per-step reference [A] and electrical speed [rad/s], held over each step;
    ``flux_plant`` the motor's actual Psi_f [Wb]. ``out`` = (i_d, i_q, u_d, u_q, saturated)
    rows, written at each step's end. With ``exit_when_unsaturated`` it returns after the first
    step in which the limit never bound; otherwise it runs to the end. ``step_rate`` bounds
    micro-step * (the loop's fastest rate) (:data:`REFERENCE_STEP_RATE` for a fine reference).

    With decoupling, a d axis at rest (i_d = z_d = 0) stays at rest while u_d stays inside the
    limit, so such steps integrate the q axis alone (the same equations, a third of the work).
    """
    r, ind, psi_c, lim = c.resistance, c.inductance, c.flux_control, c.voltage_limit
    kp, ki = c.kp, c.ki
    kt = ki / kp if c.anti_windup else 0.0
    dec = 1.0 if c.decoupling else 0.0
    out_id, out_iq, out_ud, out_uq, out_sat = out
    n = len(i_q_ref)
    # the cross-coupling w_e acts too where the limit breaks the decoupling
    rate_bound = c.bandwidth + r / ind + float(np.max(np.abs(omega_e[start:])))
    micro = max(1, math.ceil(dt * rate_bound / step_rate))
    h = dt / micro
    half, sixth = 0.5 * h, h / 6.0
    refs, speeds = i_q_ref.tolist(), omega_e.tolist()
    i_d, i_q, z_d, z_q = state

    def rates(i_d, i_q, z_d, z_q, ref, w):
        ud_star = -kp * i_d + z_d - dec * w * ind * i_q
        uq_star = kp * (ref - i_q) + z_q + dec * w * (ind * i_d + psi_c)
        ud, uq = limit_voltage(ud_star, uq_star, lim)
        return (
            (ud - r * i_d + w * ind * i_q) / ind,
            (uq - r * i_q - w * (ind * i_d + flux_plant)) / ind,
            -ki * i_d + kt * (ud - ud_star),
            ki * (ref - i_q) + kt * (uq - uq_star),
            ud != ud_star or uq != uq_star,
        )

    def q_step(i_q: float, z_q: float, ref: float, w: float) -> tuple[float, float, bool]:
        """One step of the q axis alone (RK4, straight-line code: this is the hot loop)."""
        wl, lim2 = w * ind, lim * lim
        emf_c, emf_p = kp * ref + w * psi_c, w * flux_plant
        saturated = False
        for _ in range(micro):
            i, z = i_q, z_q
            ki_sum = kz_sum = 0.0
            for weight, frac in _RK4_STAGES:
                ud = wl * i
                rest = math.sqrt(lim2 - ud * ud) if lim2 > ud * ud else 0.0
                uq_star = emf_c - kp * i + z
                uq = rest if uq_star > rest else (-rest if uq_star < -rest else uq_star)
                saturated = saturated or uq != uq_star
                di = (uq - r * i - emf_p) / ind
                dz = ki * (ref - i) + kt * (uq - uq_star)
                ki_sum += weight * di
                kz_sum += weight * dz
                if frac:
                    i, z = i_q + frac * h * di, z_q + frac * h * dz
            i_q += sixth * ki_sum
            z_q += sixth * kz_sum
        return i_q, z_q, saturated

    k = start
    while k < n:
        ref, w = refs[k], speeds[k]
        saturated = False
        # the d axis at rest, and u_d = -w L i_q inside the limit for any current the step reaches
        d_at_rest = dec == 1.0 and i_d == 0.0 and z_d == 0.0
        if d_at_rest and abs(w) * ind * (abs(i_q) + abs(ref) + abs(z_q) / kp) < lim:
            i_q, z_q, saturated = q_step(i_q, z_q, ref, w)
        else:
            for _ in range(micro):
                a1, b1, c1, d1, s1 = rates(i_d, i_q, z_d, z_q, ref, w)
                a2, b2, c2, d2, s2 = rates(
                    i_d + half * a1, i_q + half * b1, z_d + half * c1, z_q + half * d1, ref, w
                )
                a3, b3, c3, d3, s3 = rates(
                    i_d + half * a2, i_q + half * b2, z_d + half * c2, z_q + half * d2, ref, w
                )
                a4, b4, c4, d4, s4 = rates(
                    i_d + h * a3, i_q + h * b3, z_d + h * c3, z_q + h * d3, ref, w
                )
                i_d += sixth * (a1 + 2.0 * (a2 + a3) + a4)
                i_q += sixth * (b1 + 2.0 * (b2 + b3) + b4)
                z_d += sixth * (c1 + 2.0 * (c2 + c3) + c4)
                z_q += sixth * (d1 + 2.0 * (d2 + d3) + d4)
                saturated = saturated or s1 or s2 or s3 or s4
        ud_star = -kp * i_d + z_d - dec * w * ind * i_q
        uq_star = kp * (ref - i_q) + z_q + dec * w * (ind * i_d + psi_c)
        ud, uq = limit_voltage(ud_star, uq_star, lim)
        saturated = saturated or ud != ud_star or uq != uq_star
        out_id[k], out_iq[k], out_ud[k], out_uq[k], out_sat[k] = i_d, i_q, ud, uq, saturated
        k += 1
        if exit_when_unsaturated and not saturated:
            break
    state[:] = [i_d, i_q, z_d, z_q]
    return k
