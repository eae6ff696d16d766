"""The torque ledger and the drive limits in the environment: identities, energy, envelope.

Ideal sensors and fault processes off unless a test says otherwise.
"""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
import pytest

from scara_gym import ScaraCurrentEnv
from scara_gym.envs.scara_current import TORQUE_TERM_NAMES
from scara_gym.faults.config import FaultConfig
from scara_gym.mechanics.robot import RobotParams
from scara_gym.motor.inverter import InverterParams
from scara_gym.motor.pmsm import JointMotion
from scara_gym.motor.torque_ledger import PeriodicTorque
from scara_gym.program.cycle import ProgramParams

PARTS = [name for name in TORQUE_TERM_NAMES if name != "demand"]


def steps(env: ScaraCurrentEnv, n: int) -> list[dict]:
    return [env.step(0)[4] for _ in range(n)]


def test_torque_terms_add_up_to_the_demand_sample_by_sample():
    env = ScaraCurrentEnv(sensor_mode="dq", ideal_sensor=True)
    env.reset(seed=0, options={"wear": {"J2": 0.5, "J4": 0.4}})
    for info in steps(env, 3):
        terms = info["motor_torque_nm"]
        assert set(terms) == {*TORQUE_TERM_NAMES, "electromagnetic"}
        assert all(terms[name].shape == (env.samples_per_step, 4) for name in terms)
        np.testing.assert_allclose(sum(terms[p] for p in PARTS), terms["demand"], atol=1e-12)
        # the worn bearings' ripple is in the account of the worn joints only
        ripple = np.abs(terms["bearing_ripple"]).max(axis=0)
        assert ripple[1] > 0 and ripple[3] > 0 and ripple[0] == 0 and ripple[2] == 0
    env.close()


def test_motor_voltages_are_reported_per_sample_and_stay_in_the_inverter_circle():
    env = ScaraCurrentEnv(sensor_mode="dq", ideal_sensor=True, faults=False)
    env.reset(seed=0)
    limit = env.motors.electrical.voltage_limit
    for info in steps(env, 3):
        voltage = info["motor_voltage_dq"]
        assert voltage.shape == (env.samples_per_step, 4, 2)
        assert np.linalg.norm(voltage, axis=-1).max() <= limit * (1 + 1e-9)
    # at cruise the q voltage is mostly back-EMF: J1 at 97 % of 6000 rpm needs > 110 V
    assert np.abs(voltage[:, 0, 1]).max() > 110.0
    env.close()


def test_steady_state_voltages_solve_the_dq_equations():
    """Where the currents are still (|di/dt| L below 0.5 V), u_d = R i_d - w L i_q and
    u_q = R i_q + w (L i_d + Psi_f) hold to the residual L di/dt."""
    env = ScaraCurrentEnv(sensor_mode="dq", ideal_sensor=True, faults=False)
    env.reset(seed=0)
    env.step(0)
    drive = env._last_drive
    e, m = drive.electrical, env.motors.electrical
    r, ind, psi = (x[:, None] for x in (m.resistance, m.inductance, m.flux_linkage))
    w = drive.omega_e_rad_s
    change = np.abs(np.diff(e.i_q_a, axis=1, prepend=e.i_q_a[:, :1])) * ind / env.physics_dt
    still = (change < 0.5) & ~e.voltage_saturated
    u_d = r * e.i_d_a - w * ind * e.i_q_a
    u_q = r * e.i_q_a + w * (ind * e.i_d_a + psi)
    assert still.sum() > 1000
    assert np.abs(u_d - e.u_d_v)[still].max() < 1.0
    assert np.abs(u_q - e.u_q_v)[still].max() < 1.0
    env.close()


def test_electrical_input_is_copper_loss_plus_air_gap_power():
    env = ScaraCurrentEnv(sensor_mode="dq", ideal_sensor=True, faults=False)
    env.reset(seed=0)
    for _ in range(3):
        env.step(0)
        drive, m = env._last_drive, env.motors
        e, dt = drive.electrical, env.physics_dt
        r = m.electrical.resistance[:, None]
        ind = m.electrical.inductance[:, None]
        p_in = 1.5 * (e.u_d_v * e.i_d_a + e.u_q_v * e.i_q_a)
        p_cu = 1.5 * r * (e.i_d_a**2 + e.i_q_a**2)
        p_gap = m.torque_constant * e.i_q_a * drive.omega_e_rad_s / m.pole_pairs
        stored = 0.75 * ind * (e.i_d_a**2 + e.i_q_a**2)
        balance = (p_in - p_cu - p_gap).sum(axis=1) * dt - (stored[:, -1] - stored[:, 0])
        # tolerance: the speed is held over each sub-step while the current moves in it
        assert np.all(np.abs(balance) <= 1e-3 * np.abs(p_in).sum(axis=1) * dt), balance
    env.close()


def test_energy_over_a_cycle_from_rest_to_rest_balances():
    """Electrical input = copper loss + gear mesh loss + what MuJoCo dissipates (joint and
    reflected motor friction), between two instants one cycle apart in the grip dwell, where
    the robot is at rest in the same pose. Tolerance 2 %: the ledger's smooth friction model
    stands for MuJoCo's friction-loss constraint where it sticks."""
    env = ScaraCurrentEnv(sensor_mode="dq", ideal_sensor=True, faults=False)
    env.reset(seed=0)
    m, model = env.motors, env.model
    data = mujoco.MjData(model)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    dt = env.physics_dt
    parts = {k: [] for k in ("p_in", "p_cu", "gear", "dissipated", "s", "qd")}
    for _ in range(6):
        env.step(0)
        drive, motion = env._last_drive, env.mechanics.motion()
        e, t = drive.electrical, drive.terms
        parts["p_in"].append(1.5 * (e.u_d_v * e.i_d_a + e.u_q_v * e.i_q_a).sum(axis=0))
        parts["p_cu"].append(
            1.5 * (m.electrical.resistance[:, None] * (e.i_d_a**2 + e.i_q_a**2)).sum(axis=0)
        )
        output = motion.force - m.armature * motion.qdd - m.ratio * t.friction
        parts["gear"].append(((m.ratio * t.load - output) * motion.qd).sum(axis=0))
        states = env.mechanics._out_state[0]
        dissipated = np.empty(states.shape[0])
        for k, state in enumerate(states):
            mujoco.mj_setState(model, data, state, spec)
            mujoco.mj_forward(model, data)
            dissipated[k] = -(data.qfrc_passive[:4] + data.qfrc_constraint[:4]) @ data.qvel[:4]
        parts["dissipated"].append(dissipated)
        n = states.shape[0]
        parts["s"].append(env.runner.s_nominal - dt * (n - np.arange(n)))
        parts["qd"].append(motion.qd)
    c = {k: np.concatenate(v, axis=-1) for k, v in parts.items()}
    grip = next(s for s in env.program.segments if s.name == "grip")
    phase = np.mod(c["s"], env.program.cycle_s)
    settled = int(2.0 / dt)  # the override has reached 100 %
    one_cycle = slice(settled, settled + int(env.program.cycle_s / dt))
    n0 = settled + int(np.argmin(np.abs(phase[one_cycle] - (grip.start_s + grip.duration_s / 2))))
    n1 = n0 + int(round(env.program.cycle_s / dt))
    assert n1 < c["s"].size
    assert np.abs(c["qd"][:, [n0, n1]]).max() < 0.01  # at rest at both ends
    w = slice(n0, n1)
    e_in = c["p_in"][w].sum() * dt
    losses = (c["p_cu"][w].sum() + c["gear"][w].sum() + c["dissipated"][w].sum()) * dt
    assert c["gear"][w].sum() > 0 and c["dissipated"][w].sum() > 0
    assert losses == pytest.approx(e_in, rel=0.02)
    env.close()


def max_motor_speed_fraction(infos: list[dict], env: ScaraCurrentEnv) -> np.ndarray:
    qd = np.concatenate([i["joint_velocity"] for i in infos])
    return np.abs(qd).max(axis=0) * env.motors.ratio[:, 0] / env.motors.max_speed[:, 0]


def test_where_the_voltage_limit_bites_the_torque_left_is_what_moves_the_robot():
    """On a sagging DC link J1 cannot reach its speed: the current loop saturates, the torque
    the drive cannot give is taken from the mechanics, and the arm runs slower."""
    speeds, saturated = {}, {}
    for dc_link_v in (283.0, 170.0):
        robot = RobotParams(inverter=InverterParams(dc_link_v=dc_link_v))
        env = ScaraCurrentEnv(sensor_mode="dq", ideal_sensor=True, faults=False, robot=robot)
        env.reset(seed=0)
        infos, fractions = [], []
        for _ in range(4):
            infos.append(env.step(0)[4])
            fractions.append(env._last_drive.electrical.saturated_fraction)
        speeds[dc_link_v] = max_motor_speed_fraction(infos, env)
        saturated[dc_link_v] = np.max(fractions, axis=0)
        limit = env.motors.electrical.voltage_limit
        voltage = np.concatenate([i["motor_voltage_dq"] for i in infos])
        assert np.linalg.norm(voltage, axis=-1).max() <= limit * (1 + 1e-9)
        env.close()
    assert saturated[283.0][0] == 0.0 and saturated[170.0][0] > 0.05
    # 170 V / sqrt(3) = 98 V of back-EMF: J1 tops out near 83 % of its maximum speed
    assert speeds[170.0][0] < 0.9 < speeds[283.0][0]


def test_the_motor_speed_limit_holds_when_the_program_asks_for_more():
    """A program without headroom asks the drive for its full speed; the overshoot the servo
    would add is folded back at the speed limit."""
    program = ProgramParams(max_speed_fraction=1.0)
    env = ScaraCurrentEnv(sensor_mode="dq", ideal_sensor=True, faults=False, program=program)
    env.reset(seed=0)
    infos = steps(env, 4)
    band = env.motors.limits.overspeed_band
    fraction = max_motor_speed_fraction(infos, env)
    assert fraction[0] > 0.99  # it does run at the limit
    assert np.all(fraction <= 1.0 + band)
    # J1's joint speed, against the band in joint units
    speed = np.concatenate([i["joint_velocity"] for i in infos])[:, 0]
    assert np.abs(speed).max() < (1.0 + band) * env.motors.max_speed[0, 0] / env.motors.ratio[0, 0]
    env.close()


def test_the_current_limit_binds_once_and_the_motion_answers_it():
    """Against a reaction near the drive's peak force J2's demand passes the peak current:
    the delivered current stays at the peak and the period runs again with the torque the
    drive gave, so the joint falls behind its program."""
    j = 1
    lags = {}
    for share in (0.0, 0.95):
        env = ScaraCurrentEnv(sensor_mode="dq", ideal_sensor=True, faults=False)
        magnitude = share * env.robot_params.drives[j].peak_joint_force
        options = {"obstruction": {"joint": "J2", "magnitude": magnitude}} if share else {}
        env.reset(seed=0, options=options)
        infos = steps(env, 3)
        peak = env.motors.peak_current[j, 0]
        i_q = np.concatenate([i["motor_current_q"] for i in infos])[:, j]
        demand = np.concatenate([i["motor_torque_nm"]["demand"] for i in infos])[:, j]
        assert np.abs(i_q).max() <= peak * (1 + 1e-9)
        lags[share] = env.runner.program.evaluate(np.array([env.runner.s_nominal]))[0][j, 0]
        lags[share] -= infos[-1]["joint_position"][-1, j]
        env.close()
    assert np.abs(demand).max() > 1.05 * peak * env.motors.torque_constant[j, 0]
    assert np.mean(np.abs(i_q) > 0.99 * peak) > 0.05  # held at the limit, not above it
    assert abs(lags[0.95]) > 10 * abs(lags[0.0])  # the joint falls behind its program


def test_a_load_that_back_drives_a_motor_past_its_speed_limit_trips_the_drive():
    env = ScaraCurrentEnv(faults=FaultConfig(obstruction=None, wear=None, sensor=None))
    beyond = 2.5 * env.robot_params.drives[1].peak_joint_force
    env.reset(seed=0, options={"obstruction": {"joint": "J2", "magnitude": beyond}})
    reasons = []
    for _ in range(3):
        _, _, terminated, _, info = env.step(0)
        reasons.append(info["failure_reason"])
        if terminated:
            break
    # J2 spun up backwards drags the arm with it: whichever drive trips first ends it
    assert reasons[-1] is not None and reasons[-1].split(":")[0] in ("overspeed", "overcurrent")
    env.close()


def test_randomised_robots_draw_their_dc_link_and_loop_bandwidths():
    env = ScaraCurrentEnv(randomize=True)
    limits, bandwidths = set(), set()
    for seed in range(3):
        env.reset(seed=seed)
        limits.add(round(env.motors.electrical.voltage_limit, 6))
        bandwidths.add(tuple(np.round(env.motors.electrical.bandwidth, 3)))
    assert len(limits) == 3 and len(bandwidths) == 3
    nominal = InverterParams().voltage_limit_v
    ranges = env.randomization
    assert all(
        ranges.dc_link_scale[0] * nominal <= v <= ranges.dc_link_scale[1] * nominal for v in limits
    )
    env.close()


def test_drive_limit_parameters_refuse_bad_values():
    from scara_gym.motor.motor_bank import DriveLimitParams

    with pytest.raises(ValueError, match="overspeed_band"):
        DriveLimitParams(overspeed_band=0.0)
    with pytest.raises(ValueError, match="overspeed_trip"):
        DriveLimitParams(overspeed_trip=1.0)
    with pytest.raises(ValueError, match="speed_loop_bandwidth_hz"):
        DriveLimitParams(speed_loop_bandwidth_hz=-1.0)
    with pytest.raises(ValueError, match="max_speed_fraction"):
        ProgramParams(max_speed_fraction=1.2)
    with pytest.raises((ValueError, TypeError), match="RobotParams.inverter"):
        replace(RobotParams(), inverter=283.0)


def ledger_and_motion(seed: int = 0, steps: int = 400):
    """The default robot (closed), its ledger and a motion whose rotor speeds sweep from rest past the
    speeds the physics step resolves, with random accelerations and actuator forces."""
    env = ScaraCurrentEnv(sensor_mode="dq", ideal_sensor=True, faults=False)
    env.close()
    ledger = env.motors.ledger
    rng = np.random.default_rng(seed)
    sweep = np.linspace(-1.0, 1.0, steps) ** 3
    top = 3.0 * ledger._resolved_rad_s / (6.0 * ledger.ratio)  # beyond cogging's band
    qd = top * sweep + 1e-3 * rng.normal(size=(4, steps))
    q = rng.uniform(-3.0, 3.0, (4, 1)) + np.cumsum(qd, axis=1) * 1e-4
    motion = JointMotion(q, qd, rng.normal(size=(4, steps)), rng.normal(size=(4, steps)))
    return env, ledger, motion


def test_the_speed_loop_split_of_a_periodic_torque_follows_its_transfer_function():
    """Cancelled + left is the whole torque A sin(k theta + phi), the left part is
    A Im{j x e^{j(k theta + phi)} / (1 + j x)}, both faded to zero between a quarter and half
    the physics rate."""
    env, ledger, motion = ledger_and_motion()
    rng = np.random.default_rng(1)
    bearing = PeriodicTorque(
        amplitude=rng.uniform(0.01, 0.1, (4, 1)),
        order=np.full((4, 1), 3.6),
        phase=rng.uniform(0.0, 2 * np.pi, (4, 1)),
    )
    split = ledger.periodic(motion.q, motion.qd, bearing)
    theta, omega = ledger.ratio * motion.q, ledger.ratio * motion.qd
    for part, cancelled, left in (
        (ledger.cogging, split.cogging_cancelled, split.cogging_left),
        (bearing, split.bearing_cancelled, split.bearing_left),
    ):
        k_omega = part.order * omega
        weight = np.clip(2.0 - np.abs(k_omega) / ledger._resolved_rad_s, 0.0, 1.0)
        rotor = np.exp(1j * (part.order * theta + part.phase))
        x = k_omega / ledger.speed_loop_bandwidth
        expected_left = part.amplitude * weight * np.imag(1j * x * rotor / (1 + 1j * x))
        whole = part.amplitude * weight * np.imag(rotor)
        np.testing.assert_allclose(left, expected_left, rtol=0, atol=1e-14)
        np.testing.assert_allclose(cancelled + left, whole, rtol=0, atol=1e-14)
        assert 0.0 < weight.mean() < 1.0  # the sweep crosses the band
    np.testing.assert_allclose(split.left, split.cogging_left + split.bearing_left)


def test_periodic_torques_no_step_resolves_are_none_and_a_missing_part_is_zero():
    env, ledger, motion = ledger_and_motion()
    fast = np.full_like(motion.qd, 10.0 * ledger._resolved_rad_s) / ledger.ratio
    assert ledger.periodic(motion.q, fast, None) is None
    # a slow bearing order resolves where cogging's does not
    slow = PeriodicTorque(np.full((4, 1), 0.1), np.full((4, 1), 1e-3), np.zeros((4, 1)))
    split = ledger.periodic(motion.q, fast, slow)
    assert not split.cogging_cancelled.any() and not split.cogging_left.any()
    assert np.abs(split.bearing_cancelled).min() > 0.0
    split = ledger.periodic(motion.q, motion.qd, None)
    assert not split.bearing_cancelled.any() and not split.bearing_left.any()
    assert split.cogging_cancelled.any()


def test_the_gear_takes_its_mesh_loss_by_the_direction_of_the_power_through_it():
    """load = ((F_out - F_nl) eta^(-flow) + F_nl) / N with flow the signed power through the
    gear, smoothed to zero at rest: full either way over most of the sweep, partial near rest."""
    env, ledger, motion = ledger_and_motion()
    viscous, coulomb = np.array([0.3, 0.2, 5.0, 0.01]), np.array([0.5, 0.3, 8.0, 0.02])
    periodic = ledger.periodic(motion.q, motion.qd, None)
    terms = ledger.account(motion, viscous, coulomb, periodic)
    n, qd = ledger.ratio, motion.qd
    drives = env.robot_params.drives
    eta = np.array([[d.transmission.efficiency] for d in drives])
    smoothing = np.array([[d.motor.friction_smoothing_rad_s] for d in drives])
    friction = ledger.motor_viscous * n * qd + ledger.motor_coulomb * np.clip(
        n * qd / smoothing, -1, 1
    )
    output = motion.force - ledger.armature * motion.qdd - n * friction - n * periodic.left
    joint_smoothing = np.asarray(env.servo_params.friction_smoothing)[:, None]
    no_load = viscous[:, None] * qd + coulomb[:, None] * np.clip(qd / joint_smoothing, -1, 1)
    transmitted = output - no_load
    flow = np.clip(np.sign(transmitted) * n * qd / smoothing, -1, 1)
    assert 0.05 < np.mean(np.abs(flow) < 1) < 0.95
    expected = (transmitted * eta ** (-flow) + no_load) / n
    np.testing.assert_allclose(terms.load, expected, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(terms.friction, friction, rtol=1e-13, atol=1e-15)
    cogging = periodic.cogging_cancelled + periodic.cogging_left
    np.testing.assert_allclose(terms.cogging, cogging, rtol=0, atol=1e-15)
    parts = terms.inertia + terms.friction + terms.cogging + terms.bearing_ripple + terms.load
    np.testing.assert_array_equal(terms.demand, parts)
