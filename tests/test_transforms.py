"""Clarke/Park transforms: round trips and amplitude invariance (property tests)."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from scara_gym.motor.transforms import (
    abc_to_dq,
    clarke,
    dq_to_abc,
    inverse_clarke,
    inverse_park,
    park,
    sin_cos,
)

angles = st.floats(-100.0, 100.0, allow_nan=False)
amplitudes = st.floats(0.0, 50.0, allow_nan=False)


def balanced(amplitude: float, phase: float) -> np.ndarray:
    return amplitude * np.cos(phase - np.array([0.0, 2.0 * np.pi / 3.0, -2.0 * np.pi / 3.0]))


@given(amplitudes, angles, angles)
def test_round_trip_of_balanced_phases(amplitude, phase, theta):
    x = balanced(amplitude, phase)
    np.testing.assert_allclose(
        dq_to_abc(abc_to_dq(x, theta), theta), x, atol=1e-9 * (1 + amplitude)
    )


@given(st.floats(-50, 50), st.floats(-50, 50), angles)
def test_dq_round_trip_and_balance(i_d, i_q, theta):
    abc = dq_to_abc(np.array([i_d, i_q]), theta)
    assert abs(abc.sum()) < 1e-9 * (1 + abs(i_d) + abs(i_q))
    np.testing.assert_allclose(
        abc_to_dq(abc, theta), [i_d, i_q], atol=1e-9 * (1 + abs(i_d) + abs(i_q))
    )


@given(amplitudes, angles, angles)
def test_amplitude_invariance(amplitude, phase, theta):
    dq = abc_to_dq(balanced(amplitude, phase), theta)
    assert np.hypot(*dq) == np.float64(np.hypot(*dq))
    np.testing.assert_allclose(np.hypot(*dq), amplitude, atol=1e-9 * (1 + amplitude))


@given(angles)
def test_park_is_a_rotation(theta):
    ab = np.array([0.3, -1.7])
    np.testing.assert_allclose(inverse_park(park(ab, theta), theta), ab, atol=1e-12)
    np.testing.assert_allclose(clarke(inverse_clarke(ab)), ab, atol=1e-12)


def test_vectorised_over_leading_axes():
    theta = np.linspace(0, 10, 24).reshape(4, 6)
    dq = np.stack((np.zeros((4, 6)), np.ones((4, 6))), axis=-1)
    abc = dq_to_abc(dq, theta)
    assert abc.shape == (4, 6, 3)
    np.testing.assert_allclose(abc_to_dq(abc, theta), dq, atol=1e-12)


def test_sin_cos_is_within_an_ulp_of_the_c_library_at_rotor_angles():
    """The hot path's branch-free sine and cosine hold to ~an ulp up to the rotor angles of a
    long episode (1e6 rad), in every quadrant and at the quadrants' edges."""
    rng = np.random.default_rng(0)
    angles = np.concatenate(
        (
            rng.uniform(-1e6, 1e6, 2_000),
            rng.uniform(-10.0, 10.0, 2_000),
            np.arange(-8, 9) * (np.pi / 4),
            [0.0, -0.0, 1e-300],
        )
    )
    got = np.array([sin_cos(float(a)) for a in angles])
    assert np.abs(got[:, 0] - np.sin(angles)).max() <= 2.3e-16
    assert np.abs(got[:, 1] - np.cos(angles)).max() <= 2.3e-16
