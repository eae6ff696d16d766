"""Faults, obstructions and wear show up in the currents as physics says; scenarios; bad input."""

from __future__ import annotations

import numpy as np
import pytest

from agents.baselines import ConstantAction, FixedInterval
from agents.evaluation import evaluate, mean_return
from scara_gym import ScaraCurrentEnv
from scara_gym.faults.config import FaultConfig
from scara_gym.faults.obstruction import ObstructionConfig
from scara_gym.faults.wear import WearConfig
from scara_gym.mechanics.robot import JointFriction, RobotParams, default_friction


def rms_per_joint(
    env: ScaraCurrentEnv, steps: int, options: dict | None = None, seed: int = 0
) -> np.ndarray:
    """RMS over ``steps`` periods of each joint's q-axis current (ideal dq sensor)."""
    obs, _ = env.reset(seed=seed, options=options)
    samples = []
    for _ in range(steps):
        obs, _, terminated, _, _ = env.step(0)
        samples.append(obs["currents"])
        assert not terminated
    currents = np.concatenate(samples).reshape(-1, 4, 2)
    return np.sqrt((currents**2).sum(axis=-1).mean(axis=0))


def dq_env(**kwargs) -> ScaraCurrentEnv:
    return ScaraCurrentEnv(sensor_mode="dq", ideal_sensor=True, faults=False, **kwargs)


def test_more_friction_draws_more_current_at_the_same_speed():
    friction = list(default_friction())
    friction[1] = JointFriction(viscous=3 * friction[1].viscous, coulomb=3 * friction[1].coulomb)
    slow = {"speed": 0.06}  # friction, not inertia, dominates
    base = rms_per_joint(dq_env(), 30, options=slow)
    rough = rms_per_joint(dq_env(robot=RobotParams(friction=tuple(friction))), 30, options=slow)
    assert rough[1] > 1.5 * base[1]
    np.testing.assert_allclose(rough[[0, 3]], base[[0, 3]], rtol=0.05)


def test_wear_raises_the_worn_joints_current():
    env = dq_env()
    slow = {"speed": 0.06}
    base = rms_per_joint(env, 30, options=slow)
    worn = rms_per_joint(env, 30, options={"wear": {"J1": 0.6}, **slow})
    assert worn[0] > 1.5 * base[0]
    assert abs(worn[3] - base[3]) < 0.05 * base[3] + 1e-3


def test_lower_flux_linkage_needs_more_current_for_the_same_torque():
    env = dq_env()
    base = rms_per_joint(env, 4)
    demag = rms_per_joint(env, 4, options={"demag": {"J2": 0.2}})
    assert demag[1] == pytest.approx(base[1] / 0.8, rel=0.02)
    np.testing.assert_allclose(demag[[0, 2, 3]], base[[0, 2, 3]], rtol=1e-6)


@pytest.mark.parametrize(("scenario", "joint"), [("S2", 1), ("S3", 3), ("S5", 1), ("S6", 3)])
def test_reaction_force_raises_its_joints_current_far_more_than_the_others(scenario, joint):
    env = ScaraCurrentEnv(sensor_mode="dq", ideal_sensor=True)
    clear = {"S2": "S1", "S3": "S1", "S5": "S4", "S6": "S4"}[scenario]
    base = rms_per_joint(env, 20, options={"scenario": clear})
    loaded = rms_per_joint(env, 20, options={"scenario": scenario})
    rise = loaded / base
    others = np.delete(rise, joint)
    assert rise[joint] > 1.5
    assert rise[joint] - 1 > 5 * np.max(np.abs(others - 1))


def dominant_frequency(env: ScaraCurrentEnv, scenario: str, steps: int) -> float:
    obs, _ = env.reset(seed=0, options={"scenario": scenario})
    phases = np.concatenate([env.step(0)[0]["currents"] for _ in range(steps)]).reshape(-1, 4, 3)
    signal = phases[:, 0, 0] - phases[:, 0, 0].mean()  # J1, phase a
    n = 4 * signal.size
    spectrum = np.abs(np.fft.rfft(signal * np.hanning(signal.size), n))
    return float(np.fft.rfftfreq(n, 1.0 / env.adc_rate)[np.argmax(spectrum)])


def test_faster_scenarios_have_higher_electrical_frequency():
    env = ScaraCurrentEnv(sensor_mode="abc", ideal_sensor=True)
    slow = [dominant_frequency(env, s, 40) for s in ("S1", "S2", "S3")]
    fast = [dominant_frequency(env, s, 40) for s in ("S4", "S5", "S6")]
    assert min(fast) > 1.5 * max(slow)


def test_scenarios_switch_fault_processes_off_and_label_the_state():
    env = ScaraCurrentEnv()
    for name in ("S1", "S4"):
        _, info = env.reset(seed=3, options={"scenario": name})
        for _ in range(30):
            _, _, terminated, _, info = env.step(0)
        assert info["state"] == name and not terminated
        assert np.all(info["health"] == 0.0) and info["sensor_fault"] is None
        assert env.speed_levels[0] == {"S1": 0.03, "S4": 0.06}[name]


def test_obstruction_ground_truth_follows_onset_and_duration():
    env = ScaraCurrentEnv()
    env.reset(
        seed=0,
        options={"obstruction": {"joint": "J4", "magnitude": 1.0, "onset_s": 3, "duration_s": 2}},
    )
    active = [env.step(0)[4]["obstruction"]["active"] for _ in range(7)]
    assert active == [False, False, True, True, False, False, False]


def test_maintenance_restores_health_and_counts_false_alarms():
    env = ScaraCurrentEnv(maintenance={"lead_time_s": 0.0})  # the stop starts at the flag
    env.reset(seed=0)
    *_, info = env.step(2)
    assert info["false_alarms"] == 1 and info["state"] == "maintenance"
    assert info["reward_terms"]["maintenance"] < 0
    env.reset(seed=0, options={"wear": {"J1": 0.8}})
    *_, info = env.step(2)
    assert info["false_alarms"] == 0 and info["maintenances"] == 1
    assert np.all(info["health"] == 0.0)
    speeds = [env.step(0)[0]["speed"][0] for _ in range(40)]
    assert (
        speeds[0] == 0.0 and speeds[-1] == env.speed_levels[0]
    )  # stopped for the downtime, then resumes


def test_wear_grows_with_work_so_slower_running_wears_slower():
    config = FaultConfig(
        obstruction=None, sensor=None, wear=WearConfig(rate=(1.0, 1.0), onset_fraction=(0.0, 0.0))
    )
    wear = {}
    for action in (0, 1):
        env = ScaraCurrentEnv(faults=config)
        env.reset(seed=0)
        for _ in range(60):
            *_, info = env.step(action)
        wear[action] = info["health"].copy()
    assert np.all(wear[1][:3] < 0.8 * wear[0][:3])


def test_sustained_overcurrent_fails_the_drive():
    env = ScaraCurrentEnv(faults=FaultConfig(obstruction=None, wear=None, sensor=None))
    beyond_the_drive = 1.5 * env.mechanics.actuator_force_limit[1]
    options = {
        "speed": 0.1,
        "obstruction": {"joint": "J2", "magnitude": beyond_the_drive, "onset_s": 0},
    }
    env.reset(seed=0, options=options)
    for _ in range(40):
        *_, terminated, _, info = env.step(0)
        if terminated:
            break
    assert terminated and info["failure_reason"] == "overcurrent:J2"
    assert info["reward_terms"]["failure"] < 0


def test_sensor_faults_show_in_the_channel():
    env = ScaraCurrentEnv(sensor_mode="abc", ideal_sensor=True, faults=False)
    obs, _ = env.reset(
        seed=0, options={"sensor_fault": {"kind": "dropout", "joint": "J3", "phase": "b"}}
    )
    obs, *_ = env.step(0)
    assert np.all(obs["currents"][:, 7] == 0.0) and np.any(obs["currents"][:, 6] != 0.0)
    env.reset(
        seed=0,
        options={
            "sensor_fault": {
                "kind": "drift",
                "joint": "J1",
                "phase": "a",
                "drift_rate_a_per_s": 0.5,
            }
        },
    )
    for _ in range(4):
        obs, *_ = env.step(0)
    assert obs["currents"][:, :3].sum(axis=1).mean() == pytest.approx(0.5 * 4, rel=0.15)


def test_randomized_robots_differ_per_episode_and_repeat_per_seed():
    env = ScaraCurrentEnv(randomize=True)
    env.reset(seed=1)
    a = (env.payload_kg, env.friction_scale.copy(), env.sensors.gain.copy())
    env.reset(seed=2)
    b = (env.payload_kg, env.friction_scale.copy(), env.sensors.gain.copy())
    env.reset(seed=1)
    c = (env.payload_kg, env.friction_scale.copy(), env.sensors.gain.copy())
    assert a[0] != b[0] and not np.array_equal(a[1], b[1]) and not np.array_equal(a[2], b[2])
    assert a[0] == c[0] and np.array_equal(a[1], c[1]) and np.array_equal(a[2], c[2])
    assert 0.0 <= a[0] <= 4.0


def test_same_seed_same_bytes_with_every_fault_process_and_randomisation_on():
    def trace(seed):
        env = ScaraCurrentEnv(randomize=True)
        obs, info = env.reset(seed=seed)
        out = [obs["currents"].tobytes()]
        for k in range(150):
            obs, r, terminated, _, info = env.step(k % 3 if k % 50 == 49 else 0)
            out.append(
                obs["currents"].tobytes() + info["health"].tobytes() + np.float64(r).tobytes()
            )
            if terminated:
                env.reset()
        return out

    assert trace(11) == trace(11)


@pytest.mark.parametrize(
    ("options", "match"),
    [
        ({"scenario": "S7"}, r"scenario must be one of \('S1'"),
        (
            {"obstruction": {"joint": "J5", "magnitude": 1.0}},
            r"obstruction joint must be one of \('J1'",
        ),
        ({"obstruction": {"joint": "J2", "magnitude": -1.0}}, "obstruction magnitude must be >= 0"),
        ({"obstruction": {"joint": "J2", "kind": "wall"}}, "obstruction kind must be"),
        ({"wear": {"J0": 0.5}}, "wear joint must be one of"),
        ({"wear": {"J1": 1.5}}, r"wear of J1 must lie in \[0, 1\]"),
        ({"demag": {"J2": -0.1}}, r"demag of J2 must lie in \[0, 1\)"),
        (
            {"sensor_fault": {"kind": "drift", "joint": "J1", "drift_rate_a_per_s": -1}},
            "drift_rate_a_per_s must be finite and >= 0",
        ),
        ({"sensor_fault": {"kind": "noise"}}, "sensor_fault kind must be one of"),
        ({"colour": "red"}, "unknown reset option"),
    ],
)
def test_bad_fault_options_raise_naming_the_option(options, match):
    env = ScaraCurrentEnv()
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options=options)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: WearConfig(rate=(-1.0, 1.0)), "rate must satisfy"),
        (lambda: ObstructionConfig(joints=("J9",)), "joints must be one of"),
        (
            lambda: ObstructionConfig(magnitude_fraction=(-0.1, 0.2)),
            "magnitude_fraction must satisfy",
        ),
        (lambda: ObstructionConfig(probability=1.5), r"probability must lie in \[0, 1\]"),
        (lambda: FaultConfig(overcurrent_s=0.0), "overcurrent_s must be > 0"),
    ],
)
def test_bad_fault_configs_raise(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_the_decision_problem_is_real_on_a_few_seeds():
    """Quick version of benchmarks/maintenance_problem.py (that one runs >= 30 episodes)."""
    import gymnasium as gym

    env = gym.make("ScaraCurrent-v0")
    run_to_failure = evaluate(env, ConstantAction(0), range(4))
    assert sum(s.failed for s in run_to_failure) >= 3
    always = mean_return(evaluate(env, ConstantAction(2), range(2)))
    # a call every minute: with the default lead time of 60 s, a stop every two and a half
    interval = mean_return(evaluate(env, FixedInterval(60), range(2)))
    assert always < interval
    env.close()
