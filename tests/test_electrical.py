"""The electrical machine: dq voltage equations, PI current loops, the inverter's voltage limit."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from scara_gym.motor.current_loop import CurrentLoopParams
from scara_gym.motor.electrical import ElectricalBank
from scara_gym.motor.inverter import (
    InverterParams,
    q_current_envelope,
    steady_state_voltage,
    torque_speed_envelope,
)
from scara_gym.motor.pmsm import TWO_PI, default_drives
from scara_gym.motor.transforms import dq_to_abc

DT = 1.0 / 960.0  # the environment's default physics step [s]
DRIVES = default_drives()
MOTORS = [d.motor for d in DRIVES]
R = np.array([m.stator_resistance_ohm for m in MOTORS])[:, None]
L = np.array([m.inductance_h for m in MOTORS])[:, None]
PSI = np.array([m.flux_linkage_wb for m in MOTORS])[:, None]
W_C = TWO_PI * np.array([m.current_loop_bandwidth_hz for m in MOTORS])[:, None]
HALF_SPEED_E = 0.5 * MOTORS[0].max_speed_rad_s * MOTORS[0].pole_pairs  # 3000 rpm [rad/s]
LOW_LINK = InverterParams(dc_link_v=240.0)  # a sagging DC link, where the limit binds at speed


def constant(value, steps: int, joints: int = 4) -> np.ndarray:
    return np.full((joints, steps), float(value))


def step_times(steps: int) -> np.ndarray:
    return DT * np.arange(1, steps + 1)


def test_unsaturated_step_response_is_first_order_with_the_loop_bandwidth():
    bank = ElectricalBank(DRIVES, DT)
    out = bank.run(constant(1.5, 200), constant(HALF_SPEED_E, 200))
    expected = 1.5 * (1.0 - np.exp(-W_C * step_times(200)))
    np.testing.assert_allclose(out.i_q_a, expected, rtol=0, atol=1.5e-6)
    np.testing.assert_array_equal(out.i_d_a, 0.0)
    assert not out.voltage_saturated.any()


def test_voltages_satisfy_the_dq_voltage_equations_where_unsaturated():
    bank = ElectricalBank(DRIVES, DT)
    ref, steps = 1.5, 200
    out = bank.run(constant(ref, steps), constant(HALF_SPEED_E, steps))
    t = step_times(steps)
    i_q = ref * (1.0 - np.exp(-W_C * t))
    di_q = ref * W_C * np.exp(-W_C * t)  # the exact derivative of the first-order response
    u_d = -HALF_SPEED_E * L * i_q  # i_d = 0, di_d/dt = 0
    u_q = R * i_q + L * di_q + HALF_SPEED_E * PSI
    np.testing.assert_allclose(out.u_d_v, u_d, rtol=1e-9)
    np.testing.assert_allclose(out.u_q_v, u_q, rtol=1e-9)


def continuous_loop(
    j: int, flux_scale: float, limit: float, anti_windup: bool
) -> tuple[callable, float]:
    """An independent statement of the continuous-time loop of joint j: plant, PI with
    decoupling, voltage limit with d-axis priority, back-calculation (tracking gain R/L)."""
    r, ind, psi = R[j, 0], L[j, 0], PSI[j, 0]
    kp, ki = W_C[j, 0] * ind, W_C[j, 0] * r
    kt = r / ind if anti_windup else 0.0

    def rates(t, x, ref, w):
        i_d, i_q, z_d, z_q = x
        ud_star = -kp * i_d + z_d - w * ind * i_q
        uq_star = kp * (ref - i_q) + z_q + w * (ind * i_d + psi)
        ud = np.clip(ud_star, -limit, limit)
        rest = np.sqrt(max(limit**2 - ud**2, 0.0))
        uq = np.clip(uq_star, -rest, rest)
        return [
            (ud - r * i_d + w * ind * i_q) / ind,
            (uq - r * i_q - w * (ind * i_d + flux_scale * psi)) / ind,
            -ki * i_d + kt * (ud - ud_star),
            ki * (ref - i_q) + kt * (uq - uq_star),
        ]

    return rates


def integrate_reference(rates, refs, speeds) -> np.ndarray:
    """q-axis current at each step's end, the references and speeds held over each step."""
    x = np.zeros(4)
    i_q = []
    for ref, w in zip(refs, speeds, strict=True):
        sol = solve_ivp(rates, (0.0, DT), x, args=(ref, w), rtol=1e-11, atol=1e-12, method="DOP853")
        x = sol.y[:, -1]
        i_q.append(x[1])
    return np.array(i_q)


def test_closed_form_matches_numerical_integration_with_varying_speed_and_demagnetisation():
    steps = 40
    k = np.arange(steps)
    refs = 2.0 * np.sin(0.3 * k) + 0.5
    speeds = HALF_SPEED_E * (0.2 + k / steps)
    bank = ElectricalBank(DRIVES, DT)
    out = bank.run(np.tile(refs, (4, 1)), np.tile(speeds, (4, 1)), flux_scale=np.full(4, 0.9))
    assert not out.voltage_saturated.any()
    rates = continuous_loop(1, 0.9, LOW_LINK.voltage_limit_v * 10, anti_windup=True)
    np.testing.assert_allclose(out.i_q_a[1], integrate_reference(rates, refs, speeds), atol=1e-7)


def test_saturated_stretch_matches_numerical_integration_of_the_limited_loop():
    steps = 30
    speeds = np.full(steps, 2.0 * HALF_SPEED_E)
    refs = np.where(np.arange(steps) < 20, 8.0, 2.0)
    bank = ElectricalBank(DRIVES[:1], DT, inverter=LOW_LINK)
    out = bank.run(refs[None, :], speeds[None, :])
    assert out.voltage_saturated[0, :20].all()
    rates = continuous_loop(0, 1.0, LOW_LINK.voltage_limit_v, anti_windup=True)
    np.testing.assert_allclose(out.i_q_a[0], integrate_reference(rates, refs, speeds), atol=5e-3)


@pytest.mark.parametrize("flux_scale", [1.0, 0.8])
def test_steady_state_matches_the_closed_form_solution(flux_scale):
    ref, speed = 2.0, 1.6 * HALF_SPEED_E
    bank = ElectricalBank(DRIVES, DT)
    out = bank.run(constant(ref, 480), constant(speed, 480), flux_scale=np.full(4, flux_scale))
    # steady state: di/dt = 0, i_d = 0, i_q = ref; the back-EMF with the plant's flux linkage
    np.testing.assert_allclose(out.i_q_a[:, -1], ref, rtol=1e-12)
    np.testing.assert_allclose(out.u_d_v[:, -1], -speed * L[:, 0] * ref, rtol=1e-9)
    u_q = R[:, 0] * ref + speed * flux_scale * PSI[:, 0]
    np.testing.assert_allclose(out.u_q_v[:, -1], u_q, rtol=1e-9)
    for j, m in enumerate(MOTORS):
        u_d_ss, u_q_ss = steady_state_voltage(m, speed, ref, flux_scale=flux_scale)
        np.testing.assert_allclose((out.u_d_v[j, -1], out.u_q_v[j, -1]), (u_d_ss, u_q_ss))


def test_without_decoupling_the_steady_state_is_the_same():
    ref, speed = 2.0, HALF_SPEED_E
    bank = ElectricalBank(DRIVES[:2], DT, loop=CurrentLoopParams(decoupling=False))
    out = bank.run(constant(ref, 200, 2), constant(speed, 200, 2))
    np.testing.assert_allclose(out.i_q_a[:, -1], ref, rtol=1e-6)
    np.testing.assert_allclose(out.i_d_a[:, -1], 0.0, atol=1e-6)
    np.testing.assert_allclose(out.u_q_v[:, -1], R[:2, 0] * ref + speed * PSI[:2, 0], rtol=1e-6)


def test_where_the_voltage_limit_binds_the_current_meets_the_envelope():
    speed = 2.0 * HALF_SPEED_E  # 6000 rpm
    bank = ElectricalBank(DRIVES, DT, inverter=LOW_LINK)
    reference = constant(100.0, 480)  # limited to each motor's peak current
    out = bank.run(reference, constant(speed, 480))
    for j, m in enumerate(MOTORS):
        _, high = q_current_envelope(m, LOW_LINK, speed)
        assert high < m.peak_current_a
        assert out.i_q_a[j, -1] == pytest.approx(high, rel=0.01)
        assert out.i_q_a[j, -1] < out.i_q_reference_a[j, -1]
    np.testing.assert_allclose(
        np.hypot(out.u_d_v[:, -1], out.u_q_v[:, -1]), LOW_LINK.voltage_limit_v
    )
    assert (out.saturated_fraction > 0.9).all()


def test_below_the_envelope_the_reference_is_tracked():
    speed = 0.5 * HALF_SPEED_E
    bank = ElectricalBank(DRIVES, DT, inverter=LOW_LINK)
    out = bank.run(constant(100.0, 480), constant(speed, 480))
    peak = np.array([m.peak_current_a for m in MOTORS])
    for j, m in enumerate(MOTORS):
        assert q_current_envelope(m, LOW_LINK, speed)[1] > peak[j]
    np.testing.assert_allclose(out.i_q_a[:, -1], peak, rtol=1e-9)


def test_torque_speed_envelope_falls_where_the_voltage_limit_bites():
    speeds = np.linspace(0.0, MOTORS[0].max_speed_rad_s, 61)
    env = torque_speed_envelope(DRIVES, LOW_LINK, speeds)
    for j, m in enumerate(MOTORS):
        peak_torque = m.torque_constant_nm_per_a * m.peak_current_a
        assert env.motoring_torque_nm[j, 0] == pytest.approx(peak_torque)
        assert env.motoring_torque_nm[j, -1] < peak_torque
        assert np.all(np.diff(env.motoring_torque_nm[j]) <= 1e-12)
        # braking at positive speed: the resistive drop opposes the back-EMF, so it is limited less
        assert np.all(-env.braking_torque_nm[j] >= env.motoring_torque_nm[j])
    # the motor's nominal 283 V link leaves full torque up to its maximum speed
    full = torque_speed_envelope(DRIVES, InverterParams(), speeds)
    peak = [m.torque_constant_nm_per_a * m.peak_current_a for m in MOTORS]
    np.testing.assert_allclose(full.motoring_torque_nm[:, -1], peak)


def test_envelope_is_empty_where_the_back_emf_alone_exceeds_the_limit():
    m = MOTORS[1]
    speed = 1.2 * LOW_LINK.voltage_limit_v / m.flux_linkage_wb
    low, high = q_current_envelope(m, LOW_LINK, speed)
    assert np.isnan(low) and np.isnan(high)


def test_after_a_saturated_stretch_the_current_recovers_without_overshoot():
    speed = constant(2.0 * HALF_SPEED_E, 96, 1)
    results = {}
    for mode in ("back_calculation", "none"):
        bank = ElectricalBank(
            DRIVES[:1], DT, inverter=LOW_LINK, loop=CurrentLoopParams(anti_windup=mode)
        )
        saturated = bank.run(constant(8.0, 96, 1), speed)
        assert saturated.voltage_saturated.all()
        lower = 0.8 * saturated.i_q_a[0, -1]
        results[mode] = (lower, bank.run(constant(lower, 96, 1), speed).i_q_a[0])
    lower, i_q = results["back_calculation"]
    # the stated bound: no undershoot past 1e-6 of the new reference, settled within 10 steps
    assert i_q.min() >= lower * (1.0 - 1e-6)
    assert np.all(np.diff(i_q) <= 1e-9)
    assert abs(i_q[10] - lower) < 1e-6 * lower
    lower, wound_up = results["none"]
    assert wound_up[10] > 1.2 * lower  # the wound-up integrator holds the current at the limit


def test_phase_currents_of_the_delivered_dq_sum_to_zero():
    bank = ElectricalBank(DRIVES, DT, inverter=LOW_LINK)
    steps = 240
    speed = constant(2.0 * HALF_SPEED_E, steps)
    out = bank.run(constant(100.0, steps), speed)
    theta = np.cumsum(speed, axis=1) * DT
    abc = out.phase_currents(theta)
    assert abc.shape == (4, steps, 3)
    np.testing.assert_allclose(abc.sum(axis=-1), 0.0, atol=1e-12)
    dq = np.stack((out.i_d_a, out.i_q_a), axis=-1)
    np.testing.assert_allclose(abc, dq_to_abc(dq, theta))


def test_state_carries_over_between_periods():
    whole = ElectricalBank(DRIVES, DT).run(constant(1.0, 20), constant(HALF_SPEED_E, 20))
    split = ElectricalBank(DRIVES, DT)
    first = split.run(constant(1.0, 10), constant(HALF_SPEED_E, 10))
    second = split.run(constant(1.0, 10), constant(HALF_SPEED_E, 10))
    np.testing.assert_allclose(np.hstack((first.i_q_a, second.i_q_a)), whole.i_q_a, rtol=1e-14)


@pytest.mark.parametrize(
    ("build", "field"),
    [
        (lambda: InverterParams(dc_link_v=0.0), "dc_link_v"),
        (lambda: InverterParams(dc_link_v=float("nan")), "dc_link_v"),
        (lambda: CurrentLoopParams(bandwidth_hz=-400.0), "bandwidth_hz"),
        (lambda: CurrentLoopParams(anti_windup="clamp"), "anti_windup"),
        (lambda: CurrentLoopParams(decoupling="yes"), "decoupling"),
        (lambda: ElectricalBank(DRIVES, 0.0), "physics_dt"),
        (lambda: ElectricalBank(DRIVES, DT).run(np.zeros((4, 5)), np.zeros((4, 6))), "omega_e"),
    ],
)
def test_bad_parameters_raise_value_error_naming_the_field(build, field):
    with pytest.raises(ValueError, match=field):
        build()
