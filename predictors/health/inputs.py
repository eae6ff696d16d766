"""What the health estimator's network reads per sample: the filtered currents (with the
commanded joint velocity where the environment gives it), and with
``reference_steps`` set also each channel over the robot's own level after its last
maintenance (:func:`predictors.reference.self_calibrate`, per speed setting).

Payload and friction move a robot's current level as much as wear does; the level over the
robot's own level since maintenance does not depend on them. The two together leave the
network both the absolute load and the change since maintenance, without any model of how
a fault shows in the currents.
"""

from __future__ import annotations

import numpy as np

from predictors.reference import ReferenceLevels, self_calibrate

#: The suffix of a self-calibrated channel's name.
REFERENCE_SUFFIX = "_ref"
#: The names of the commanded joint velocities' channels (``command_observation=True``).
COMMAND_CHANNELS: tuple[str, ...] = ("J1_cmd", "J2_cmd", "J3_cmd", "J4_cmd")


def command_inputs(command_velocity: np.ndarray, n: int) -> np.ndarray:
    """The program's commanded joint velocity (samples, 4) [rad/s; m/s] averaged over each
    filter block of ``n`` samples, aligned with the filtered currents (samples // n, 4)."""
    v = np.asarray(command_velocity, np.float32)
    if v.ndim != 2 or v.shape[0] % n:
        raise ValueError(
            f"command_velocity must have shape (samples, joints) with samples a multiple of "
            f"the filter's n = {n}, got {v.shape}"
        )
    return v.reshape(v.shape[0] // n, n, v.shape[1]).mean(axis=1)


def input_names(channels: tuple[str, ...], reference_steps: int | None) -> tuple[str, ...]:
    """The network's input names: the channels, then their self-calibrated copies."""
    if reference_steps is None:
        return tuple(channels)
    return tuple(channels) + tuple(f"{c}{REFERENCE_SUFFIX}" for c in channels)


def period_inputs(
    x: np.ndarray, speed: float, stop: bool, levels: ReferenceLevels | None
) -> np.ndarray:
    """One period's network inputs (samples, inputs) from its filtered samples ``x``,
    updating ``levels`` (None: no self-calibration)."""
    x = np.asarray(x, np.float32)
    if levels is None:
        return x
    ratio = self_calibrate(x, speed, 1.0 if stop else 0.0, levels)
    return np.concatenate([x, ratio], axis=1)


def recorded_inputs(
    x: np.ndarray,
    speed: np.ndarray,
    stop: np.ndarray,
    episode: np.ndarray,
    reference_steps: int | None,
) -> np.ndarray:
    """Every period's network inputs (periods, samples, inputs) of a recording, as streaming
    gives them: the references start afresh with each episode and after each stop."""
    x = np.asarray(x, np.float32)
    if reference_steps is None:
        return x
    out = np.empty((*x.shape[:2], 2 * x.shape[2]), np.float32)
    levels, previous = None, None
    for i in range(x.shape[0]):
        if episode[i] != previous:
            levels, previous = ReferenceLevels(reference_steps), episode[i]
        out[i] = period_inputs(x[i], float(speed[i]), bool(stop[i]), levels)
    return out


__all__ = [
    "COMMAND_CHANNELS",
    "command_inputs",
    "REFERENCE_SUFFIX",
    "input_names",
    "period_inputs",
    "recorded_inputs",
]
