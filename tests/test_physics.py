"""The signal chain obeys physics (ideal sensors, fault processes off)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from scara_gym import ScaraCurrentEnv
from scara_gym.mechanics.robot import JointFriction, RobotParams, default_friction
from scara_gym.motor.pmsm import default_drives, scale_drive

STUDY_SPEED = 0.03


def run(env: ScaraCurrentEnv, steps: int, action: int = 0):
    """Observations and infos of ``steps`` steps."""
    out = []
    for _ in range(steps):
        obs, _, _, _, info = env.step(action)
        out.append((obs, info))
    return out


def stacked(records, key):
    return np.concatenate([info[key] for _, info in records])


def test_phase_currents_balance_and_amplitude_equals_iq():
    env = ScaraCurrentEnv(sensor_mode="abc", ideal_sensor=True, faults=False)
    env.reset(seed=0)
    records = run(env, 4)
    phases = np.concatenate([obs["currents"] for obs, _ in records]).reshape(-1, 4, 3)
    i_q = stacked(records, "motor_current_q")
    assert np.abs(phases.sum(axis=-1)).max() < 1e-5
    amplitude = np.sqrt(2.0 / 3.0 * (phases**2).sum(axis=-1))
    np.testing.assert_allclose(amplitude, np.abs(i_q), atol=1e-5)
    assert np.abs(i_q).max() > 0.5  # the robot is really working
    env.close()


def test_dominant_electrical_frequency_matches_joint_speed():
    env = ScaraCurrentEnv(sensor_mode="abc", ideal_sensor=True, faults=False)
    env.reset(seed=0, options={"speed": STUDY_SPEED})
    records = run(env, 60)
    qd = stacked(records, "joint_velocity")
    phases = np.concatenate([obs["currents"] for obs, _ in records]).reshape(-1, 4, 3)
    motors = env.motors
    checked = 0
    for j in range(4):
        # the longest stretch at this joint's top (constant) speed
        speed = qd[:, j]
        steady = np.abs(speed) >= 0.995 * np.abs(speed).max()
        edges = np.flatnonzero(np.diff(np.concatenate(([0], steady.astype(int), [0]))))
        runs = list(zip(edges[::2], edges[1::2], strict=True))
        start, stop = max(runs, key=lambda r: r[1] - r[0])
        if stop - start < 480:  # at least 2 s for a frequency resolution of 0.5 Hz
            continue
        window = slice(start, stop)
        expected = (
            motors.pole_pairs[j, 0] * motors.ratio[j, 0] * abs(speed[window].mean()) / (2 * np.pi)
        )
        signal = phases[window, j, 0] - phases[window, j, 0].mean()
        n = 8 * signal.size
        spectrum = np.abs(np.fft.rfft(signal * np.hanning(signal.size), n))
        measured = np.fft.rfftfreq(n, 1.0 / env.adc_rate)[np.argmax(spectrum)]
        assert measured == pytest.approx(expected, rel=0.02, abs=0.1)
        checked += 1
    assert checked >= 2
    env.close()


def frictionless_quill_robot(payload_kg: float = 2.0) -> RobotParams:
    friction = list(default_friction())
    friction[2] = JointFriction(viscous=friction[2].viscous, coulomb=0.0)
    drives = tuple(
        scale_drive(d, cogging_fraction=0.0, coulomb_friction_nm=0.0) for d in default_drives()
    )
    return RobotParams(payload_kg=payload_kg, friction=tuple(friction), drives=drives)


@pytest.mark.parametrize("payload_kg", [0.0, 2.0, 4.0])
def test_quill_holding_current_equals_gravity_through_the_screw(payload_kg):
    robot = frictionless_quill_robot(payload_kg)
    env = ScaraCurrentEnv(
        sensor_mode="dq", ideal_sensor=True, faults=False, robot=robot, payload_kg=payload_kg
    )
    _, info = env.reset(seed=0)  # the first period: energised, holding at home
    moving_mass = sum(
        env.model.body_mass[env.model.body(b).id] for b in ("quill", "tool", "payload")
    )
    drive = robot.drives[2]
    gravity_n = moving_mass * 9.81
    # at standstill the transmission passes the held load without loss
    expected = gravity_n / drive.transmission.ratio / drive.motor.torque_constant_nm_per_a
    i_q = info["motor_current_q"][-60:, 2]
    np.testing.assert_allclose(np.abs(i_q), expected, rtol=1e-3)
    assert np.all(i_q < 0)  # pulling the quill up: against the down-positive axis
    env.close()


def test_current_implied_torque_matches_inverse_dynamics():
    """Invert the motor model on the delivered i_q and compare with MuJoCo's mj_inverse.

    The current loop delivers each demand tau_c = 0.4 ms late, so the current at a sample answers
    the motion tau_c earlier (interpolated within one physics step); inverse dynamics runs in
    MuJoCo's discrete-time form (``invdiscrete``), consistent with the implicit integrator.
    Tolerance 2 % of each joint's peak force: the linear interpolation across a step that holds
    an acceleration jump of the trapezoidal profile, J·Δa·(step share), stays below it; every
    modelled motor term (inertia, friction, cogging, efficiency) is inverted exactly.
    """
    env = ScaraCurrentEnv(sensor_mode="dq", ideal_sensor=True, faults=False)
    env.reset(seed=0)
    model, data = env.model, mujoco.MjData(env.model)
    model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_INVDISCRETE
    motors = env.motors
    errors, peaks = [], []
    for _ in range(3):
        env.step(0)
        out = env._last_motor
        _, answered = env.mechanics.sample(env._sample_rows, motors.delay_steps)
        torque = out.i_q_a * motors.torque_constant
        motor_side = (
            motors._inertia_gain * answered.qdd
            + motors.viscous * motors.ratio * answered.qd
            + motors.coulomb * np.clip(motors._speed_to_clip * answered.qd, -1, 1)
            + motors.cogging * np.sin(6.0 * out.theta_e_rad)
        )
        through = torque - motor_side
        implied = (
            through / motors.transmission_gain(through, answered.qd)
            + motors.armature * answered.qdd
        )
        inverse = np.empty_like(implied)
        for k in range(implied.shape[1]):
            data.qpos[:4], data.qvel[:4], data.qacc[:4] = (
                answered.q[:, k],
                answered.qd[:, k],
                answered.qdd[:, k],
            )
            mujoco.mj_inverse(model, data)
            inverse[:, k] = data.qfrc_inverse[:4]
        errors.append(np.abs(implied - inverse).max(axis=1))
        peaks.append(np.abs(inverse).max(axis=1))
    error, peak = np.max(errors, axis=0), np.max(peaks, axis=0)
    limit = env.mechanics.actuator_force_limit
    assert np.all(error <= 0.02 * limit), (error, limit)
    assert np.all(peak[:3] > 0.05 * limit[:3])  # the comparison covers real load
    env.close()


def test_payload_raises_rms_current_of_loaded_joints():
    rms = {}
    for payload in (0.0, 4.0):
        env = ScaraCurrentEnv(
            sensor_mode="rms", ideal_sensor=True, faults=False, payload_kg=payload
        )
        env.reset(seed=0)
        records = run(env, 6)
        currents = np.concatenate([obs["currents"] for obs, _ in records])
        rms[payload] = np.sqrt((currents**2).mean(axis=0))
        env.close()
    assert np.all(rms[4.0][:3] > 1.05 * rms[0.0][:3]), rms
