"""The anti-pulse interference average (the study's Eq. 8): properties and bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from predictors.filters import (
    anti_pulse_average,
    block_jitter,
    estimator_channel_names,
    estimator_inputs,
)

finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, allow_infinity=False)
ns = st.integers(min_value=3, max_value=14)


@st.composite
def signal_and_n(draw):
    n = draw(ns)
    t = draw(st.integers(min_value=n, max_value=6 * n))
    c = draw(st.integers(min_value=1, max_value=4))
    x = draw(hnp.arrays(np.float64, (t, c), elements=finite))
    return x, n


@settings(max_examples=150, deadline=None)
@given(signal_and_n())
def test_output_within_each_block_min_max(case):
    x, n = case
    out = anti_pulse_average(x, n)
    k = x.shape[0] // n
    assert out.shape == (k, x.shape[1])
    blocks = x[: k * n].reshape(k, n, -1)
    assert np.all(out >= blocks.min(axis=1))
    assert np.all(out <= blocks.max(axis=1))


@settings(max_examples=150, deadline=None)
@given(signal_and_n())
def test_matches_trimmed_mean_definition(case):
    x, n = case
    out = anti_pulse_average(x, n)
    k = x.shape[0] // n
    s = np.sort(x[: k * n].reshape(k, n, -1), axis=1)
    expected = s[:, 1:-1].sum(axis=1) / (n - 2)
    np.testing.assert_allclose(out, expected, rtol=1e-9, atol=1e-6)


@settings(max_examples=150, deadline=None)
@given(
    n=ns,
    c=st.floats(min_value=-100, max_value=100, allow_nan=False),
    spike=st.floats(min_value=1e3, max_value=1e9),
    sign=st.sampled_from([-1.0, 1.0]),
    data=st.data(),
)
def test_one_impulse_in_a_block_is_removed(n, c, spike, sign, data):
    blocks = data.draw(st.integers(min_value=1, max_value=5))
    x = np.full(blocks * n, c)
    for b in range(blocks):
        x[b * n + data.draw(st.integers(0, n - 1))] = c + sign * spike
    out = anti_pulse_average(x, n)
    assert out.shape == (blocks,)
    assert np.all(out == c)


@settings(max_examples=100, deadline=None)
@given(n=ns, c=finite, t=st.integers(min_value=14, max_value=100))
def test_constant_passes_unchanged(n, c, t):
    out = anti_pulse_average(np.full((t, 3), c), n)
    assert out.shape == (t // n, 3)
    assert np.all(out == c)


@pytest.mark.parametrize("n", [-1, 0, 1, 2, 15, 100, 12.0, 3.5, True, "12", None])
def test_n_out_of_range_raises(n):
    with pytest.raises(ValueError, match=r"n must be an integer in 3\.\.14"):
        anti_pulse_average(np.zeros(30), n)


def test_numpy_integer_n_accepted():
    assert anti_pulse_average(np.ones(24), np.int64(12)).shape == (2,)


def test_shapes_and_trailing_partial_block_dropped():
    x = np.arange(250, dtype=np.float32).reshape(125, 2)
    out = anti_pulse_average(x, 12)
    assert out.shape == (10, 2)
    assert out.dtype == np.float32
    assert anti_pulse_average(np.arange(13), 12).shape == (1,)
    assert anti_pulse_average(np.arange(13), 12).dtype == np.float64
    assert anti_pulse_average(np.zeros((36, 4, 3)), 12).shape == (3, 4, 3)


def test_study_rate_240_hz_to_20_hz():
    x = np.random.default_rng(0).normal(size=(240, 4))
    assert anti_pulse_average(x, 12).shape == (20, 4)


def test_channels_filtered_independently():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(60, 3))
    out = anti_pulse_average(x, 5)
    for c in range(3):
        np.testing.assert_array_equal(out[:, c], anti_pulse_average(x[:, c], 5))


def test_too_short_raises():
    with pytest.raises(ValueError, match="at least n = 12 samples"):
        anti_pulse_average(np.zeros((11, 2)), 12)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_raises(bad):
    x = np.zeros((24, 2))
    x[17, 1] = bad
    with pytest.raises(ValueError, match="finite.*index 17"):
        anti_pulse_average(x, 12)


def test_non_numeric_and_scalar_raise():
    with pytest.raises(ValueError, match="at least one axis"):
        anti_pulse_average(np.float64(1.0), 3)
    with pytest.raises(ValueError, match="real numbers"):
        anti_pulse_average(np.array(["a"] * 12), 3)


def test_block_jitter_is_the_mean_change_within_each_block():
    x = np.array([[0.0, 5.0], [1.0, 5.0], [3.0, 5.0], [10.0, 0.0], [10.0, 1.0], [10.0, 3.0]])
    np.testing.assert_allclose(block_jitter(x, 3), [[1.5, 0.0], [0.0, 1.5]])
    ripple = np.sin(np.arange(240) * 2.1)[:, None]  # what the average smooths away
    assert np.abs(anti_pulse_average(ripple, 12)).max() < 0.5 < block_jitter(ripple, 12).min()
    with pytest.raises(ValueError, match="shape"):
        block_jitter(np.zeros(24), 12)


def test_estimator_inputs_put_the_jitter_after_the_averages():
    x = np.random.default_rng(0).normal(size=(240, 3)).astype(np.float32)
    plain, both = estimator_inputs(x, 12), estimator_inputs(x, 12, jitter=(0, 2))
    np.testing.assert_array_equal(plain, anti_pulse_average(x, 12))
    assert both.shape == (20, 5) and both.dtype == np.float32
    np.testing.assert_array_equal(both[:, :3], plain)
    np.testing.assert_allclose(both[:, 3:], block_jitter(x[:, [0, 2]], 12), rtol=1e-6)
    assert estimator_channel_names(("a", "b", "c"), (0, 2)) == (
        "a",
        "b",
        "c",
        "a_jitter",
        "c_jitter",
    )
    assert estimator_channel_names(("a", "b")) == ("a", "b")
