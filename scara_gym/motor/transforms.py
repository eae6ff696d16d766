"""Amplitude-invariant Clarke and Park transforms (the study's Eq. 1 and its inverse).

Phase quantities carry the phases on the last axis (``..., 3`` for a, b, c); stationary and
rotating two-axis quantities carry (alpha, beta) and (d, q) on the last axis. ``theta_e`` is the
electrical angle in rad and broadcasts against the leading axes. Amplitude-invariant scaling
means a balanced phase set of amplitude A maps to a vector of length A.
"""

from __future__ import annotations

import numpy as np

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


def fast_sin_cos(angle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """sin and cos of ``angle`` [rad] (any shape) to ~3e-7: the angle is reduced to one turn in
    double precision, the functions evaluated in single (vectorised, about 4x faster than in
    double). For the small periodic terms of the hot path; the transforms above stay exact."""
    turn = 2.0 * np.pi
    reduced = (angle - turn * np.rint(angle * (1.0 / turn))).astype(np.float32)
    return np.sin(reduced), np.cos(reduced)
