"""Sampling as a PLC does it: the anti-alias filter, ADC-rate presets, per-joint sensor ranges.

The filter's response is checked against the Butterworth closed form and a time-domain
simulation of the analog filter; the matched full scales against each motor's peak current;
the unfiltered chain against digests of the samples the sensor bank gave before the filter
and the per-joint ranges existed.
"""

from __future__ import annotations

import hashlib
import types

import gymnasium as gym
import numpy as np
import pytest
from scipy import signal

from scara_gym import ScaraCurrentEnv
from scara_gym.envs.arguments import resolve_adc_rate
from scara_gym.sensors.anti_alias import AntiAliasParams, attenuation_db, frequency_response
from scara_gym.sensors.current_sensor import (
    MATCHED_RANGE_FACTOR,
    CurrentSensorBank,
    SensorFaultState,
)
from scara_gym.sensors.hall import (
    ADC_RATE_PRESETS,
    ADCParams,
    HallSensorParams,
    RMSTransducerParams,
)

RATE_HZ = 240.0
OFF = AntiAliasParams(enabled=False)
#: a physics rate each preset works with (an integer multiple >= 2 of the ADC rate)
PRESET_PHYSICS_HZ = {"plc": 960.0, "plc_fast": 4000.0, "drive": 32000.0}


def bank(mode="abc", ideal=True, rate=RATE_HZ, **kwargs) -> CurrentSensorBank:
    adc = kwargs.pop("adc", ADCParams())
    return CurrentSensorBank(
        mode, HallSensorParams(), adc, RMSTransducerParams(), 4, 1.0 / rate, ideal, **kwargs
    )


def constant_speed(f_e_hz, i_q, n=480, rate=RATE_HZ, i_d=0.0, theta0=0.3, t0=0.0):
    """Motor quantities (joints, samples) at constant electrical frequencies ``f_e_hz`` (4,)
    and currents, sampled at ``rate`` from ``t0``; only what the sensor bank reads."""
    t = t0 + (np.arange(n) + 1) / rate
    omega = 2.0 * np.pi * np.asarray(f_e_hz, dtype=float)[:, None] * np.ones(n)
    ones = np.ones((4, n))
    return types.SimpleNamespace(
        negative_sequence_a=None,
        i_d_a=np.asarray(i_d, dtype=float).reshape(-1, 1) * ones,
        i_q_a=np.asarray(i_q, dtype=float).reshape(-1, 1) * ones,
        theta_e_rad=omega * t + theta0,
        omega_e_rad_s=omega,
    )


def butterworth_gain(f_hz, cutoff_hz, order):
    """|H(j·2πf)| of a Butterworth low-pass, the closed form."""
    return 1.0 / np.sqrt(1.0 + (np.abs(f_hz) / cutoff_hz) ** (2 * order))


# ----------------------------------------------------------------------------- the filter
@pytest.mark.parametrize("f_over_fs", [0.5, 1.0, 1.7, 3.3])
def test_a_tone_above_nyquist_is_attenuated_by_the_design_figure(f_over_fs):
    """J1 turning with f_e at and above Nyquist: the sampled phase amplitude is |H| x i_q."""
    params = AntiAliasParams()
    f = f_over_fs * RATE_HZ
    motor = constant_speed([f, 0.0, 0.0, 0.0], [2.0, 1.0, 1.0, 1.0])
    phases = bank("abc").measure(motor, np.random.default_rng(0)).reshape(-1, 4, 3)
    amplitude = np.sqrt(2.0 / 3.0 * (phases.astype(np.float64) ** 2).sum(axis=-1))
    design = butterworth_gain(f, params.cutoff_fraction * RATE_HZ, params.order)
    np.testing.assert_allclose(amplitude[:, 0], 2.0 * design, rtol=1e-6)
    np.testing.assert_allclose(amplitude[:, 1:], 1.0, rtol=1e-6)  # standstill: DC gain 1
    measured_db = -20.0 * np.log10(amplitude[:, 0].mean() / 2.0)
    assert measured_db == pytest.approx(attenuation_db(params, f, RATE_HZ), abs=1e-4)
    unfiltered = bank("abc", anti_alias=OFF).measure(motor, np.random.default_rng(0))
    amplitude_off = np.sqrt(2.0 / 3.0 * (unfiltered.reshape(-1, 4, 3)[:, 0] ** 2).sum(axis=-1))
    np.testing.assert_allclose(amplitude_off, 2.0, rtol=1e-6)


def test_the_default_filter_figures_are_those_documented():
    """Order 2 at 0.4·f_s: -3 dB at the cut-off, 5.4 dB at Nyquist, 16.0 dB at f_s."""
    params = AntiAliasParams()
    assert (params.order, params.cutoff_fraction, params.enabled) == (2, 0.4, True)
    assert attenuation_db(params, 0.4 * RATE_HZ, RATE_HZ) == pytest.approx(3.0103, abs=1e-3)
    assert attenuation_db(params, 0.5 * RATE_HZ, RATE_HZ) == pytest.approx(5.37, abs=0.01)
    assert attenuation_db(params, RATE_HZ, RATE_HZ) == pytest.approx(16.03, abs=0.01)
    assert attenuation_db(params, 0.2 * RATE_HZ, RATE_HZ) < 0.3  # the band a model reads


@pytest.mark.parametrize("order", [1, 2, 4])
def test_the_response_is_the_analog_butterworth_filter(order):
    """H(j·2πf) equals scipy's analog Butterworth design, magnitude and phase, both signs of f."""
    params = AntiAliasParams(order=order, cutoff_fraction=0.3)
    f = np.array([-500.0, -72.0, 0.0, 10.0, 72.0, 120.0, 408.0])
    b, a = signal.butter(order, 2.0 * np.pi * 0.3 * RATE_HZ, analog=True)
    _, expected = signal.freqs(b, a, worN=2.0 * np.pi * f)
    np.testing.assert_allclose(frequency_response(params, f, RATE_HZ), expected, atol=1e-12)


@pytest.mark.parametrize("f_e_hz", [408.0, -213.0, 30.0])
def test_the_sampled_phases_equal_a_time_domain_simulation_of_the_filter(f_e_hz):
    """The complex gain on i_d + j·i_q gives, at constant dq and speed, the samples of the
    three phase currents passed through the analog filter in the time domain (phase included,
    either direction of rotation)."""
    params = AntiAliasParams()
    fine_hz, settle_s, i_q, i_d, theta0 = 96_000.0, 0.1, 1.5, 0.2, 0.3
    n_fine = int(round(2 * settle_s * fine_hz))
    t = np.arange(n_fine + 1) / fine_hz
    theta = 2.0 * np.pi * f_e_hz * t + theta0
    b, a = signal.butter(params.order, 2.0 * np.pi * params.cutoff_hz(RATE_HZ), analog=True)
    system = signal.lti(b, a)
    filtered = []
    for shift in (0.0, -2.0 * np.pi / 3.0, 2.0 * np.pi / 3.0):
        phase = i_d * np.cos(theta + shift) - i_q * np.sin(theta + shift)
        filtered.append(signal.lsim(system, phase, t)[1])
    # ADC instants in the second half, once the filter has settled
    n = int(round(settle_s * RATE_HZ))
    rows = np.round((settle_s + (np.arange(n) + 1) / RATE_HZ) * fine_hz).astype(int)
    reference = np.stack(filtered, axis=-1)[rows]
    motor = constant_speed([f_e_hz] * 4, [i_q] * 4, n=n, i_d=[i_d] * 4, theta0=theta0, t0=settle_s)
    samples = bank("abc").measure(motor, np.random.default_rng(0)).reshape(n, 4, 3)
    np.testing.assert_allclose(samples[:, 0], reference, atol=2e-4)


def test_rms_mode_passes_the_level_and_filters_the_converter_ripple():
    """In "rms" mode the slow RMS level passes at gain 1; the converter's 2·f_e ripple residue
    (which would alias) shrinks by |H(j·2ω_e)|."""
    f_e = 0.35 * RATE_HZ  # ripple at 0.7·f_s, above Nyquist
    n = 2400
    motor = constant_speed([f_e, 0.0, f_e, 0.0], [2.0, 1.0, 2.0, 1.0], n=n, i_d=0.5)
    on = bank("rms").measure(motor, np.random.default_rng(0)).astype(np.float64)
    off = bank("rms", anti_alias=OFF).measure(motor, np.random.default_rng(0)).astype(float)
    late = slice(n // 2, None)  # the converter's level has settled (tau = 50 ms)
    level = np.sqrt((2.0**2 + 0.5**2) / 2.0)
    np.testing.assert_allclose(on[late].mean(axis=0)[[0, 2]], level, rtol=1e-4)
    standstill = abs(0.5 * np.cos(0.3) - 1.0 * np.sin(0.3))  # phase a carries DC
    np.testing.assert_allclose(on[late][:, [1, 3]], standstill, rtol=1e-6)
    ripple_on = (on[late, 0] ** 2).std()
    ripple_off = (off[late, 0] ** 2).std()
    design = butterworth_gain(2.0 * f_e, 0.4 * RATE_HZ, 2)
    assert ripple_off > 1e-3  # there is a ripple residue to filter
    assert ripple_on / ripple_off == pytest.approx(design, rel=0.03)


def test_the_rms_converter_carries_its_state_from_period_to_period():
    """Two periods measured in turn read as one period of twice their length: the converter's
    averaging state carries over (ideal sensors: nothing else acts)."""
    motor = constant_speed([30.0, 0.0, 75.0, 130.0], [2.0, 1.0, 1.5, 0.5], n=480, i_d=0.2)
    whole = bank("rms").measure(motor, np.random.default_rng(0))
    sensors = bank("rms")
    fields = ("i_d_a", "i_q_a", "theta_e_rad", "omega_e_rad_s")
    halves = [
        sensors.measure(
            types.SimpleNamespace(
                negative_sequence_a=None, **{k: getattr(motor, k)[:, part] for k in fields}
            ),
            np.random.default_rng(0),
        )
        for part in (slice(0, 240), slice(240, 480))
    ]
    np.testing.assert_array_equal(np.concatenate(halves), whole)
    assert whole[0, 0] < 0.5 * whole[-1, 0]  # the level rises from an empty converter


def test_ideal_sensors_keep_the_filter_unless_it_is_switched_off():
    motor = constant_speed([300.0] * 4, [1.0] * 4)
    ideal = bank("abc", ideal=True).measure(motor, np.random.default_rng(0)).reshape(-1, 4, 3)
    magnitude = np.sqrt(2.0 / 3.0 * (ideal**2).sum(axis=-1))
    gain = butterworth_gain(300.0, 0.4 * RATE_HZ, 2)
    np.testing.assert_allclose(magnitude, gain, rtol=1e-5)
    off = bank("abc", ideal=True, anti_alias=OFF).measure(motor, np.random.default_rng(0))
    np.testing.assert_allclose(np.sqrt(2.0 / 3.0 * (off.reshape(-1, 4, 3) ** 2).sum(-1)), 1.0)


def test_the_drives_dq_report_has_no_plc_filter():
    """ "dq" is the drive's own report, sampled at its PWM rate: i_q comes back whole at 300 Hz,
    where the PLC's filter would pass a tenth of it."""
    motor = constant_speed([300.0] * 4, [1.0] * 4)
    dq = bank("dq", ideal=True).measure(motor, np.random.default_rng(0))
    np.testing.assert_allclose(dq[:, 1::2], 1.0, atol=1e-6)  # exactly i_q back
    np.testing.assert_allclose(dq[:, 0::2], 0.0, atol=1e-6)


# ----------------------------------------------------------------------------- the chain off
#: sha256 (first 16 hex digits) of the ADC codes the unfiltered chain gave on the synthetic
#: input below before the filter and the per-joint ranges were added (eb57edc): mode, fault
_TODAYS_DIGESTS = {
    ("abc", False): "5ce87bc68039c036",
    ("abc", True): "73d27cf9d101859d",
    ("dq", False): "abfa66e342795c6e",
    ("dq", True): "c5362a8988706f82",
    ("rms", False): "2107ec2fd7006cd3",
    ("rms", True): "904f8eb74e567158",
}


def _legacy_input(n=48):
    t = (np.arange(n) + 1) / RATE_HZ
    omega = 2 * np.pi * np.array([30.0, -55.0, 5.0, 170.0])[:, None] * np.ones(n)
    return types.SimpleNamespace(
        negative_sequence_a=None,
        i_d_a=np.array([0.05, -0.02, 0.0, 0.1])[:, None] * np.ones(n),
        i_q_a=np.array([3.0, -1.5, 0.8, 2.5])[:, None] + 0.3 * np.sin(2 * np.pi * 2.0 * t),
        theta_e_rad=omega * t + np.array([0.1, 1.0, 2.0, 3.0])[:, None],
        omega_e_rad_s=omega,
    )


def _legacy_faults(n_phases):
    faults = SensorFaultState()
    faults.drift_a[1, min(1, n_phases - 1)] = 0.07
    faults.dropout[2, 0] = True
    faults.active = True
    return faults


@pytest.mark.parametrize(("mode", "fault"), list(_TODAYS_DIGESTS))
def test_the_filter_off_reproduces_todays_samples(mode, fault):
    """Filter off and the transducer's range on every joint: the same ADC codes as before
    (gain, offset, nonlinearity, noise, EMI spikes, clipping, sensor faults, two periods)."""
    sensors = bank(mode, ideal=False, adc=ADCParams(emi_rate_per_s=20.0), anti_alias=OFF)
    sensors.reset(np.random.default_rng(3))
    rng = np.random.default_rng(11)
    periods = [
        sensors.measure(_legacy_input(), rng, _legacy_faults(sensors.n_phases) if fault else None)
        for _ in range(2)
    ]
    codes = np.rint(np.concatenate(periods).astype(np.float64) / (2 * 19.2 / 4096))
    digest = hashlib.sha256(codes.astype(np.int32).tobytes()).hexdigest()[:16]
    assert digest == _TODAYS_DIGESTS[(mode, fault)]


# ----------------------------------------------------------------------------- the ranges
def _peak_currents(env) -> np.ndarray:
    return np.array([d.motor.peak_current_a for d in env.unwrapped.robot_params.drives])


def test_each_joints_default_full_scale_is_matched_to_its_motor():
    env = gym.make("ScaraCurrent-v0")
    try:
        base = env.unwrapped
        ratio = base.sensors.full_scale_a / _peak_currents(env)
        assert np.all((ratio >= 1.0) & (ratio <= 1.5)), ratio
        np.testing.assert_allclose(ratio, MATCHED_RANGE_FACTOR)
        np.testing.assert_allclose(_peak_currents(env), [8.2, 4.1, 4.1, 4.1], atol=0.01)
        np.testing.assert_allclose(base.sensors.lsb_a, 2 * base.sensors.full_scale_a / 4096)
        high = env.observation_space["currents"].high  # "rms": one channel per joint
        np.testing.assert_allclose(high, np.tile(base.sensors.full_scale_a, (240, 1)), rtol=1e-6)
    finally:
        env.close()


def test_randomised_robots_keep_the_peak_currents_the_ranges_are_matched_to():
    env = ScaraCurrentEnv(randomize=True)
    try:
        for seed in range(3):
            env.reset(seed=seed)
            peaks = [d.motor.peak_current_a for d in env.drives]
            np.testing.assert_allclose(peaks, _peak_currents(env))
    finally:
        env.close()


def test_the_transducer_range_gives_the_hall_class_range_everywhere():
    env = ScaraCurrentEnv(sensor_mode="abc", sensor_range="transducer")
    try:
        np.testing.assert_array_equal(env.sensors.full_scale_a, 19.2)
        np.testing.assert_allclose(env.sensors.lsb_a, 2 * 19.2 / 4096)
        np.testing.assert_array_equal(env.sensors.range_scale, 1.0)
        assert np.all(env.observation_space["currents"].high == np.float32(19.2))
    finally:
        env.close()
    given = ScaraCurrentEnv(sensor_mode="dq", sensor_range=np.array([12.0, 6.0, 6.0, 3.0]))
    try:
        np.testing.assert_array_equal(given.sensors.full_scale_a, [12.0, 6.0, 6.0, 3.0])
        np.testing.assert_array_equal(
            given.observation_space["currents"].high[0], [24, 24, 12, 12, 12, 12, 6, 6]
        )
    finally:
        given.close()


def test_each_joint_has_its_own_step_clipping_spikes_and_errors():
    """Per joint: samples are whole ADC steps of that joint, clip at its full scale, EMI
    spikes reach 25–100 % of its full scale, and offset and noise bounds scale with it."""
    scales = np.array([10.0, 5.0, 2.5, 1.25])
    adc = ADCParams(emi_rate_per_s=60.0)
    sensors = bank("abc", ideal=False, adc=adc, full_scale_a=scales)
    sensors.reset(np.random.default_rng(1))
    offset_bound = (0.012 * scales / 19.2)[:, None]  # HallSensorParams.offset_a, scaled
    assert np.all(np.abs(sensors.offset_a) <= offset_bound)
    assert np.all(np.abs(sensors.offset_a).max(axis=1) > 0.3 * offset_bound[:, 0])
    big = sensors.measure(constant_speed([7.0] * 4, [50.0] * 4), np.random.default_rng(2))
    codes = big.reshape(-1, 4, 3) / (2 * scales[None, :, None] / 4096)
    np.testing.assert_allclose(codes, np.rint(codes), atol=1e-3)
    np.testing.assert_allclose(np.abs(big.reshape(-1, 4, 3)).max(axis=(0, 2)), scales)
    quiet = sensors.measure(constant_speed([0.0] * 4, [0.0] * 4, n=2400), np.random.default_rng(3))
    heights = np.abs(quiet.reshape(-1, 4, 3)).transpose(1, 0, 2).reshape(4, -1) / scales[:, None]
    for joint in heights:  # spikes drawn uniformly in [0.25, 1] x this joint's full scale
        spikes = joint[joint > 0.2]
        assert spikes.size > 100 and spikes.min() >= 0.24 and spikes.max() <= 1.0
        assert np.median(spikes) == pytest.approx(0.625, abs=0.05)
    fine = bank("abc", ideal=False, adc=ADCParams(bits=20, emi_rate_per_s=0.0), full_scale_a=scales)
    fine.reset(np.random.default_rng(1), error_scale=0.0)
    noise = fine.measure(constant_speed([0.0] * 4, [0.0] * 4, n=4800), np.random.default_rng(4))
    std = noise.reshape(-1, 4, 3).std(axis=(0, 2))
    np.testing.assert_allclose(std, 0.005 * scales / 19.2, rtol=0.05)


# ----------------------------------------------------------------------------- presets
@pytest.mark.parametrize("name", list(ADC_RATE_PRESETS))
def test_adc_rate_presets_resolve(name):
    rate = ADC_RATE_PRESETS[name]
    assert resolve_adc_rate(name) == rate
    env = gym.make(
        "ScaraCurrent-v0",
        adc_rate=name,
        physics_rate=PRESET_PHYSICS_HZ[name],
        decision_period=0.05,
        sensor_mode="abc",
    )
    try:
        base = env.unwrapped
        assert isinstance(base.adc_rate, float) and base.adc_rate == rate
        assert base.samples_per_step == round(0.05 * rate)
        assert base.sensors.adc_rate_hz == pytest.approx(rate)
        obs, _ = env.reset(seed=0)
        assert obs["currents"].shape == (round(0.05 * rate), 12)
    finally:
        env.close()
    assert ADC_RATE_PRESETS["plc"] == 240.0  # the study's PLC and the default


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"adc_rate": "fast"}, r"adc_rate must be a rate in \(0, 100000\] Hz or one of the pre"),
        ({"adc_rate": "drive"}, r"physics_rate must be an integer multiple \(>= 2\) of adc_rate"),
        ({"sensor_range": "small"}, r"sensor_range must be one of \('matched', 'transducer'\)"),
        ({"sensor_range": (5.0, 5.0, 5.0)}, r"sensor_range must be a tuple of 4 numbers"),
        ({"sensor_range": [5.0, 5.0, 0.0, 5.0]}, r"sensor_range\[2\] must be > 0"),
        ({"sensor_range": (5.0, -1.0, 5.0, 5.0)}, r"sensor_range\[1\] must be > 0"),
        ({"sensor_range": (5.0, 5.0, 5.0, float("inf"))}, r"sensor_range\[3\] must be > 0"),
        ({"sensor_range": 5.0}, r"sensor_range must be a tuple of 4 numbers"),
        ({"anti_alias": "off"}, r"anti_alias must be a AntiAliasParams or None"),
    ],
)
def test_bad_sampling_arguments_name_the_parameter_and_range(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ScaraCurrentEnv(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"cutoff_fraction": 0.0}, r"AntiAliasParams.cutoff_fraction must lie in \(0, 10\]"),
        ({"cutoff_fraction": -0.4}, r"AntiAliasParams.cutoff_fraction must lie in \(0, 10\]"),
        ({"cutoff_fraction": float("nan")}, r"AntiAliasParams.cutoff_fraction must lie in"),
        ({"cutoff_fraction": 11.0}, r"AntiAliasParams.cutoff_fraction must lie in \(0, 10\]"),
        ({"order": 0}, r"AntiAliasParams.order must be an integer and lie in \[1, 8\]"),
        ({"order": 2.0}, r"AntiAliasParams.order must be an integer"),
        ({"enabled": 1}, r"AntiAliasParams.enabled must be true or false"),
    ],
)
def test_bad_filter_parameters_name_the_field_and_range(kwargs, match):
    with pytest.raises(ValueError, match=match):
        AntiAliasParams(**kwargs)


def test_a_bank_refuses_non_positive_full_scales():
    with pytest.raises(ValueError, match="full_scale_a must be finite and > 0 A"):
        bank(full_scale_a=np.array([1.0, 0.0, 1.0, 1.0]))


# ----------------------------------------------------------------------------- the space
@pytest.mark.parametrize("mode", ["rms", "abc", "dq"])
@pytest.mark.parametrize("ideal", [False, True])
def test_the_observation_space_contains_the_observations(mode, ideal):
    env = ScaraCurrentEnv(sensor_mode=mode, ideal_sensor=ideal)
    try:
        obs, _ = env.reset(seed=0)
        assert env.observation_space.contains(obs)
        for _ in range(2):
            obs, *_ = env.step(0)
            assert env.observation_space.contains(obs)
        assert np.abs(obs["currents"]).max() > 0.1  # the robot is moving
    finally:
        env.close()
