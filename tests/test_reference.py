"""Self-calibration: reference levels after maintenance, and the estimator's self-calibrated
input, the same in the recorded data set as in the observation wrapper."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest
from test_wrappers import make_estimator

import scara_gym  # noqa: F401
from agents.maintenance_data import BehaviourConfig, record_maintenance_dataset
from predictors.estimator import Estimator, load_estimator, save_estimator
from predictors.reference import LEVEL_FLOOR_A, ReferenceLevels, channel_levels, self_calibrate
from predictors.wrappers import EstimatorObservation


def test_reference_is_the_rms_of_the_first_periods_per_speed():
    levels = ReferenceLevels(3)
    assert levels.update(np.array([1.0, 2.0]), 1.0, 0.0) is None
    np.testing.assert_allclose(levels.provisional(1.0), [1.0 + LEVEL_FLOOR_A, 2.0 + LEVEL_FLOOR_A])
    levels.update(np.array([3.0, 2.0]), 1.0, 0.0)
    assert levels.provisional(0.5) is None  # another speed has its own reference
    ref = levels.update(np.array([2.0, 9.0]), 1.0, 0.0)
    # channel 2's 9 A is over OUTLIER_RATIO x its lower quartile (2 A): an event, left out
    rms = np.sqrt([(1.0 + 9.0 + 4.0) / 3.0, (4.0 + 4.0) / 2.0])
    np.testing.assert_allclose(ref, rms + LEVEL_FLOOR_A)
    # complete: later periods do not move it
    np.testing.assert_allclose(levels.update(np.array([50.0, 50.0]), 1.0, 0.0), ref)
    assert levels.update(np.array([1.0, 1.0]), 0.0, 0.0) is None  # standstill
    np.testing.assert_allclose(levels.provisional(1.0), ref)
    assert levels.update(np.array([1.0, 1.0]), 1.0, 4.0) is None  # a maintenance stop resets
    assert levels.provisional(1.0) is None
    with pytest.raises(ValueError, match="reference_steps"):
        ReferenceLevels(0)


def test_the_reference_leaves_out_loud_periods_even_where_most_are_loud():
    """EMI that passes the filter makes three periods of five loud on a quiet channel: the
    reference is still the quiet periods' level (a median would be a loud one)."""
    levels = ReferenceLevels(5)
    for level in (0.2, 0.04, 0.13, 0.15, 0.04):
        ref = levels.update(np.array([level, 1.0]), 1.0, 0.0)
    np.testing.assert_allclose(ref, [0.04 + LEVEL_FLOOR_A, 1.0 + LEVEL_FLOOR_A])


def test_the_reference_of_a_periodic_signal_is_its_rms_wherever_the_periods_fall():
    """Periods that are not whole cycles: the reference over them is the signal's RMS (a
    median of the periods' levels is biased). The periods' levels differ by 1.8x, within the
    outlier rule's ratio, as a real joint's do."""
    t = np.arange(5 * 240) / 240.0
    cycle_s = 1.7  # one period (240 samples) is 0.59 of a cycle
    signal = np.where((t % cycle_s) < 0.3, 1.5, 0.5)  # a brief torque peak per cycle
    period_levels = [channel_levels(p[:, None]) for p in signal.reshape(5, 240)]
    levels = ReferenceLevels(5)
    for level in period_levels:
        ref = levels.update(level, 1.0, 0.0)
    whole = channel_levels(signal[:, None])[0]
    assert abs(ref[0] - LEVEL_FLOOR_A - whole) / whole < 0.01
    median = np.median(period_levels)
    assert abs(median - whole) / whole > 0.05


def test_self_calibrated_samples_are_relative_to_the_reference():
    levels = ReferenceLevels(2)
    x = np.array([[2.0, 0.5], [-2.0, 0.5]], dtype=np.float32)
    np.testing.assert_allclose(channel_levels(x), [2.0, 0.5])
    first = self_calibrate(x, 1.0, 0.0, levels)
    np.testing.assert_allclose(np.abs(first), 1.0, rtol=3e-3)  # its own level: about 1
    self_calibrate(x, 1.0, 0.0, levels)
    louder = self_calibrate(3.0 * x, 1.0, 0.0, levels)
    np.testing.assert_allclose(channel_levels(louder), [3.0, 3.0], rtol=1e-2)
    np.testing.assert_array_equal(self_calibrate(x, 1.0, 5.0, levels), x)  # a stop: as is


def _calibrated(est: Estimator, reference_steps: int) -> Estimator:
    spec = dataclasses.replace(est.spec, reference_steps=reference_steps)
    return Estimator(est.model, spec)


def test_wrapper_inputs_equal_the_recorded_data_set(tmp_path):
    """The estimator gets in the environment what it was trained on."""
    behaviour = BehaviourConfig(slow_share=(0.0, 0.0), maintain_wear=(2.0, 2.0))
    ds = record_maintenance_dataset(
        2,
        first_seed=1_000_000,
        max_steps=10,
        segment_steps=10,
        reference_steps=3,
        behaviour=behaviour,
        progress=False,
    )
    assert ds.meta["self_calibration"] == {"reference_steps": 3}
    est = _calibrated(make_estimator(), 3)
    path = save_estimator(tmp_path / "cal.safetensors", est)
    assert load_estimator(path).spec.reference_steps == 3
    env = gym.make("ScaraCurrent-v0", randomize=True)
    try:
        wrapper = EstimatorObservation(env, path)
        obs, _ = env.reset(seed=1_000_000)
        wrapper.reset_state()
        wrapper._inputs(obs, "classifier", 12, {})
        rows = []
        for _ in range(10):
            obs, *_ = env.step(0)
            rows.append(wrapper._inputs(obs, "classifier", 12, {}))
        first_episode = ds.x[: 10 * 20]
        np.testing.assert_allclose(np.concatenate(rows), first_episode, rtol=1e-5, atol=1e-6)
        # and the levels are about 1 once the reference is complete (nothing wore much yet)
        assert np.all(np.abs(channel_levels(first_episode[-20:]) - 1.0) < 0.5)
        obs, _ = wrapper.reset(seed=1_000_000)
        assert np.isclose(obs["state_probs"].sum(), 1.0, atol=1e-5)
    finally:
        env.close()


def test_calibrated_estimator_needs_speed_and_maintenance():
    env = gym.make("ScaraCurrent-v0")
    try:
        reduced = gym.wrappers.FilterObservation(env, ["currents", "maintenance"])
        EstimatorObservation(reduced, make_estimator())  # absolute currents: fine
        with pytest.raises(ValueError, match="speed"):
            EstimatorObservation(reduced, _calibrated(make_estimator(), 5))
    finally:
        env.close()
