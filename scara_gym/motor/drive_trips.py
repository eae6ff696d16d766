"""The drives' protective trips (stage 4 of the chain): a drive driven past its speed limit
trips at once, one held at its current limit trips after a time there.

A load back-driving a joint past ``DriveLimitParams.overspeed_trip`` times the speed limit,
or a drive asked for its peak current without a break for ``FaultConfig.overcurrent_s``,
ends the episode as a failure (``info["failure_reason"]`` ``overspeed:Jk`` or
``overcurrent:Jk``). The time at the limit carries over from one decision period to the next.
"""

from __future__ import annotations

import numpy as np

from scara_gym._compiled import compiled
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
        self._peak = np.ascontiguousarray(np.asarray(peak_current, dtype=float).reshape(-1))

    def reset(self) -> None:
        """No time at the limit carried in (a new episode)."""
        self.saturated_run_s[:] = 0.0

    def check(self, i_q_demand: np.ndarray, qd: np.ndarray) -> str | None:
        """The trip of one period, or None: ``i_q_demand`` (joints, physics steps) the q current
        the drives were asked for, ``qd`` (joints, physics steps) the joint speeds."""
        excess, worst, at_peak = _limits(qd, i_q_demand, self.trip_speed, self._peak)
        if excess > 1.0:
            return f"overspeed:{JOINT_NAMES[worst]}"  # the worst one
        if not at_peak:
            self.saturated_run_s[:] = 0.0
            return None
        saturated = np.abs(i_q_demand) >= self.peak_current
        for j in range(self.trip_speed.size):
            longest, self.saturated_run_s[j] = saturation_runs(
                saturated[j], self.saturated_run_s[j], self.physics_dt
            )
            if longest >= self.overcurrent_s:
                return f"overcurrent:{JOINT_NAMES[j]}"
        return None


@compiled
def _limits(qd, i_q_demand, trip_speed, peak):
    """The largest joint speed over its trip speed, the joint it is on (the first of equals),
    and whether any demand reached its joint's peak current."""
    worst, joint, at_peak = -1.0, 0, False
    for j in range(qd.shape[0]):
        fastest = 0.0
        for k in range(qd.shape[1]):
            fastest = max(fastest, abs(qd[j, k]))
            at_peak |= abs(i_q_demand[j, k]) >= peak[j]
        excess = fastest / trip_speed[j]
        if excess > worst:
            worst, joint = excess, j
    return worst, joint, at_peak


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
