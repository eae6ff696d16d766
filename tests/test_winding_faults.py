"""Winding faults: the quasi-static model against the phase circuits integrated in time under the
same PI loops, its physics (sequences, 2 f_e, energy), the episode draws and the reset option."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from scara_gym.envs.reset_options import (
    DEFAULT_FAULT_RESISTANCE_OHM,
    OPTION_KEYS,
    check_options,
    read_winding_fault,
)
from scara_gym.faults.config import FaultConfig
from scara_gym.faults.winding import WindingFault, WindingFaultConfig, draw_winding_fault
from scara_gym.motor.pmsm import TWO_PI, PMSMParams, servo_100w, servo_200w
from scara_gym.motor.transforms import clarke
from scara_gym.motor.winding_faults import winding_fault_currents

GAMMA = TWO_PI / 3.0 * np.arange(3)  # phase axes a, b, c
REFERENCE_DT_S = 1.6e-5  # RK4 step of the reference integration (1/25 of 1/w_c; 4e-6 agrees)
INTER_TURN_SPAN_S = 0.04  # integrated span: the loop's slowest mode (L/R <= 3 ms) has settled
OPEN_PHASE_SPAN_S = 0.1  # the open-phase loop settles with a time constant of up to ~8 ms
FIT_SPAN_S = 0.015  # the steady-state sequences are fitted over the last part
STEADY_TOLERANCE = 1e-3  # model vs reference, relative (the brief allowed 5 %)


def inter_turn(mu: float, r_f: float, phase: int = 0) -> WindingFault:
    return WindingFault("inter_turn", 1, phase, mu, r_f)


def open_phase(phase: int) -> WindingFault:
    return WindingFault("open_phase", 1, phase)


def whole_periods(omega: float, periods: int = 1, per_period: int = 720):
    """Angles over whole electrical periods (uniform) and the constant speed."""
    theta = np.arange(per_period * periods) * (TWO_PI / per_period)
    return theta, np.full_like(theta, omega)


def effect_at(fault, motor, omega, i_ref, theta, flux_scale=1.0):
    n = theta.shape
    return winding_fault_currents(
        fault,
        np.full(n, i_ref.real),
        np.full(n, i_ref.imag),
        theta,
        np.full(n, omega),
        motor,
        flux_scale,
    )


# ---------------------------------------------------------------- reference integration


@dataclasses.dataclass
class Case:
    """One constant-speed operating point of a faulted motor."""

    motor: PMSMParams
    omega: float  # electrical speed [rad/s]
    i_ref: complex  # i_d + j i_q reference [A]
    fault: WindingFault
    flux_scale: float = 1.0


class Loop:
    """The decoupled dq PI current loop of a case, acting on measured phase currents."""

    def __init__(self, case: Case) -> None:
        m = case.motor
        self.case = case
        self.r, self.ind = m.stator_resistance_ohm, m.inductance_h
        w_c = TWO_PI * m.current_loop_bandwidth_hz
        self.k_p, self.k_i = w_c * self.ind, w_c * self.r
        self.psi_control = m.flux_linkage_wb
        self.psi = m.flux_linkage_wb * case.flux_scale
        w = case.omega
        # alpha-beta: u = (-K_p + j w L) i + e^(j theta) (K_p i* + z + j w Psi_c); phase v = B i + v0
        gain = -self.k_p + 1j * w * self.ind
        weights = (2.0 / 3.0) * np.exp(1j * GAMMA)  # i_alpha + j i_beta = weights @ i_abc
        self.b = np.real(gain * np.exp(-1j * GAMMA)[:, None] * weights[None, :])
        self.weights = weights

    def v0(self, theta: float, z: complex) -> np.ndarray:
        c = self.case
        rotating = np.exp(1j * theta) * (c.i_ref * self.k_p + z + 1j * c.omega * self.psi_control)
        return np.real(rotating * np.exp(-1j * GAMMA))

    def dz(self, theta: float, i_abc: np.ndarray) -> complex:
        return self.k_i * (self.case.i_ref - (self.weights @ i_abc) * np.exp(-1j * theta))

    def z_start(self) -> complex:
        """The healthy steady state's integrator (it absorbs R i* and any flux mismatch)."""
        c = self.case
        return self.r * c.i_ref + 1j * c.omega * (self.psi - self.psi_control)


def to_dq(phase: np.ndarray, theta: float) -> complex:
    """Phase quantities (3,) to d + j q (zero sequence dropped)."""
    return complex(clarke(phase) @ np.array([1.0, 1j])) * np.exp(-1j * theta)


def rk4(rates, state: np.ndarray, steps: int, dt: float, record):
    out = []
    for n in range(steps):
        t = n * dt
        k1 = rates(t, state)
        k2 = rates(t + dt / 2, state + dt / 2 * k1)
        k3 = rates(t + dt / 2, state + dt / 2 * k2)
        k4 = rates(t + dt, state + dt * k3)
        state = state + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(record(t + dt, state))
    return out


def integrate_inter_turn(case: Case):
    """Phase k's healthy turns and its shorted turns, phases b and c, on a floating star point,
    under the PI loop, by RK4. States: lambda_a, lambda_b and the integrator; each step the
    phase currents, i_f and v_n solve the flux, star and fault-loop equations (no leakage:
    lambda = M_abc i_mmf + Psi with L_s = 2L/3, M = -L/3; the shorted turns link mu of phase
    k's flux). Returns (t, theta, i_abc, i_f, torque, u_dq) arrays, u_dq of the voltages
    across the windings."""
    loop, f, w = Loop(case), case.fault, case.omega
    r, ind, psi = loop.r, loop.ind, loop.psi
    mu, r_f, k = f.shorted_fraction, f.fault_resistance_ohm, f.phase
    self_l, mutual = 2.0 * ind / 3.0, -ind / 3.0
    m_abc = self_l * np.eye(3) + mutual * (np.ones((3, 3)) - np.eye(3))
    # unknowns y = (i_a, i_b, i_c, i_f, v_n)
    a = np.zeros((5, 5))
    for x in (0, 1):  # lambda_x - Psi_x = M_abc (i - mu i_f e_k)
        a[x, :3], a[x, 3] = m_abc[x], -mu * m_abc[x, k]
    a[2, :3] = 1.0  # star: the currents sum to zero
    # fault loop: R_f i_f = mu R (i_k - i_f) + mu (v_k - v_n - R (i_k - mu i_f))
    a[3, :3], a[3, 3], a[3, 4] = -mu * loop.b[k], r_f + mu * r - mu**2 * r, mu
    # star point: sum_x (v_x - v_n - R i_mmf,x) = 0
    a[4, :3], a[4, 3], a[4, 4] = loop.b.sum(axis=0) - r, r * mu, -3.0
    a_inv = np.linalg.inv(a)
    e_k = np.eye(3)[k]

    def solve(t, s):
        theta = w * t
        v0 = loop.v0(theta, complex(s[2], s[3]))
        flux = psi * np.cos(theta - GAMMA)
        y = a_inv @ np.array([s[0] - flux[0], s[1] - flux[1], 0.0, mu * v0[k], -v0.sum()])
        return theta, y[:3], y[3], y[4], loop.b @ y[:3] + v0

    def rates(t, s):
        theta, i, i_f, v_n, v = solve(t, s)
        d_flux = v - v_n - r * (i - mu * i_f * e_k)
        dz = loop.dz(theta, i)
        return np.array([d_flux[0], d_flux[1], dz.real, dz.imag])

    def record(t, s):
        theta, i, i_f, v_n, v = solve(t, s)
        torque = case.motor.pole_pairs * np.sum((i - mu * i_f * e_k) * -psi * np.sin(theta - GAMMA))
        return t, theta, i, i_f, torque, to_dq(v - v_n, theta)

    i0 = np.real(case.i_ref * np.exp(-1j * GAMMA))  # healthy currents at t = 0
    flux0 = m_abc @ i0 + psi * np.cos(GAMMA)
    z0 = loop.z_start()
    state = np.array([flux0[0], flux0[1], z0.real, z0.imag])
    out = rk4(rates, state, round(INTER_TURN_SPAN_S / REFERENCE_DT_S), REFERENCE_DT_S, record)
    return tuple(np.array(col) for col in zip(*out, strict=True))


def integrate_open_phase(case: Case):
    """Line k open: the other two phases carry x and -x; the loop's voltages across them drive
    2 L dx/dt = v_p - v_q - 2 R x - (e_p - e_q). Returns (t, theta, i_abc, i_f = 0, torque,
    u_dq)."""
    loop, w = Loop(case), case.omega
    r, ind, psi, k = loop.r, loop.ind, loop.psi, case.fault.phase
    p, q = (x for x in range(3) if x != k)
    shape = np.zeros(3)
    shape[p], shape[q] = 1.0, -1.0

    def rates(t, s):
        theta = w * t
        i = s[0] * shape
        v = loop.b @ i + loop.v0(theta, complex(s[1], s[2]))
        emf = -w * psi * np.sin(theta - GAMMA)
        dx = (v[p] - v[q] - 2.0 * r * s[0] - (emf[p] - emf[q])) / (2.0 * ind)
        dz = loop.dz(theta, i)
        return np.array([dx, dz.real, dz.imag])

    def record(t, s):
        theta = w * t
        i = s[0] * shape
        torque = case.motor.pole_pairs * np.sum(i * -psi * np.sin(theta - GAMMA))
        # winding voltages R i + d(lambda)/dt: lambda_p,q = +-L x + Psi_p,q, lambda_k = Psi_k
        d_flux = ind * rates(t, s)[0] * shape - w * psi * np.sin(theta - GAMMA)
        return t, theta, i, 0.0, torque, to_dq(r * i + d_flux, theta)

    z0 = loop.z_start()
    state = np.array([0.0, z0.real, z0.imag])
    out = rk4(rates, state, round(OPEN_PHASE_SPAN_S / REFERENCE_DT_S), REFERENCE_DT_S, record)
    return tuple(np.array(col) for col in zip(*out, strict=True))


def _fit(t, theta, i_abc, i_f, k):
    """Positive and negative sequence and the fault-loop phasor F (i_f = Re(F e^(j theta')))
    fitted by least squares over the last FIT_SPAN_S."""
    keep = t > t[-1] - FIT_SPAN_S
    th = theta[keep]
    i_ab = clarke(i_abc[keep]) @ np.array([1.0, 1j])
    basis = np.stack((np.exp(1j * th), np.exp(-1j * th)), axis=1)
    pos, neg = np.linalg.lstsq(basis, i_ab, rcond=None)[0]
    real_basis = np.stack((np.cos(th - GAMMA[k]), np.sin(th - GAMMA[k])), axis=1)
    c, s = np.linalg.lstsq(
        real_basis, np.asarray(i_f, float)[keep] * np.ones(th.shape), rcond=None
    )[0]
    return pos, neg, c - 1j * s, keep


INTER_TURN_CASES = [
    Case(servo_100w(), 1257.0, 1.5j, inter_turn(0.05, 0.5, 0)),  # 3000 rpm
    Case(servo_100w(), 2513.0, 0.2 + 1.5j, inter_turn(0.2, 0.2, 1)),  # 6000 rpm, 2 f_e > f_c
    Case(servo_100w(), 900.0, -2.0j, inter_turn(0.1, 1.0, 2), flux_scale=0.9),  # braking
    Case(servo_200w(), -2000.0, -4.0j, inter_turn(0.08, 0.1, 0)),  # reverse, motoring
]
OPEN_PHASE_CASES = [
    Case(servo_100w(), 1257.0, 1.5j, open_phase(0)),
    Case(servo_100w(), 2513.0, 0.2 + 1.5j, open_phase(1)),
    Case(servo_200w(), -900.0, -3.0j, open_phase(2), flux_scale=0.9),
]


@pytest.mark.parametrize(
    ("case", "integrate"),
    [(c, integrate_inter_turn) for c in INTER_TURN_CASES]
    + [(c, integrate_open_phase) for c in OPEN_PHASE_CASES],
    ids=[f"inter_turn-{n}" for n in range(len(INTER_TURN_CASES))]
    + [f"open_phase-{n}" for n in range(len(OPEN_PHASE_CASES))],
)
def test_steady_state_matches_the_phase_circuits_integrated_under_the_same_loop(case, integrate):
    """Sequences (complex), fault-loop current, torque, phase currents and the voltage's change
    within 0.1 % of the reference's, at speeds where 2 f_e lies below and above the loop bandwidth."""
    t, theta, i_abc, i_f, torque, u_dq = integrate(case)
    pos, neg, f_ref, keep = _fit(t, theta, i_abc, i_f, case.fault.phase)
    model = effect_at(case.fault, case.motor, case.omega, case.i_ref, theta[keep], case.flux_scale)
    assert abs(pos - case.i_ref) <= STEADY_TOLERANCE * abs(case.i_ref)
    assert abs(model.negative_sequence_a[0] - neg) <= STEADY_TOLERANCE * abs(neg)
    if case.fault.kind == "inter_turn":
        assert abs(model.fault_current_amplitude_a[0] - abs(f_ref)) <= STEADY_TOLERANCE * abs(f_ref)
        np.testing.assert_allclose(
            model.fault_current_a, i_f[keep], atol=STEADY_TOLERANCE * abs(f_ref)
        )
    scale = np.max(np.abs(torque[keep]))
    np.testing.assert_allclose(model.torque_nm, torque[keep], atol=STEADY_TOLERANCE * scale)
    peak = np.max(np.abs(i_abc[keep]))
    np.testing.assert_allclose(model.phase_currents_a, i_abc[keep], atol=STEADY_TOLERANCE * peak)
    m = case.motor
    psi = m.flux_linkage_wb * case.flux_scale
    u_healthy = m.stator_resistance_ohm * case.i_ref + 1j * case.omega * (
        m.inductance_h * case.i_ref + psi
    )
    u_model = u_healthy + model.voltage_change_d_v + 1j * model.voltage_change_q_v
    change = u_dq[keep] - u_healthy
    np.testing.assert_allclose(u_model, u_dq[keep], atol=STEADY_TOLERANCE * np.max(np.abs(change)))


# ---------------------------------------------------------------- the model's physics

MOTOR = servo_100w()
RATED_OMEGA = 1257.0  # 3000 rpm, 4 pole pairs [rad/s]
RATED_I = 1.2j  # about the rated q current [A]


@pytest.mark.parametrize("phase", [0, 1, 2])
@pytest.mark.parametrize("fault", ["inter_turn", "open_phase"])
def test_the_line_currents_sum_to_zero_and_an_open_line_carries_none(fault, phase):
    theta, _ = whole_periods(RATED_OMEGA, periods=2)
    kind = inter_turn(0.1, 0.3, phase) if fault == "inter_turn" else open_phase(phase)
    i = effect_at(kind, MOTOR, RATED_OMEGA, 0.3 + RATED_I, theta).phase_currents_a
    np.testing.assert_allclose(i.sum(axis=-1), 0.0, atol=1e-12)
    peak = np.max(np.abs(i))
    if fault == "open_phase":
        np.testing.assert_allclose(i[:, phase], 0.0, atol=1e-12 * peak)
        others = [k for k in range(3) if k != phase]
        np.testing.assert_allclose(i[:, others[0]], -i[:, others[1]], atol=1e-12 * peak)
        # twice the reference's component on the remaining axis: phase peak sqrt(3) |i*|
        assert peak == pytest.approx(np.sqrt(3.0) * abs(0.3 + RATED_I), rel=1e-4)


def test_the_negative_sequence_ratio_grows_with_the_shorted_fraction():
    theta = np.zeros(1)
    for omega in (100.0, RATED_OMEGA, 2513.0, -2513.0):
        for r_f in (0.0, 0.1, 1.0, 10.0):
            ratios = [
                effect_at(
                    inter_turn(mu, r_f), MOTOR, omega, RATED_I, theta
                ).negative_sequence_ratio[0]
                for mu in np.linspace(0.01, 0.95, 60)
            ]
            assert np.all(np.diff(ratios) > 0.0), (omega, r_f)


def test_the_negative_sequence_ratio_grows_with_speed_while_motoring():
    """Monotonic in speed while the drive motors (i_q w >= 0); braking, the phase voltage dips
    where the back-EMF meets the resistive drop, and so does the ratio."""
    speeds = np.linspace(0.0, MOTOR.max_speed_rad_s * MOTOR.pole_pairs, 200)
    for i_q in (0.2, 1.2, 4.0):
        for motor in (servo_100w(), servo_200w()):
            e = winding_fault_currents(inter_turn(0.05, 0.5), 0.0, i_q, 0.0, speeds, motor, 1.0)
            assert np.all(np.diff(e.negative_sequence_ratio) > 0.0)


def test_an_inter_turn_short_puts_a_2_fe_component_in_dq_and_none_at_fe():
    periods, per_period = 8, 64
    theta, _ = whole_periods(RATED_OMEGA, periods, per_period)
    e = effect_at(inter_turn(0.1, 0.3, 1), MOTOR, RATED_OMEGA, RATED_I, theta)
    for axis in (e.i_d_a, e.i_q_a):
        spectrum = np.abs(np.fft.rfft(axis)) * 2.0 / axis.size
        at_2fe = spectrum[2 * periods]
        assert at_2fe == pytest.approx(abs(e.negative_sequence_a[0]), rel=1e-9)
        others = np.delete(spectrum, [0, 2 * periods])
        assert at_2fe > 1e6 * others.max()
        assert spectrum[periods] < 1e-9 * at_2fe  # nothing at f_e


def test_a_vanishing_short_tends_to_the_healthy_drive():
    theta, _ = whole_periods(RATED_OMEGA)
    healthy_torque = 1.5 * MOTOR.pole_pairs * MOTOR.flux_linkage_wb * RATED_I.imag
    previous = np.inf
    for mu in (1e-2, 1e-3, 1e-4, 1e-5):
        e = effect_at(inter_turn(mu, 0.5), MOTOR, RATED_OMEGA, RATED_I, theta)
        gap = max(
            np.max(np.abs(e.i_q_a - RATED_I.imag)),
            np.max(np.abs(e.i_d_a)),
            np.max(np.abs(e.torque_nm - healthy_torque)) / healthy_torque,
        )
        assert gap < previous
        previous = gap
    assert previous < 1e-6


def test_samples_before_onset_are_healthy():
    theta, omega = whole_periods(RATED_OMEGA)
    time_s = np.linspace(0.0, 2.0, theta.size)
    for fault in (
        WindingFault("inter_turn", 1, 0, 0.1, 0.3, 1.0),
        WindingFault("open_phase", 1, 0, start_s=1.0),
    ):
        e = winding_fault_currents(fault, 0.0, 1.2, theta, omega, MOTOR, time_s=time_s)
        before = time_s < 1.0
        np.testing.assert_array_equal(e.i_q_a[before], 1.2)
        np.testing.assert_array_equal(e.i_d_a[before], 0.0)
        np.testing.assert_array_equal(e.fault_current_a[before], 0.0)
        assert np.abs(e.i_d_a[~before]).max() > 0.01


@pytest.mark.parametrize(
    ("fault", "flux_scale"),
    [(inter_turn(0.1, 0.3, 2), 1.0), (inter_turn(0.3, 0.0, 0), 0.85), (open_phase(1), 1.0)],
)
@pytest.mark.parametrize("omega", [-2000.0, 300.0, RATED_OMEGA, 2513.0])
def test_the_power_drawn_is_the_mechanical_power_plus_the_copper_and_fault_losses(
    fault, flux_scale, omega
):
    """Over a period, 3/2 <u . i> = <T> w / n_p + R sum <i_x^2> (phase k's shorted turns
    carrying i_k - i_f) + R_f <i_f^2>: the torque, currents and voltages are one circuit."""
    theta, _ = whole_periods(omega)
    i_ref = 0.4 + RATED_I
    e = effect_at(fault, MOTOR, omega, i_ref, theta, flux_scale)
    r, ind = MOTOR.stator_resistance_ohm, MOTOR.inductance_h
    psi = MOTOR.flux_linkage_wb * flux_scale
    u_healthy = r * i_ref + 1j * omega * (ind * i_ref + psi)
    u = u_healthy + e.voltage_change_d_v + 1j * e.voltage_change_q_v
    power_in = 1.5 * np.mean(np.real(u * np.conj(e.i_d_a + 1j * e.i_q_a)))
    i, i_f, k, mu = e.phase_currents_a, e.fault_current_a, fault.phase, fault.shorted_fraction
    copper = r * np.sum(i**2, axis=-1) + r * mu * ((i[:, k] - i_f) ** 2 - i[:, k] ** 2)
    losses = np.mean(copper + fault.fault_resistance_ohm * i_f**2)
    mechanical = np.mean(e.torque_nm) * omega / MOTOR.pole_pairs
    assert power_in == pytest.approx(mechanical + losses, rel=1e-9, abs=1e-9)


def test_an_inter_turn_short_brakes_and_an_open_phase_keeps_the_mean_torque():
    theta, _ = whole_periods(RATED_OMEGA)
    healthy = 1.5 * MOTOR.pole_pairs * MOTOR.flux_linkage_wb * RATED_I.imag
    short = effect_at(inter_turn(0.1, 0.3), MOTOR, RATED_OMEGA, RATED_I, theta)
    assert np.mean(short.torque_nm) < healthy
    opened = effect_at(open_phase(2), MOTOR, RATED_OMEGA, RATED_I, theta)
    assert np.mean(opened.torque_nm) == pytest.approx(healthy, rel=1e-12)
    # a 100 % ripple at 2 f_e: between 0 and twice the mean
    assert np.min(opened.torque_nm) == pytest.approx(0.0, abs=1e-3 * healthy)
    assert np.max(opened.torque_nm) == pytest.approx(2.0 * healthy, rel=1e-3)


def test_the_model_takes_arrays_of_any_shape():
    theta = np.linspace(0.0, 7.0, 12).reshape(3, 4)
    e = winding_fault_currents(inter_turn(0.05, 0.5), 0.0, 1.0, theta, 800.0, MOTOR)
    assert e.i_q_a.shape == (3, 4) and e.phase_currents_a.shape == (3, 4, 3)
    flat = winding_fault_currents(inter_turn(0.05, 0.5), 0.0, 1.0, theta.ravel(), 800.0, MOTOR)
    np.testing.assert_array_equal(e.torque_nm.ravel(), flat.torque_nm)
    assert set(e.summary()) == {"fault_current_peak_a", "negative_sequence_ratio"}


# ---------------------------------------------------------------- episode draws and config


def draws(config: WindingFaultConfig, n: int, seed: int = 0) -> list:
    rng = np.random.default_rng(seed)
    return [draw_winding_fault(config, rng) for _ in range(n)]


def test_probability_zero_never_draws_a_fault_and_one_always_does():
    assert all(f is None for f in draws(WindingFaultConfig(probability=0.0), 500))
    assert all(f is not None for f in draws(WindingFaultConfig(probability=1.0), 500))


def test_drawn_faults_lie_in_their_configured_ranges_and_cover_joints_phases_and_kinds():
    config = WindingFaultConfig(
        probability=1.0,
        onset_s=(5.0, 6.0),
        shorted_fraction=(0.1, 0.2),
        fault_resistance_ohm=(0.3, 0.4),
        open_phase_share=0.3,
    )
    faults = draws(config, 600)
    shorts = [f for f in faults if f.kind == "inter_turn"]
    assert 0.2 < 1.0 - len(shorts) / len(faults) < 0.4
    assert {f.joint for f in faults} == {0, 1, 2, 3} and {f.phase for f in faults} == {0, 1, 2}
    assert all(5.0 <= f.start_s <= 6.0 for f in faults)
    assert all(0.1 <= f.shorted_fraction <= 0.2 for f in shorts)
    assert all(0.3 <= f.fault_resistance_ohm <= 0.4 for f in shorts)
    assert all(f.shorted_fraction == 0.0 for f in faults if f.kind == "open_phase")


def test_draws_are_reproducible_with_a_seeded_generator():
    config = WindingFaultConfig(probability=0.5)
    assert draws(config, 50, seed=3) == draws(config, 50, seed=3)
    assert draws(config, 50, seed=3) != draws(config, 50, seed=4)


def test_a_fault_reports_itself_by_name_and_starts_at_its_onset():
    fault = WindingFault("inter_turn", 1, 0, 0.05, 0.5, 2.0)
    assert fault.info() == {
        "kind": "inter_turn",
        "joint": "J2",
        "phase": "a",
        "start_s": 2.0,
        "shorted_fraction": 0.05,
        "fault_resistance_ohm": 0.5,
    }
    assert WindingFault("open_phase", 3, 2).info() == {
        "kind": "open_phase",
        "joint": "J4",
        "phase": "c",
        "start_s": 0.0,
    }
    assert fault.active(2.0) is True and fault.active(1.9) is False
    np.testing.assert_array_equal(fault.active(np.array([1.0, 3.0])), [False, True])


def test_the_fault_config_has_winding_faults_on_by_default_and_switches_them_off():
    assert isinstance(FaultConfig().winding, WindingFaultConfig)
    assert FaultConfig(winding=None).winding is None
    with pytest.raises(
        ValueError, match="FaultConfig.winding must be a WindingFaultConfig or None"
    ):
        FaultConfig(winding=True)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: WindingFaultConfig(probability=1.5), r"probability must lie in \[0, 1\]"),
        (lambda: WindingFaultConfig(onset_s=(5.0, 1.0)), "onset_s must satisfy"),
        (lambda: WindingFaultConfig(shorted_fraction=(0.0, 0.1)), "0 < low <= high < 1"),
        (lambda: WindingFaultConfig(shorted_fraction=(0.1, 1.0)), "0 < low <= high < 1"),
        (lambda: WindingFaultConfig(fault_resistance_ohm=(-1.0, 1.0)), "fault_resistance_ohm"),
        (lambda: WindingFaultConfig(open_phase_share=np.nan), "open_phase_share must lie"),
        (lambda: WindingFault("short", 0, 0, 0.1), "WindingFault.kind must be one of"),
        (
            lambda: WindingFault("inter_turn", 4, 0, 0.1),
            r"WindingFault.joint must be an integer and lie in \[0, 3\]",
        ),
        (
            lambda: WindingFault("inter_turn", 0, 3, 0.1),
            r"WindingFault.phase must be an integer and lie in \[0, 2\]",
        ),
        (lambda: WindingFault("inter_turn", 0, 0, 1.0), r"shorted_fraction must lie in \(0, 1\)"),
        (lambda: WindingFault("inter_turn", 0, 0, 0.1, -0.1), "fault_resistance_ohm must be >= 0"),
        (lambda: WindingFault("open_phase", 0, 0, 0.1), "apply to an inter_turn fault only"),
        (lambda: WindingFault("open_phase", 0, 0, start_s=np.inf), "start_s must be >= 0 s"),
    ],
)
def test_bad_winding_fault_parameters_raise_naming_the_field(make, match):
    with pytest.raises(ValueError, match=match):
        make()


@pytest.mark.parametrize("bad", [np.nan, np.inf, "1"], ids=["nan", "inf", "str"])
def test_every_number_of_the_config_refuses_a_bad_value(bad):
    config = WindingFaultConfig()
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        bad_value = (bad, value[1]) if isinstance(value, tuple) else bad
        with pytest.raises(ValueError, match=rf"WindingFaultConfig\.{f.name}"):
            dataclasses.replace(config, **{f.name: bad_value})


# ---------------------------------------------------------------- the reset option


def test_the_reset_option_reads_the_documented_form():
    assert "winding_fault" in OPTION_KEYS
    option = {
        "kind": "inter_turn",
        "joint": "J2",
        "phase": "a",
        "shorted_fraction": 0.05,
        "onset_s": 0,
    }
    assert check_options({"winding_fault": option}) == {"winding_fault": option}
    assert read_winding_fault(option) == WindingFault(
        "inter_turn", 1, 0, 0.05, DEFAULT_FAULT_RESISTANCE_OHM, 0.0
    )
    full = {**option, "phase": "c", "fault_resistance_ohm": 0.0, "onset_s": 12.5}
    assert read_winding_fault(full) == WindingFault("inter_turn", 1, 2, 0.05, 0.0, 12.5)
    opened = read_winding_fault({"kind": "open_phase", "joint": "J4", "phase": "b"})
    assert opened == WindingFault("open_phase", 3, 1)


@pytest.mark.parametrize(
    ("option", "match"),
    [
        ("inter_turn", "winding_fault option must be a dict"),
        ({"kind": "short", "joint": "J2"}, r"winding_fault kind must be one of \('inter_turn'"),
        ({"joint": "J2", "shorted_fraction": 0.1}, "winding_fault kind must be one of"),
        ({"kind": "inter_turn", "joint": "J2"}, "needs 'shorted_fraction'"),
        ({"kind": "open_phase", "phase": "a"}, "needs 'joint'"),
        (
            {"kind": "inter_turn", "joint": "J5", "shorted_fraction": 0.1},
            "winding_fault joint must be one of",
        ),
        (
            {"kind": "inter_turn", "joint": "J2", "phase": "d", "shorted_fraction": 0.1},
            r"winding_fault phase must be one of \('a', 'b', 'c'\)",
        ),
        (
            {"kind": "inter_turn", "joint": "J2", "shorted_fraction": 0.0},
            r"winding_fault shorted_fraction must lie in \(0, 1\)",
        ),
        (
            {"kind": "inter_turn", "joint": "J2", "shorted_fraction": 1.0},
            r"winding_fault shorted_fraction must lie in \(0, 1\)",
        ),
        (
            {"kind": "inter_turn", "joint": "J2", "shorted_fraction": np.nan},
            "winding_fault shorted_fraction must lie in",
        ),
        (
            {"kind": "inter_turn", "joint": "J2", "shorted_fraction": "0.1"},
            "winding_fault shorted_fraction must be a real number",
        ),
        (
            {
                "kind": "inter_turn",
                "joint": "J2",
                "shorted_fraction": 0.1,
                "fault_resistance_ohm": -1,
            },
            "winding_fault fault_resistance_ohm must be >= 0 ohm and finite",
        ),
        (
            {"kind": "inter_turn", "joint": "J2", "shorted_fraction": 0.1, "onset_s": np.inf},
            "winding_fault onset_s must be >= 0 s and finite",
        ),
        (
            {"kind": "open_phase", "joint": "J2", "onset_s": -1.0},
            "winding_fault onset_s must be >= 0 s and finite",
        ),
        (
            {"kind": "open_phase", "joint": "J2", "shorted_fraction": 0.1},
            "winding_fault shorted_fraction apply to an inter_turn fault only",
        ),
        (
            {"kind": "inter_turn", "joint": "J2", "shorted_fraction": 0.1, "severity": 2},
            r"unknown winding_fault keys \['severity'\]",
        ),
    ],
)
def test_a_bad_reset_option_raises_naming_the_key_and_its_range(option, match):
    with pytest.raises(ValueError, match=match):
        read_winding_fault(option)


# ----------------------------------------------------------------------------- in the environment
def faulted_env(option: dict | None, sensor_mode: str = "abc", **kwargs):
    from scara_gym import ScaraCurrentEnv
    from scara_gym.sensors.anti_alias import AntiAliasParams

    env = ScaraCurrentEnv(
        sensor_mode=sensor_mode,
        ideal_sensor=True,
        faults=False,
        anti_alias=AntiAliasParams(enabled=False),
        **kwargs,
    )
    env.reset(seed=0, options={"winding_fault": option} if option else None)
    return env


def phases_of(env, joint: int, periods: int = 2) -> tuple[np.ndarray, dict]:
    records = [env.step(0) for _ in range(periods)]
    currents = np.concatenate([r[0]["currents"] for r in records]).reshape(-1, 4, 3)
    return currents[:, joint], records[-1][4]


def test_env_open_phase_reads_zero_on_its_line_and_the_phases_sum_to_zero():
    env = faulted_env({"kind": "open_phase", "joint": "J2", "phase": "b"})
    phases, info = phases_of(env, 1)
    assert info["winding_fault"]["kind"] == "open_phase"
    assert np.abs(phases[:, 1]).max() < 1e-6
    assert np.abs(phases.sum(axis=1)).max() < 1e-5
    assert np.sqrt((phases[:, [0, 2]] ** 2).mean()) > 0.3
    env.close()


def test_env_inter_turn_imbalance_grows_with_the_shorted_fraction():
    ratios, imbalance = [], []
    for fraction in (0.02, 0.05, 0.1):
        env = faulted_env(
            {"kind": "inter_turn", "joint": "J1", "phase": "a", "shorted_fraction": fraction}
        )
        phases, info = phases_of(env, 0)
        ratios.append(info["winding_fault"]["negative_sequence_ratio"])
        rms = np.sqrt((phases**2).mean(axis=0))
        imbalance.append((rms.max() - rms.min()) / rms.mean())
        assert np.abs(phases.sum(axis=1)).max() < 1e-5
        env.close()
    assert ratios == sorted(ratios) and ratios[0] > 0
    assert imbalance[-1] > imbalance[0]


def test_env_inter_turn_shows_twice_the_electrical_frequency_in_dq():
    """At 10 % speed (2 f_e below the ADC's Nyquist) a shorted J1 winding puts a 2 f_e line
    into its q current."""
    option = {"kind": "inter_turn", "joint": "J1", "phase": "a", "shorted_fraction": 0.1}
    spectra = {}
    for name, opt in (("healthy", None), ("faulted", option)):
        env = faulted_env(opt, sensor_mode="dq")
        env.reset(seed=0, options={"speed": 0.1, **({"winding_fault": opt} if opt else {})})
        records = [env.step(0) for _ in range(20)]
        i_q = np.concatenate([r[0]["currents"] for r in records])[:, 1]
        speed = np.concatenate([r[4]["joint_velocity"] for r in records])[:, 0]
        smooth = np.convolve(np.abs(speed), np.ones(24) / 24, mode="same")  # over the ripple
        fast = smooth >= 0.995 * smooth.max()
        edges = np.flatnonzero(np.diff(np.concatenate(([0], fast.astype(int), [0]))))
        start, stop = max(zip(edges[::2], edges[1::2], strict=True), key=lambda r: r[1] - r[0])
        steady = slice(start, stop)  # the longest cruise
        assert stop - start > 100
        f_e = env.motors.pole_pairs[0, 0] * env.motors.ratio[0, 0] * np.abs(speed[steady]).mean()
        f_e /= 2 * np.pi
        signal = i_q[steady] - i_q[steady].mean()
        spectrum = np.abs(np.fft.rfft(signal * np.hanning(signal.size), 8 * signal.size))
        freqs = np.fft.rfftfreq(8 * signal.size, 1.0 / env.adc_rate)
        near = np.abs(freqs - 2 * f_e) < 1.0
        spectra[name] = spectrum[near].max() / signal.size
        env.close()
    assert spectra["faulted"] > 20 * spectra["healthy"]


def test_env_draws_winding_faults_episodically_and_maintenance_clears_them():
    from scara_gym import ScaraCurrentEnv

    config = FaultConfig(
        obstruction=None,
        wear=None,
        sensor=None,
        winding=WindingFaultConfig(probability=1.0, onset_s=(3.0, 4.0)),
    )
    env = ScaraCurrentEnv(faults=config, maintenance={"lead_time_s": 0.0})
    env.reset(seed=3)
    assert env.winding_fault is not None
    infos = [env.step(0)[4] for _ in range(3)]
    assert infos[0]["winding_fault"] is None  # the period from 1 s to 2 s, before its onset
    assert infos[-1]["winding_fault"]["joint"] == f"J{env.winding_fault.joint + 1}"
    _, _, _, _, info = env.step(2)  # maintain: the motor is replaced, not a false alarm
    assert env.winding_fault is None and info["false_alarms"] == 0
    env.close()
    none = ScaraCurrentEnv(faults=FaultConfig(winding=None))
    none.reset(seed=3)
    assert none.winding_fault is None
    none.close()


def test_env_refuses_a_bad_winding_fault_option_before_the_episode_changes():
    from scara_gym import ScaraCurrentEnv

    env = ScaraCurrentEnv(faults=False)
    with pytest.raises(ValueError, match="shorted_fraction"):
        env.reset(
            seed=0,
            options={"winding_fault": {"kind": "inter_turn", "joint": "J2", "shorted_fraction": 2}},
        )
    env.close()
