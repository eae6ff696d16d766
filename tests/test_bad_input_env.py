"""Bad input to the simulator fails at once with a one-line error naming the parameter.

Constructor arguments, parameter dataclasses and reset options each refuse wrong kinds,
non-finite numbers and values out of range; valid edge values still run; and an ended
episode cannot be stepped on.
"""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

from scara_gym.envs.maintenance import MaintenanceConfig, RewardWeights
from scara_gym.envs.scara_current import RandomizationRanges, ResetNeeded, ScaraCurrentEnv
from scara_gym.faults.config import FaultConfig
from scara_gym.faults.obstruction import MAX_OBSTRUCTION_PEAK_MULTIPLE, ObstructionConfig
from scara_gym.faults.sensor_faults import SensorFaultConfig
from scara_gym.faults.wear import WearConfig
from scara_gym.mechanics.robot import RobotParams, default_friction
from scara_gym.motor.pmsm import JointDrive, PMSMParams, Transmission
from scara_gym.program.cycle import ProgramParams, TaughtPoint
from scara_gym.sensors.hall import ADCParams, HallSensorParams, RMSTransducerParams
from scara_gym.servo.drive_loops import ServoParams

NAN, INF = float("nan"), float("inf")

#: One instance of every parameter dataclass of the simulator.
PARAMETER_INSTANCES = [
    WearConfig(),
    ObstructionConfig(),
    SensorFaultConfig(),
    FaultConfig(),
    MaintenanceConfig(),
    RewardWeights(),
    RandomizationRanges(),
    HallSensorParams(),
    ADCParams(),
    RMSTransducerParams(),
    default_friction()[0],
    RobotParams(),
    TaughtPoint(0.26, -0.25, 0.05, 0.0),
    ProgramParams(),
    PMSMParams(),
    Transmission(50.0, 0.75),
    ServoParams(),
]


@pytest.fixture
def env():
    e = ScaraCurrentEnv()
    yield e
    e.close()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"width": 0}, r"width must be an integer and lie in \[1, 640\]"),
        ({"width": -5}, "width"),
        ({"width": 1.5}, "width must be an integer"),
        ({"width": True}, "width must be an integer"),
        ({"height": 10_000}, r"height must be an integer and lie in \[1, 480\]"),
        ({"camera_name": "side"}, r"camera_name must be one of \('overview', 'top'\)"),
        ({"render_mode": ["human"]}, "render_mode must be one of"),
        ({"payload_kg": "2"}, r"payload_kg must be a real number and lie in \[0, 4\] kg"),
        ({"payload_kg": NAN}, r"payload_kg must lie in \[0, 4\]"),
        ({"decision_period": "1"}, "decision_period must be a real number"),
        ({"decision_period": INF}, r"decision_period must lie in \(0, 3600\] s"),
        ({"adc_rate": NAN}, r"adc_rate must lie in \(0, 100000\] Hz"),
        ({"decision_period": 1e9}, r"decision_period must lie in \(0, 3600\] s, got 1000000000.0"),
        ({"adc_rate": 1e6, "physics_rate": 2e6}, r"adc_rate must lie in \(0, 100000\] Hz"),
        ({"physics_rate": 1e6}, r"physics_rate must lie in \(0, 200000\] Hz"),
        (
            {"decision_period": 3600.0, "adc_rate": 2400.0, "physics_rate": 4800.0},
            "decision_period \\* physics_rate must be at most 4,000,000 physics steps",
        ),
        ({"faults": "yes"}, "faults must be True .* or a FaultConfig"),
        ({"faults": 1}, "faults must be True .* or a FaultConfig"),
        ({"randomize": "no"}, "randomize must be true or false"),
        ({"ideal_sensor": 1}, "ideal_sensor must be true or false"),
        ({"sensor": 3}, "sensor must be one of .* or a HallSensorParams"),
        ({"sensor_mode": None}, "sensor_mode must be one of"),
        ({"maintenance": 5}, "maintenance must be a MaintenanceConfig, a dict of its fields"),
        ({"maintenance": {"downtime": 5}}, "maintenance has no field 'downtime'; its fields are"),
        ({"maintenance": {"lead_time_s": -1.0}}, "MaintenanceConfig.lead_time_s must be >= 0"),
        ({"robot": "default"}, "robot must be a RobotParams or None"),
        (
            {"faults": FaultConfig(obstruction=ObstructionConfig(magnitude_fraction=(0.1, 50.0)))},
            "ObstructionConfig.magnitude_fraction must stay <=",
        ),
    ],
)
def test_bad_constructor_arguments_raise_naming_the_argument(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ScaraCurrentEnv(**kwargs)


def test_gym_make_refuses_a_decision_period_beyond_an_hour_before_allocating():
    with pytest.raises(ValueError, match=r"decision_period must lie in \(0, 3600\] s"):
        gym.make("ScaraCurrent-v0", decision_period=1e9)


def test_gym_make_refuses_a_zero_width_image():
    with pytest.raises(ValueError, match="width"):
        gym.make("ScaraCurrent-v0", render_mode="rgb_array", width=0)


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: WearConfig(friction_gain=NAN), "WearConfig.friction_gain must be >= 0 and finite"),
        (lambda: WearConfig(life_work_j=(1.0, 2.0)), "WearConfig.life_work_j must be a tuple of 4"),
        (lambda: WearConfig(life_work_j=100.0), "WearConfig.life_work_j must be a tuple of 4"),
        (lambda: WearConfig(life_work_j=(1.0, 2.0, -3.0, 4.0)), r"life_work_j\[2\] must be > 0"),
        (lambda: WearConfig(demag_fraction=1.0), r"WearConfig.demag_fraction must lie in \[0, 1\)"),
        (lambda: WearConfig(rate="fast"), "WearConfig.rate must be a \\(low, high\\) pair"),
        (lambda: ObstructionConfig(joints="J2"), "ObstructionConfig.joints must be a tuple"),
        (lambda: ObstructionConfig(onset_s=(1.0, INF)), "ObstructionConfig.onset_s must satisfy"),
        (lambda: ObstructionConfig(probability="0.3"), "ObstructionConfig.probability"),
        (lambda: SensorFaultConfig(onset_s=5.0), "SensorFaultConfig.onset_s must be a"),
        (lambda: SensorFaultConfig(probability=NAN), r"probability must lie in \[0, 1\]"),
        (lambda: FaultConfig(wear=True), "FaultConfig.wear must be a WearConfig or None"),
        (lambda: FaultConfig(overcurrent_s=INF), "FaultConfig.overcurrent_s must be > 0"),
        (lambda: MaintenanceConfig(downtime_s=NAN), "MaintenanceConfig.downtime_s must be >= 0"),
        (lambda: MaintenanceConfig(slow_speed="0.5"), "MaintenanceConfig.slow_speed"),
        (lambda: RewardWeights(failure_cost=-INF), "RewardWeights.failure_cost must be >= 0"),
        (lambda: RandomizationRanges(flux_scale=(0.0, 1.0)), "RandomizationRanges.flux_scale"),
        (lambda: RandomizationRanges(payload_kg=(0.0, 9.0)), "RandomizationRanges.payload_kg"),
        (lambda: HallSensorParams(bandwidth_hz=0.0), "HallSensorParams.bandwidth_hz must be > 0"),
        (lambda: HallSensorParams(gain_error=1.0), "HallSensorParams.gain_error"),
        (lambda: ADCParams(bits=12.0), "ADCParams.bits must be an integer"),
        (lambda: ADCParams(bits=0), r"ADCParams.bits must be an integer and lie in \[1, 32\]"),
        (lambda: ADCParams(emi_min_fraction=0.5, emi_max_fraction=0.2), "emi_max_fraction"),
        (lambda: RMSTransducerParams(0.0), "RMSTransducerParams.averaging_time_constant_s"),
        (lambda: RobotParams(payload_kg="2"), "RobotParams.payload_kg must be a real number"),
        (lambda: RobotParams(friction=()), "RobotParams.friction must be a tuple of 4"),
        (lambda: TaughtPoint(NAN, 0.2, 0.05, 0.0), "TaughtPoint.x_m must be finite"),
        (lambda: ProgramParams(dwell_s=0.0), "ProgramParams.dwell_s must be > 0"),
        (lambda: ProgramParams(max_accel=(1.0, 2.0, 3.0)), "ProgramParams.max_accel"),
        (lambda: ProgramParams(profile="sine"), "ProgramParams.profile must be one of"),
        (lambda: PMSMParams(pole_pairs=0), "PMSMParams.pole_pairs must be an integer"),
        (lambda: PMSMParams(flux_linkage_wb=-0.04), "PMSMParams.flux_linkage_wb must be > 0"),
        (lambda: Transmission(50.0, 1.5), r"Transmission.efficiency must lie in \(0, 1\]"),
        (lambda: JointDrive(None, Transmission(50.0, 0.75)), "JointDrive.motor must be a"),
        (lambda: ServoParams(damping_ratio=NAN), "ServoParams.damping_ratio must be > 0"),
        (lambda: ServoParams(position_bandwidth_hz=(8.0,)), "ServoParams.position_bandwidth_hz"),
    ],
)
def test_bad_parameter_dataclasses_raise_naming_the_field(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def _number_fields(instance) -> list[tuple[str, bool]]:
    """(name, is a tuple of floats) of each float or float-tuple field of ``instance``."""
    out = []
    for f in dataclasses.fields(instance):
        value = getattr(instance, f.name)
        if type(value) is float:
            out.append((f.name, False))
        elif isinstance(value, tuple) and value and all(type(v) is float for v in value):
            out.append((f.name, True))
    return out


@pytest.mark.parametrize("bad", [NAN, INF, "1"], ids=["nan", "inf", "str"])
@pytest.mark.parametrize("instance", PARAMETER_INSTANCES, ids=lambda x: type(x).__name__)
def test_every_number_of_every_parameter_dataclass_refuses_a_bad_value(instance, bad):
    """No float field (nor entry of a float tuple) of any parameter dataclass takes NaN,
    infinity or a string."""
    fields = _number_fields(instance)
    assert fields, f"{type(instance).__name__} has no number field to check"
    for name, is_tuple in fields:
        value = (bad, *getattr(instance, name)[1:]) if is_tuple else bad
        with pytest.raises(ValueError, match=rf"{type(instance).__name__}\.{name}"):
            dataclasses.replace(instance, **{name: value})


@pytest.mark.parametrize(
    ("options", "match"),
    [
        (
            {"obstruction": {"joint": "J2", "magnitude": 1e9}},
            "obstruction magnitude must be >= 0 and at most 164.6 N·m on J2",
        ),
        ({"obstruction": {"joint": "J3", "magnitude": INF}}, "obstruction magnitude .* N on J3"),
        ({"obstruction": {"joint": "J2", "magnitude": NAN}}, "obstruction magnitude"),
        (
            {"obstruction": {"joint": "J2", "magnitude": "5"}},
            "obstruction magnitude must be a real number",
        ),
        (
            {"obstruction": {"joint": "J2", "magnitude": 1.0, "onset_s": INF}},
            "obstruction onset_s must be >= 0 s and finite",
        ),
        (
            {"obstruction": {"joint": "J2", "magnitude": 1.0, "duration_s": NAN}},
            "obstruction duration_s must be >= 0",
        ),
        ({"obstruction": {"joint": "J2"}}, "a reaction obstruction needs 'magnitude'"),
        ({"obstruction": {"magnitude": 3.0}}, "a reaction obstruction needs 'joint'"),
        (
            {"obstruction": {"kind": "reaction", "onset_s": 1.0}},
            "a reaction obstruction needs 'joint' and 'magnitude'",
        ),
        ({"obstruction": {"joint": "J2", "force": 1.0}}, r"unknown obstruction keys \['force'\]"),
        ({"obstruction": {"joint": "J9", "magnitude": 1.0}}, "obstruction joint must be one of"),
        ({"obstruction": ["J2", 1.0]}, "obstruction option must be a dict"),
        ({"wear": [0.5, 0.5, 0.5, 0.5]}, "wear option must be a dict such as"),
        ({"wear": {"J1": "0.5"}}, "wear of J1 must be a real number"),
        ({"wear": {"J1": NAN}}, r"wear of J1 must lie in \[0, 1\]"),
        ({"wear": {1: 0.5}}, "wear joint must be one of"),
        ({"demag": {"J2": 1.0}}, r"demag of J2 must lie in \[0, 1\)"),
        ({"demag": 0.2}, "demag option must be a dict"),
        ({"sensor_fault": {"onset_s": NAN}}, "sensor_fault onset_s must be finite"),
        (
            {"sensor_fault": {"drift_rate_a_per_s": INF}},
            "sensor_fault drift_rate_a_per_s must be finite",
        ),
        ({"sensor_fault": {"phase": "b"}}, "sensor_fault phase must be one of"),
        ({"sensor_fault": {"severity": 1}}, r"unknown sensor_fault keys \['severity'\]"),
        ({"sensor_fault": "drift"}, "sensor_fault option must be a dict"),
        ({"scenario": ["S1"]}, "scenario must be one of"),
        ({"payload_kg": "2"}, "payload_kg must be a real number"),
        ({"payload_kg": True}, "payload_kg must be a real number"),
        ({"speed": NAN}, r"speed must lie in \(0, 1\]"),
        ({"colour": "red"}, r"unknown reset option\(s\) \['colour'\]"),
    ],
)
def test_bad_reset_options_raise_naming_the_option(env, options, match):
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options=options)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"options": [("speed", 1.0)]}, "options must be a dict of reset options"),
        ({"seed": -1}, "seed must be None or an integer >= 0"),
        ({"seed": "1"}, "seed must be None or an integer >= 0"),
        ({"seed": 1.5}, "seed must be None or an integer >= 0"),
    ],
)
def test_bad_reset_arguments_raise_naming_them(env, kwargs, match):
    with pytest.raises(ValueError, match=match):
        env.reset(**kwargs)


def test_a_refused_reset_leaves_no_episode_to_step(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="obstruction magnitude"):
        env.reset(seed=1, options={"obstruction": {"joint": "J2", "magnitude": 1e9}})
    with pytest.raises(ResetNeeded, match=r"call reset\(\) before step\(\)"):
        env.step(0)


def test_obstruction_limit_is_the_documented_multiple_of_the_peak_drive_force(env):
    for limit, drive in zip(env.obstruction_limit, env.robot_params.drives, strict=True):
        m = drive.motor
        peak = m.peak_current_a * m.torque_constant_nm_per_a * drive.transmission.ratio
        assert limit == pytest.approx(MAX_OBSTRUCTION_PEAK_MULTIPLE * peak)


def test_valid_edge_values_are_accepted():
    env = ScaraCurrentEnv(
        payload_kg=np.float32(4.0),
        randomize=np.bool_(False),
        faults=None,
        render_mode="rgb_array",
        width=1,
        height=1,
        camera_name="top",
    )
    limit = float(env.obstruction_limit[3])
    options = {
        "payload_kg": 0,
        "speed": 1,
        "obstruction": {"joint": "J4", "magnitude": limit, "onset_s": 0, "duration_s": INF},
        "wear": {"J1": 0.0, "J2": 1.0},
        "demag": {"J3": 0.99},
        "sensor_fault": {"kind": "drift", "drift_rate_a_per_s": 0},
    }
    obs, info = env.reset(seed=np.int64(3), options=options)
    assert env.payload_kg == 0.0
    assert info["obstruction"]["magnitude"] == limit
    _, info = env.reset(seed=0, options={"obstruction": {"kind": "contact"}})  # no joint/force
    assert info["obstruction"]["kind"] == "contact"
    assert env.render().shape == (1, 1, 3)
    env.close()
    longest = ScaraCurrentEnv(decision_period=3600.0)  # an hour per decision: the upper bound
    assert longest.samples_per_step == 3600 * 240 and longest.physics_steps == 3600 * 960
    longest.close()
    fastest = ScaraCurrentEnv(adc_rate=100e3, physics_rate=200e3, decision_period=0.01)
    assert fastest.samples_per_step == 1000
    fastest.close()
    for config in (
        WearConfig(life_work_j=[1.0, 2.0, 3.0, 4.0], demag_fraction=0.0, failure_threshold=1.0),
        ObstructionConfig(probability=1.0, joints=(), magnitude_fraction=(0.0, 0.0)),
        MaintenanceConfig(nominal_speed=1.0, downtime_s=0.0, healthy_wear=0.0),
        ADCParams(bits=32, emi_rate_per_s=0.0),
    ):
        assert dataclasses.replace(config) == config


def test_step_after_termination_raises_until_reset(env):
    with pytest.raises(ResetNeeded, match=r"call reset\(\) before step\(\)"):
        env.step(0)
    beyond = float(env.obstruction_limit[1])  # more than the drive can meet: it soon trips
    env.reset(seed=0, options={"obstruction": {"joint": "J2", "magnitude": beyond}})
    for _ in range(3):
        _, _, terminated, _, info = env.step(0)
        if terminated:
            break
    assert terminated and info["failure_reason"] in ("overcurrent:J2", "overspeed:J2")
    time_at_end = env.time_s
    for _ in range(2):
        with pytest.raises(ResetNeeded, match=r"episode ended \(terminated=True\)"):
            env.step(0)
    assert env.time_s == time_at_end
    env.reset(seed=1)
    assert not env.step(0)[2]


def test_a_vector_env_resets_a_terminated_episode_itself():
    envs = gym.vector.SyncVectorEnv([lambda: gym.make("ScaraCurrent-v0")])
    beyond = float(envs.envs[0].unwrapped.obstruction_limit[1])
    envs.reset(seed=0, options={"obstruction": {"joint": "J2", "magnitude": beyond}})
    for _ in range(3):
        _, _, terminated, _, _ = envs.step(np.array([0]))
        if terminated[0]:
            break
    assert terminated[0]
    envs.step(np.array([0]))  # the next-step autoreset: no ResetNeeded
    _, _, terminated, _, _ = envs.step(np.array([0]))
    assert not terminated[0]
    envs.close()
