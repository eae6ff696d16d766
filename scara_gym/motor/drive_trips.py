"""The drives' protective trips (stage 4 of the chain): a drive driven past its speed limit
trips at once, one held at its current limit trips after a time there.

A load back-driving a joint past ``DriveLimitParams.overspeed_trip`` times the speed limit,
or a drive asked for its peak current without a break for ``FaultConfig.overcurrent_s``,
ends the episode as a failure (``info["failure_reason"]`` ``overspeed:Jk`` or
``overcurrent:Jk``). The time at the limit carries over from one decision period to the next.
"""

from __future__ import annotations

import numpy as np

from scara_gym.mechanics.robot import JOINT_NAMES


class DriveTrips:
    """Overspeed and overcurrent trips of the joint drives.

    ``speed_limit`` (joints,) [rad/s; m/s]: each joint's speed at its motor's maximum;
    ``overspeed_trip``: the multiple of it that trips; ``peak_current`` (joints, 1) [A];
    ``overcurrent_s`` [s]: how long at the peak current trips; ``physics_dt`` [s].
    """

    def __init__(
        self,
        speed_limit: np.ndarray,
        overspeed_trip: float,
        peak_current: np.ndarray,
        overcurrent_s: float,
        physics_dt: float,
    ) -> None:
        self.trip_speed = overspeed_trip * np.asarray(speed_limit, dtype=float)
        self.peak_current = peak_current
        self.overcurrent_s = overcurrent_s
        self.physics_dt = physics_dt
        self.saturated_run_s = np.zeros(self.trip_speed.size)

    def reset(self) -> None:
        """No time at the limit carried in (a new episode)."""
        self.saturated_run_s[:] = 0.0

    def check(self, i_q_demand: np.ndarray, qd: np.ndarray) -> str | None:
        """The trip of one period, or None: ``i_q_demand`` (joints, physics steps) the q current
        the drives were asked for, ``qd`` (joints, physics steps) the joint speeds."""
        excess = np.abs(qd).max(axis=1) / self.trip_speed
        if excess.max() > 1.0:
            return f"overspeed:{JOINT_NAMES[int(np.argmax(excess))]}"  # the worst one
        saturated = np.abs(i_q_demand) >= self.peak_current
        if not saturated.any():
            self.saturated_run_s[:] = 0.0
            return None
        for j in range(self.trip_speed.size):
            longest, self.saturated_run_s[j] = saturation_runs(
                saturated[j], self.saturated_run_s[j], self.physics_dt
            )
            if longest >= self.overcurrent_s:
                return f"overcurrent:{JOINT_NAMES[j]}"
        return None


def saturation_runs(flag: np.ndarray, carried_s: float, dt: float) -> tuple[float, float]:
    """Longest saturated stretch [s] including the one carried in, and the stretch carried out."""
    if flag.all():
        total = carried_s + flag.size * dt
        return total, total
    padded = np.concatenate(([0], flag.astype(np.int8), [0]))
    edges = np.flatnonzero(np.diff(padded))
    runs = (edges[1::2] - edges[::2]) * dt
    leading = carried_s + (edges[1] * dt if flag[0] else 0.0)
    trailing = runs[-1] if flag[-1] else 0.0
    longest = max(leading, float(runs.max()) if runs.size else 0.0)
    return longest, trailing
