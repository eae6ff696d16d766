"""The electrical machine: dq voltage equations, PI current loops, the inverter's voltage limit."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import scara_gym.motor.electrical as electrical
from scara_gym.motor.current_loop import CurrentLoopParams
from scara_gym.motor.electrical import ElectricalBank
from scara_gym.motor.inverter import (
    InverterParams,
    q_current_envelope,
    steady_state_voltage,
    torque_speed_envelope,
)
from scara_gym.motor.pmsm import TWO_PI, default_drives
from scara_gym.motor.saturated_steps import SubSteps, solve_sub_steps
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
PEAK = np.array([m.peak_current_a for m in MOTORS])
TOP_SPEED_E = np.array([m.pole_pairs * m.max_speed_rad_s for m in MOTORS])  # 6000 rpm [rad/s]
# The fast path through the voltage limit against the exact solution, per sub-step: 1e-6 A
# is ~2.5e-7 of the peak current, 5000x below the Hall sensor's noise (5 mA rms) and ~9000x
# below one ADC step (9.4 mA), while the current moves by up to amperes in one 1.04 ms
# sub-step where the limit binds (the RK4 fallback it replaces erred by up to 2e-3 A there).
FAST_PATH_TOLERANCE_A = 1e-6
# the RK4 reference integrator (REFERENCE_STEP_RATE) itself errs by up to ~3e-5 A, at the kinks
# where the limit starts or stops binding inside a micro-step
REFERENCE_TOLERANCE_A = 5e-5
VOLTS_PER_AMP = 40.0  # bounds |R - K_p| + w_e L of these motors up to 6000 rpm [V/A]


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
    exact = integrate_reference(rates, np.minimum(refs, PEAK[0]), speeds)
    # the stretch (from rest to the envelope), and the recovery after it
    np.testing.assert_allclose(out.i_q_a[0], exact, rtol=0, atol=FAST_PATH_TOLERANCE_A)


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


def no_reference_steps(monkeypatch) -> None:
    """Make any step through the reference integrator fail the test (the fast path must hold)."""

    def refuse(*args, **kwargs):
        raise AssertionError("a step went through the reference integrator")

    monkeypatch.setattr(electrical, "integrate_sequential", refuse)


def test_isolated_saturated_steps_at_full_speed_match_numerical_integration(monkeypatch):
    # the environment's case: 283 V at 6000 rpm, where a step up of the reference binds the
    # limit for part of one sub-step (the current leaves the limit mid-step)
    steps = 40
    refs = np.where((np.arange(steps) // 10) % 2 == 1, 1.0, 0.2) * PEAK[1]
    speeds = np.full(steps, TOP_SPEED_E[1])
    no_reference_steps(monkeypatch)
    out = ElectricalBank(DRIVES[1:2], DT).run(refs[None, :], speeds[None, :])
    assert out.voltage_saturated[0].sum() == 2  # one sub-step after each step up
    rates = continuous_loop(1, 1.0, InverterParams().voltage_limit_v, anti_windup=True)
    exact = integrate_reference(rates, refs, speeds)
    np.testing.assert_allclose(out.i_q_a[0], exact, rtol=0, atol=FAST_PATH_TOLERANCE_A)


def test_braking_and_reversed_speed_through_the_limit_match_numerical_integration(monkeypatch):
    # negative speed, the reference reversing between the peaks: both sides of the limit
    steps = 36
    refs = np.where((np.arange(steps) // 6) % 2 == 1, 1.0, -1.0) * PEAK[0]
    speeds = np.full(steps, -0.9 * TOP_SPEED_E[0])
    no_reference_steps(monkeypatch)
    out = ElectricalBank(DRIVES[:1], DT, inverter=LOW_LINK).run(refs[None, :], speeds[None, :])
    assert out.voltage_saturated.mean() > 0.2
    rates = continuous_loop(0, 1.0, LOW_LINK.voltage_limit_v, anti_windup=True)
    exact = integrate_reference(rates, refs, speeds)
    np.testing.assert_allclose(out.i_q_a[0], exact, rtol=0, atol=FAST_PATH_TOLERANCE_A)


def test_demagnetised_motor_on_the_envelope_with_varying_speed_matches_numerical_integration(
    monkeypatch,
):
    # Psi_f at 90 %: the integrator's deviation drifts inside each step while the limit binds
    steps = 48
    k = np.arange(steps)
    speeds = TOP_SPEED_E[1] * (0.97 + 0.03 * np.sin(2.0 * np.pi * k / 24.0))
    refs = np.where(k < 40, 1.0, 0.3) * PEAK[1]
    no_reference_steps(monkeypatch)
    bank = ElectricalBank(DRIVES[1:2], DT, inverter=LOW_LINK)
    out = bank.run(refs[None, :], speeds[None, :], flux_scale=np.array([0.9]))
    assert out.voltage_saturated[0, :40].mean() > 0.5 and not out.voltage_saturated[0, -4:].any()
    rates = continuous_loop(1, 0.9, LOW_LINK.voltage_limit_v, anti_windup=True)
    exact = integrate_reference(rates, refs, speeds)
    np.testing.assert_allclose(out.i_q_a[0], exact, rtol=0, atol=FAST_PATH_TOLERANCE_A)


def test_sub_steps_through_the_limit_match_numerical_integration():
    # random single sub-steps: inside, entering, leaving, held, both sides, drifting command
    rng = np.random.default_rng(3)
    count = 200
    j = rng.integers(0, 2, count)
    r_s, ind, psi, w_c = R[j, 0], L[j, 0], PSI[j, 0], W_C[j, 0]
    direction = rng.choice([-1.0, 1.0], count)
    speed = direction * TOP_SPEED_E[j] * rng.uniform(0.3, 1.0, count)
    i0 = rng.uniform(-1.0, 1.0, count) * PEAK[j]
    ref = rng.uniform(-1.0, 1.0, count) * PEAK[j]
    # half of them at high speed, the reference at the peak beyond the envelope: held steps
    held = np.arange(count) % 2 == 0
    speed[held] = direction[held] * TOP_SPEED_E[j[held]] * rng.uniform(0.8, 1.0, held.sum())
    ref[held] = direction[held] * PEAK[j[held]]
    i0[held] = direction[held] * PEAK[j[held]] * rng.uniform(-0.2, 1.0, held.sum())
    flux = rng.choice([1.0, 0.9], count)
    x = speed * psi * (flux - 1.0)
    dw = rng.choice([0.0, 1.0], count) * rng.uniform(-2.0, 2.0, count)
    limit = LOW_LINK.voltage_limit_v
    table = SubSteps.of(
        i0=i0, ref=ref, c_inf=W_C[j, 0] * ind * ref + speed * psi + x, dw=dw,
        b2=(speed * ind) ** 2, emf=speed * psi * flux, r_s=r_s, ind=ind, kp=w_c * ind, wc=w_c,
        rate=r_s / ind,
    )  # fmt: skip
    result = solve_sub_steps(table, DT, limit)
    assert result.ok.all()
    assert 40 < result.saturated.sum() < count and 20 < (result.end_sign != 0).sum()
    for n in range(count):
        rates = continuous_loop(j[n], flux[n], limit, anti_windup=True)
        state = [0.0, i0[n], 0.0, x[n] + dw[n] + r_s[n] * i0[n]]
        sol = solve_ivp(rates, (0.0, DT), state, args=(ref[n], speed[n]), rtol=1e-11, atol=1e-12,
                        method="DOP853")  # fmt: skip
        assert abs(result.i_end[n] - sol.y[1, -1]) < FAST_PATH_TOLERANCE_A, n


def test_fast_path_matches_the_reference_integrator_over_periods(monkeypatch):
    # all joints: a move at full speed with the reference at the peaks, a sagging link, Psi_f
    # lowered on one joint; two periods, so the state carries over through saturation
    steps = 96
    k = np.arange(steps)
    speeds = TOP_SPEED_E[:, None] * np.sin(np.pi * (k + 24) / 120.0) ** 2
    refs = PEAK[:, None] * np.where((k // 16) % 2 == 1, 1.0, -0.6)
    flux = np.array([1.0, 0.9, 1.0, 1.0])
    slow = ElectricalBank(DRIVES, DT, inverter=LOW_LINK)
    expected = [slow.run_reference(refs, speeds, flux) for _ in range(2)]
    fast = ElectricalBank(DRIVES, DT, inverter=LOW_LINK)
    no_reference_steps(monkeypatch)
    for want in expected:
        got = fast.run(refs, speeds, flux)
        assert got.voltage_saturated.mean() > 0.05
        np.testing.assert_array_equal(got.voltage_saturated, want.voltage_saturated)
        np.testing.assert_allclose(got.i_q_a, want.i_q_a, rtol=0, atol=REFERENCE_TOLERANCE_A)
        # a current error moves the voltages by at most |R - K_p| + w_e L per ampere
        volts = VOLTS_PER_AMP * REFERENCE_TOLERANCE_A
        np.testing.assert_allclose(got.u_d_v, want.u_d_v, rtol=0, atol=volts)
        np.testing.assert_allclose(got.u_q_v, want.u_q_v, rtol=0, atol=volts)
        np.testing.assert_array_equal(got.i_d_a, 0.0)


def test_fully_saturated_period_stays_on_the_envelope_without_the_reference_integrator(
    monkeypatch,
):
    steps = 960
    no_reference_steps(monkeypatch)
    bank = ElectricalBank(DRIVES, DT, inverter=LOW_LINK)
    out = bank.run(constant(100.0, steps), np.repeat(TOP_SPEED_E[:, None], steps, axis=1))
    assert out.voltage_saturated.all()
    for j, m in enumerate(MOTORS):
        _, high = q_current_envelope(m, LOW_LINK, TOP_SPEED_E[j])
        np.testing.assert_allclose(out.i_q_a[j, 20:], high, rtol=1e-12)
    np.testing.assert_allclose(np.hypot(out.u_d_v, out.u_q_v), LOW_LINK.voltage_limit_v)


def test_a_period_split_inside_a_saturated_stretch_equals_it_whole():
    steps = 60
    refs = constant(100.0, steps)
    refs[:, 40:] = 0.5
    speeds = np.repeat(TOP_SPEED_E[:, None], steps, axis=1)
    whole = ElectricalBank(DRIVES, DT, inverter=LOW_LINK).run(refs, speeds)
    split = ElectricalBank(DRIVES, DT, inverter=LOW_LINK)
    parts = [split.run(refs[:, s], speeds[:, s]) for s in (slice(0, 7), slice(7, steps))]
    np.testing.assert_allclose(np.hstack([p.i_q_a for p in parts]), whole.i_q_a, atol=1e-9)
    assert whole.voltage_saturated[:, :40].all() and not whole.voltage_saturated[:, 45:].any()


def test_where_u_d_itself_is_limited_the_joint_goes_through_the_reference_integrator():
    # far over speed the q current's cross-coupling voltage w_e L i_q exceeds the whole limit:
    # the d axis leaves rest, which the fast path does not model
    steps = 20
    calls = []
    original = electrical.integrate_sequential

    def counting(*args, **kwargs):
        calls.append(args[6])
        return original(*args, **kwargs)

    speeds = np.full((1, steps), 1.6 * TOP_SPEED_E[1])
    bank = ElectricalBank(DRIVES[1:2], DT)
    try:
        electrical.integrate_sequential = counting
        out = bank.run(np.full((1, steps), PEAK[1]), speeds)
    finally:
        electrical.integrate_sequential = original
    assert calls and np.abs(out.i_d_a).max() > 1.0
    assert np.all(np.hypot(out.u_d_v, out.u_q_v) <= InverterParams().voltage_limit_v * (1 + 1e-9))
