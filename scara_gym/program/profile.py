"""Normalised point-to-point velocity profiles: trapezoidal and S-curve (cycloidal ramps).

A profile maps normalised time u in [0, 1] to normalised position in [0, 1] and its first two
derivatives with respect to u. ``accel_fraction`` is the share of the move spent accelerating
(the same share decelerating), at most 0.5.
"""

from __future__ import annotations

import numpy as np

PROFILES = ("trapezoid", "scurve")
TWO_PI = 2.0 * np.pi


def peak_accel_factor(profile: str) -> float:
    """Peak acceleration over the mean acceleration of a ramp (1 trapezoid, 2 cycloidal)."""
    return 1.0 if profile == "trapezoid" else 2.0


def _ramp(u: np.ndarray, alpha: np.ndarray, v_peak: np.ndarray, profile: str):
    """Position, velocity and acceleration during the accelerating ramp (0 <= u <= alpha)."""
    if profile == "trapezoid":
        return v_peak * u * u / (2.0 * alpha), v_peak * u / alpha, v_peak / alpha + 0.0 * u
    phase = TWO_PI * u / alpha
    pos = v_peak * (u * u / (2.0 * alpha) + alpha * (np.cos(phase) - 1.0) / TWO_PI**2)
    vel = v_peak * (u / alpha - np.sin(phase) / TWO_PI)
    acc = v_peak / alpha * (1.0 - np.cos(phase))
    return pos, vel, acc


def evaluate(u: np.ndarray, alpha: np.ndarray, profile: str) -> tuple[np.ndarray, ...]:
    """Normalised position, d/du and d²/du² of the profile at u (arrays broadcast)."""
    u = np.clip(u, 0.0, 1.0)
    v_peak = 1.0 / (1.0 - alpha)
    pos_a, vel_a, acc_a = _ramp(np.minimum(u, alpha), alpha, v_peak, profile)
    w = np.minimum(1.0 - u, alpha)
    pos_d, vel_d, acc_d = _ramp(w, alpha, v_peak, profile)
    accelerating = u < alpha
    decelerating = u > 1.0 - alpha
    pos = np.where(
        accelerating, pos_a, np.where(decelerating, 1.0 - pos_d, v_peak * (u - alpha / 2))
    )
    vel = np.where(accelerating, vel_a, np.where(decelerating, vel_d, v_peak))
    acc = np.where(accelerating, acc_a, np.where(decelerating, -acc_d, 0.0))
    return pos, vel, acc


def plan_move(
    delta: np.ndarray, max_speed: np.ndarray, max_accel: np.ndarray, profile: str
) -> tuple[float, float]:
    """Duration [s] and accel fraction of the fastest synchronised move of all joints by ``delta``.

    Every joint follows the same normalised profile, so all start and stop together and none
    exceeds its speed or acceleration limit.
    """
    c = peak_accel_factor(profile)
    dist = np.abs(delta)
    moving = dist > 0.0
    if not moving.any():
        return 0.0, 0.5
    d, v, a = dist[moving], max_speed[moving], max_accel[moving]
    full_speed = d >= c * v * v / a
    t_acc = np.where(full_speed, c * v / a, np.sqrt(c * d / a))
    duration = np.where(full_speed, d / v + t_acc, 2.0 * t_acc)
    limiting = int(np.argmax(duration))
    total = float(duration[limiting])
    alpha = float(min(t_acc[limiting] / total, 0.5))
    speed_use = d / ((1.0 - alpha) * total) / v
    accel_use = c * d / ((1.0 - alpha) * alpha * total * total) / a
    total *= max(1.0, float(speed_use.max()), float(np.sqrt(accel_use.max())))
    return total, alpha
