"""Property-based checks: any option, action sequence or configuration either works, giving
finite observations and rewards, or raises the documented ValueError."""

from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from scara_gym import ScaraCurrentEnv
from scara_gym.envs.maintenance import MaintenanceConfig

SETTINGS = settings(
    max_examples=int(__import__("os").environ.get("SCARA_PDM_HYPOTHESIS_EXAMPLES", 25)),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)

joints = st.sampled_from(["J1", "J2", "J3", "J4", "J5", "j1", ""])
numbers = st.one_of(
    st.floats(-10, 10),
    st.sampled_from([float("nan"), float("inf"), -float("inf")]),
    st.integers(-3, 5),
)
options = st.fixed_dictionaries(
    {},
    optional={
        "scenario": st.sampled_from(["S1", "S2", "S3", "S4", "S5", "S6", "S0", "s1"]),
        "payload_kg": numbers,
        "speed": numbers,
        "obstruction": st.fixed_dictionaries(
            {"joint": joints},
            optional={
                "magnitude": numbers,
                "onset_s": numbers,
                "duration_s": numbers,
                "kind": st.sampled_from(["reaction", "contact", "wall"]),
            },
        ),
        "wear": st.dictionaries(joints, numbers, max_size=2),
        "demag": st.dictionaries(joints, numbers, max_size=2),
        "sensor_fault": st.fixed_dictionaries(
            {"kind": st.sampled_from(["drift", "dropout", "noise"]), "joint": joints},
            optional={
                "phase": st.sampled_from(["a", "b", "c", "d"]),
                "drift_rate_a_per_s": numbers,
            },
        ),
    },
)

ENV = {mode: ScaraCurrentEnv(sensor_mode=mode) for mode in ("rms", "abc")}


@SETTINGS
@given(
    options,
    st.lists(st.integers(0, 2), min_size=1, max_size=6),
    st.sampled_from(["rms", "abc"]),
    st.integers(0, 2**31 - 1),
)
def test_options_and_actions_work_or_raise_value_error(opts, actions, mode, seed):
    env = ENV[mode]
    try:
        obs, info = env.reset(seed=seed, options=opts)
    except ValueError:
        return
    assert env.observation_space.contains(obs)
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        assert np.all(np.isfinite(obs["currents"])) and np.isfinite(reward)
        assert env.observation_space.contains(obs)
        assert np.all((info["health"] >= 0) & (info["health"] <= 1))
        if terminated:
            break


@SETTINGS
@given(st.one_of(st.integers(-5, 8), st.floats(-2, 4), st.text(max_size=2), st.none()))
def test_any_action_outside_the_space_raises(action):
    env = ENV["rms"]
    env.reset(seed=0)
    if isinstance(action, int) and not isinstance(action, bool) and 0 <= action <= 2:
        env.step(action)
        return
    try:
        env.step(action)
    except ValueError as err:
        assert "action" in str(err)
    else:
        raise AssertionError(f"action {action!r} was accepted")


@SETTINGS
@given(
    st.one_of(st.floats(-2, 3), st.just(float("nan"))),
    st.one_of(st.floats(-2, 3), st.just(float("nan"))),
    st.one_of(st.floats(-100, 100), st.just(float("nan"))),
)
def test_maintenance_config_validates(nominal, slow, downtime):
    try:
        MaintenanceConfig(nominal_speed=nominal, slow_speed=slow, downtime_s=downtime)
    except ValueError as err:
        assert any(name in str(err) for name in ("nominal_speed", "slow_speed", "downtime_s"))
    else:
        assert 0 < nominal <= 1 and 0 < slow <= 1 and downtime >= 0


@SETTINGS
@given(
    st.one_of(
        st.floats(-1000, 5000), st.sampled_from([240.0, 120.0, 480.0, float("nan"), float("inf")])
    ),
    st.one_of(st.floats(-1000, 5000), st.sampled_from([960.0, 1920.0, 480.0, float("nan")])),
)
@example(adc_rate=2.2250738585e-313, physics_rate=1.0)  # a subnormal rate: the ratio overflows
def test_rates_work_or_raise(adc_rate, physics_rate):
    try:
        env = ScaraCurrentEnv(adc_rate=adc_rate, physics_rate=physics_rate, decision_period=0.5)
    except ValueError as err:
        assert any(name in str(err) for name in ("adc_rate", "physics_rate", "decision_period"))
        return
    obs, _ = env.reset(seed=0)
    assert obs["currents"].shape[0] == round(0.5 * adc_rate)
    env.close()
