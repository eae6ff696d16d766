"""Amplitude-invariant Clarke and Park transforms (the study's Eq. 1 and its inverse).

Phase quantities carry the phases on the last axis (``..., 3`` for a, b, c); stationary and
rotating two-axis quantities carry (alpha, beta) and (d, q) on the last axis. ``theta_e`` is the
electrical angle in rad and broadcasts against the leading axes. Amplitude-invariant scaling
means a balanced phase set of amplitude A maps to a vector of length A.
"""

from __future__ import annotations

import numpy as np

from scara_gym._compiled import compiled

_SQRT3 = np.sqrt(3.0)


def clarke(abc: np.ndarray) -> np.ndarray:
    """Phase currents (..., 3) to stationary (alpha, beta) (..., 2)."""
    abc = np.asarray(abc, dtype=float)
    a, b, c = abc[..., 0], abc[..., 1], abc[..., 2]
    alpha = (2.0 / 3.0) * (a - 0.5 * b - 0.5 * c)
    beta = (b - c) / _SQRT3
    return np.stack((alpha, beta), axis=-1)


def inverse_clarke(alpha_beta: np.ndarray) -> np.ndarray:
    """Stationary (alpha, beta) (..., 2) to balanced phase currents (..., 3)."""
    alpha_beta = np.asarray(alpha_beta, dtype=float)
    alpha, beta = alpha_beta[..., 0], alpha_beta[..., 1]
    half_sqrt3_beta = 0.5 * _SQRT3 * beta
    return np.stack(
        (alpha, -0.5 * alpha + half_sqrt3_beta, -0.5 * alpha - half_sqrt3_beta), axis=-1
    )


def park(alpha_beta: np.ndarray, theta_e: np.ndarray | float) -> np.ndarray:
    """Stationary (alpha, beta) (..., 2) to rotor-fixed (d, q) (..., 2) at electrical angle theta_e."""
    alpha_beta = np.asarray(alpha_beta, dtype=float)
    cos, sin = np.cos(theta_e), np.sin(theta_e)
    alpha, beta = alpha_beta[..., 0], alpha_beta[..., 1]
    return np.stack((alpha * cos + beta * sin, -alpha * sin + beta * cos), axis=-1)


def inverse_park(dq: np.ndarray, theta_e: np.ndarray | float) -> np.ndarray:
    """Rotor-fixed (d, q) (..., 2) to stationary (alpha, beta) (..., 2) at electrical angle theta_e."""
    dq = np.asarray(dq, dtype=float)
    cos, sin = np.cos(theta_e), np.sin(theta_e)
    d, q = dq[..., 0], dq[..., 1]
    return np.stack((d * cos - q * sin, d * sin + q * cos), axis=-1)


def abc_to_dq(abc: np.ndarray, theta_e: np.ndarray | float) -> np.ndarray:
    """Phase currents (..., 3) to (d, q) (..., 2): Park of Clarke, the study's Eq. 1."""
    return park(clarke(abc), theta_e)


def dq_to_abc(dq: np.ndarray, theta_e: np.ndarray | float) -> np.ndarray:
    """(d, q) (..., 2) to balanced phase currents (..., 3): the inverse of the study's Eq. 1."""
    return inverse_clarke(inverse_park(dq, theta_e))


#: sin and cos on [-pi/4, pi/4]: fdlibm's kernel polynomials (to half an ulp there)
_SIN = (
    -1.66666666666666324348e-01,
    8.33333333332248946124e-03,
    -1.98412698298579493134e-04,
    2.75573137070700676789e-06,
    -2.50507602534068634195e-08,
    1.58969099521155010221e-10,
)
_COS = (
    4.16666666666666019037e-02,
    -1.38888888888741095749e-03,
    2.48015872894767294178e-05,
    -2.75573143513906633035e-07,
    2.08757232129817482790e-09,
    -1.13596475577881948265e-11,
)
#: pi/2 in two parts (the first exact to 33 bits) and 2/pi, for the angle's reduction
_PI_2_HIGH, _PI_2_LOW, _TWO_OVER_PI = 1.57079632673412561417, 6.07710050650619224932e-11, 2 / np.pi


@compiled
def sin_cos(angle):
    """sin and cos of ``angle`` [rad] to an ulp up to |angle| ~ 1e6, without branches, so that
    a compiled loop over many angles runs in vector instructions (the C library's functions
    do not); for the hot path's periodic torques. Callable from compiled code and Python."""
    n = np.rint(angle * _TWO_OVER_PI)
    r = (angle - n * _PI_2_HIGH) - n * _PI_2_LOW
    z = r * r
    s1, s2, s3, s4, s5, s6 = _SIN
    c1, c2, c3, c4, c5, c6 = _COS
    sin = r + r * z * (s1 + z * (s2 + z * (s3 + z * (s4 + z * (s5 + z * s6)))))
    cos = 1.0 - 0.5 * z + z * z * (c1 + z * (c2 + z * (c3 + z * (c4 + z * (c5 + z * c6)))))
    # the quadrant n mod 4 in floating point (vector instructions convert no int64)
    quadrant = n - 4.0 * np.floor(0.25 * n)
    swap = (quadrant == 1.0) | (quadrant == 3.0)
    sin_sign = 1.0 if quadrant < 2.0 else -1.0
    cos_sign = 1.0 if (quadrant == 0.0) | (quadrant == 3.0) else -1.0
    return sin_sign * (cos if swap else sin), cos_sign * (sin if swap else cos)
