"""The signal chain obeys physics (ideal sensors, fault processes off)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from scara_gym import ScaraCurrentEnv
from scara_gym.mechanics.robot import JointFriction, RobotParams, default_friction
from scara_gym.motor.pmsm import JointMotion, default_drives, scale_drive
from scara_gym.sensors.anti_alias import AntiAliasParams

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


def test_phase_currents_balance_and_amplitude_equals_the_dq_current():
    env = ScaraCurrentEnv(
        sensor_mode="abc",
        ideal_sensor=True,
        faults=False,
        anti_alias=AntiAliasParams(enabled=False),
    )
    env.reset(seed=0)
    records = run(env, 4)
    phases = np.concatenate([obs["currents"] for obs, _ in records]).reshape(-1, 4, 3)
    i_q = stacked(records, "motor_current_q")
    i_d = stacked(records, "motor_current_d")
    assert np.abs(phases.sum(axis=-1)).max() < 1e-5
    amplitude = np.sqrt(2.0 / 3.0 * (phases**2).sum(axis=-1))
    np.testing.assert_allclose(amplitude, np.hypot(i_d, i_q), atol=1e-5)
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
        # the longest stretch at this joint's top (constant) speed, over the speed ripple the
        # uncancelled cogging leaves (averaged over 0.1 s)
        speed = qd[:, j]
        smooth = np.convolve(np.abs(speed), np.ones(24) / 24, mode="same")
        steady = smooth >= 0.995 * smooth.max()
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


def test_delivered_torque_matches_inverse_dynamics_through_the_ledger():
    """MuJoCo's inverse dynamics of the motion, put through the torque ledger, against the
    torque the delivered current makes.

    Inverse dynamics runs in MuJoCo's discrete-time form (``invdiscrete``), consistent with the
    implicit integrator. Tolerance 2 % of each drive's peak torque: the current at a sample
    instant ends the sub-step before it, held against that step's demand, and the current loop
    (0.4 ms) leaves 7 % of a step's change in demand still to come; every
    modelled term (inertia, friction, efficiency) is inverted exactly. Cogging is off so that
    no periodic force goes to MuJoCo besides the actuator's.
    """
    drives = tuple(scale_drive(d, cogging_fraction=0.0) for d in default_drives())
    env = ScaraCurrentEnv(
        sensor_mode="dq", ideal_sensor=True, faults=False, robot=RobotParams(drives=drives)
    )
    env.reset(seed=0)
    model, data = env.model, mujoco.MjData(env.model)
    model.opt.enableflags |= mujoco.mjtEnableBit.mjENBL_INVDISCRETE
    motors = env.motors
    peak_torque = (motors.peak_current * motors.torque_constant)[:, 0]
    errors, peaks = [], []
    for _ in range(3):
        env.step(0)
        out = env._last_motor
        # the current at a sample instant ended the sub-step before it: compare that step's demand
        rows = env._sample_rows
        motion = env.mechanics.motion().columns(slice(rows.start - 1, None, rows.step))
        inverse = np.empty_like(motion.force)
        for k in range(inverse.shape[1]):
            data.qpos[:4], data.qvel[:4], data.qacc[:4] = (
                motion.q[:, k],
                motion.qd[:, k],
                motion.qdd[:, k],
            )
            mujoco.mj_inverse(model, data)
            inverse[:, k] = data.qfrc_inverse[:4]
        implied = motors.ledger.account(
            JointMotion(motion.q, motion.qd, motion.qdd, inverse), *env._joint_friction, None
        ).demand
        delivered = out.i_q_a * motors.torque_constant
        errors.append(np.abs(implied - delivered).max(axis=1))
        peaks.append(np.abs(implied).max(axis=1))
    error, peak = np.max(errors, axis=0), np.max(peaks, axis=0)
    assert np.all(error <= 0.02 * peak_torque), (error, peak_torque)
    assert np.all(peak[:3] > 0.05 * peak_torque[:3])  # the comparison covers real load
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
