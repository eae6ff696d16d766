"""Each joint's series: raw current samples, filtered and RMS blocks, and the true torque.

``joints/<J>/current/raw`` holds the sensor samples of the joint's channels at their own
sample times; ``current/filtered`` the samples through ``current_filter`` in blocks of
``block_samples`` (when a filter is given: the simulator does not depend on the predictors);
``current/rms`` the phase-current RMS of the same blocks; ``torque`` the true joint torque
[N·m] (force [N] for J3).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from scara_gym.faults.obstruction import JOINT_NAMES
from scara_gym.recording.entities import joint_entity, joint_unit
from scara_gym.recording.series import SeriesRows

SERIES_COLORS = {
    "a": (230, 85, 65),
    "b": (90, 185, 90),
    "c": (70, 130, 235),
    "d": (225, 150, 40),
    "q": (70, 175, 225),
    "rms": (210, 210, 210),
}
OTHER_CHANNEL_COLOR = (200, 200, 200)
RMS_COLOR = (240, 240, 240)
TORQUE_COLOR = (190, 120, 230)


def group_channels(channel_names: tuple[str, ...]) -> dict[str, tuple[slice, tuple[str, ...]]]:
    """Per joint: its channels' columns in ``obs["currents"]`` and their series names."""
    joints: dict[str, tuple[slice, tuple[str, ...]]] = {}
    for joint in JOINT_NAMES:
        cols = [i for i, n in enumerate(channel_names) if n.split("_", 1)[0] == joint]
        if not cols or cols != list(range(cols[0], cols[-1] + 1)):
            raise ValueError(
                f"channel_names must hold contiguous channels per joint (J1_*, ..., J4_*), got {channel_names}"
            )
        names = tuple(channel_names[i].split("_", 1)[1] for i in cols)
        joints[joint] = (slice(cols[0], cols[-1] + 1), names)
    return joints


class JointCurrents:
    """The current and torque series of every joint, styled once and filled period by period.

    ``block_samples``: samples per filtered and RMS value; ``current_filter(samples, n)``: the
    filter of ``current/filtered`` (none: no such series).
    """

    def __init__(
        self,
        channel_names: tuple[str, ...],
        block_samples: int,
        current_filter: Callable[[np.ndarray, int], np.ndarray] | None,
    ) -> None:
        self._joints = group_channels(channel_names)
        self._n = block_samples
        self._filter = current_filter

    def style(self, rows: SeriesRows) -> None:
        """Log every joint series' line style (static) and open its rows."""
        for joint, (_, names) in self._joints.items():
            colors = [SERIES_COLORS.get(n, OTHER_CHANNEL_COLOR) for n in names]
            rows.style(joint_entity(joint, "current/raw"), names, colors, width=1.0)
            if self._filter is not None:
                rows.style(
                    joint_entity(joint, "current/filtered"),
                    [f"{n} filtered" for n in names],
                    colors,
                    width=2.5,
                )
            rows.style(joint_entity(joint, "current/rms"), ["rms"], [RMS_COLOR], 2.0)
            rows.style(joint_entity(joint, "torque"), [joint_unit(joint)], [TORQUE_COLOR], 1.5)

    def add(
        self,
        rows: SeriesRows,
        times_ns: np.ndarray,
        step: int,
        currents: np.ndarray,
        torque: np.ndarray,
    ) -> None:
        """One period's samples (``currents``: samples x channels, ``torque``: samples x joints)."""
        currents = np.array(currents, dtype=np.float64)
        # A copy: rows are sent steps later, and the env may reuse its arrays.
        torque = np.array(torque, dtype=np.float64)
        n = self._n
        n_blocks = currents.shape[0] // n
        block_times = times_ns[n - 1 :: n][:n_blocks]
        filtered = self._filter(currents, n) if self._filter is not None and n_blocks else None
        for j, (joint, (cols, _)) in enumerate(self._joints.items()):
            x = currents[:, cols]
            rows[joint_entity(joint, "current/raw")].add(times_ns, step, x)
            if filtered is not None:
                rows[joint_entity(joint, "current/filtered")].add(
                    block_times, step, filtered[:, cols]
                )
            if n_blocks:
                rms = np.sqrt(np.mean(x[: n_blocks * n].reshape(n_blocks, -1) ** 2, axis=1))
                rows[joint_entity(joint, "current/rms")].add(block_times, step, rms)
            rows[joint_entity(joint, "torque")].add(times_ns, step, torque[:, j])
