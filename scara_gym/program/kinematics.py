"""Inverse kinematics of the SCARA arm (two links in the horizontal plane, a quill, a roll)."""

from __future__ import annotations

import numpy as np

ARM1_M = 0.225
ARM2_M = 0.175


def inverse_kinematics(
    x_m: float, y_m: float, depth_m: float, roll_rad: float, elbow: int = 1
) -> np.ndarray:
    """Joint positions (J1, J2 [rad], J3 [m, down], J4 [rad]) that put the tool at (x, y, depth, roll).

    ``roll`` is the tool's angle in the world frame; ``elbow`` +1 or -1 picks the arm posture.
    """
    r2 = x_m * x_m + y_m * y_m
    cos_q2 = (r2 - ARM1_M**2 - ARM2_M**2) / (2.0 * ARM1_M * ARM2_M)
    if not -1.0 <= cos_q2 <= 1.0:
        reach = (ARM1_M - ARM2_M, ARM1_M + ARM2_M)
        raise ValueError(
            f"taught point ({x_m}, {y_m}) m is out of reach: the radius must lie in "
            f"[{reach[0]:.3f}, {reach[1]:.3f}] m"
        )
    q2 = elbow * np.arccos(cos_q2)
    q1 = np.arctan2(y_m, x_m) - np.arctan2(ARM2_M * np.sin(q2), ARM1_M + ARM2_M * np.cos(q2))
    q4 = roll_rad - q1 - q2
    return np.array([q1, q2, depth_m, q4])
