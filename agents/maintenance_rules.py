"""Maintenance rules judged on recorded run-to-failure cycles, without playing an episode per rule.

Nothing before a rule's first "maintain" depends on the rule, so on cycles recorded once at
nominal speed (:class:`Records`) the first maintain of every rule is exact at once
(:func:`first_maintain`): rules are compared on the very same cycles, far more cheaply and
with less noise than by playing episodes. An episode's return is then estimated by renewal
(:func:`renewal_return`): cycles drawn from the rule's (life, failed) pairs until the horizon.
That is an approximation (cycles after a maintenance start afresh, a policy's later cycles
are drawn from its first ones): compare rules with it, and quote played episodes for returns.
``studies/maintenance_rules.py`` ranks the features' rules with it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.wear_readout import readout_ready

#: Monte Carlo episodes of the renewal estimate.
RENEWAL_EPISODES = 4000


@dataclass
class Records:
    """Per period of the recorded cycles: features (key -> (periods, n)), the wear read-out's
    columns (periods, joints, n), true wear (periods, joints), demagnetising joints (periods,
    joints) and the cycle each period belongs to (0, 1, ... in period order); per cycle its
    length [periods] and whether it ended in a failure (else it reached the horizon); the
    throughput reward earned per period."""

    features: dict[str, np.ndarray]
    columns: np.ndarray
    wear: np.ndarray
    demag: np.ndarray
    cycle: np.ndarray
    length: np.ndarray
    failed: np.ndarray
    throughput_per_period: float

    def __post_init__(self) -> None:
        periods = len(self.wear)
        if np.shape(self.demag) != np.shape(self.wear) or len(self.cycle) != periods:
            raise ValueError(
                f"records: demag {np.shape(self.demag)} must match wear {np.shape(self.wear)} "
                f"and cycle ({len(self.cycle)},) its {periods} periods"
            )
        if len(self.failed) != len(self.length) or int(np.sum(self.length)) != periods:
            raise ValueError(
                f"records: {len(self.length)} cycle lengths summing to {int(np.sum(self.length))} "
                f"and {len(self.failed)} failure flags must describe the {periods} periods"
            )

    @property
    def starts(self) -> np.ndarray:
        """The row of each cycle's first period."""
        return np.searchsorted(self.cycle, np.arange(len(self.length)))


def first_maintain(records: Records, fire: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per cycle, (life [periods], failed) of a rule that maintains at its first ``fire``
    (periods,): a cycle it never fires in runs its recorded length and fails where it did."""
    fire = np.asarray(fire, dtype=bool)
    if fire.shape != records.cycle.shape:
        raise ValueError(
            f"fire must be one flag per period {records.cycle.shape}, got {fire.shape}"
        )
    first = np.full(len(records.length), -1)
    hits = np.flatnonzero(fire)
    # hits are in period order: the first of each cycle is its first fire
    uniq, at = np.unique(records.cycle[hits], return_index=True)
    first[uniq] = hits[at] - records.starts[uniq]
    maintained = first >= 0
    life = np.where(maintained, first, records.length)
    return life, ~maintained & records.failed


def renewal_return(
    life: np.ndarray,
    failed: np.ndarray,
    records: Records,
    horizon: int,
    downtime_periods: int,
    maintenance_cost: float,
    failure_cost: float,
    rng: np.random.Generator,
    episodes: int = RENEWAL_EPISODES,
) -> float:
    """Mean return over ``episodes`` of ``horizon`` periods of a rule whose cycles are drawn
    from its (life, failed) pairs: each period earns the records' throughput, a maintenance
    costs ``maintenance_cost`` and ``downtime_periods``, a failure ``failure_cost`` and the
    rest of the episode."""
    if len(life) == 0 or len(life) != len(failed):
        raise ValueError(
            f"life and failed must be one entry per cycle, at least one, got {len(life)} and "
            f"{len(failed)}"
        )
    for name, value, low in (
        ("horizon", horizon, 1),
        ("downtime_periods", downtime_periods, 0),
        ("episodes", episodes, 1),
    ):
        if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < low:
            raise ValueError(f"{name} must be an integer >= {low} (periods), got {value!r}")
    total = 0.0
    for _ in range(episodes):
        t, gain = 0, 0.0
        while t < horizon:
            i = rng.integers(len(life))
            run = min(int(life[i]), horizon - t)
            gain += records.throughput_per_period * run
            t += run
            if t >= horizon:
                break
            if failed[i]:
                gain -= failure_cost
                break
            gain -= maintenance_cost
            t += downtime_periods
        total += gain
    return total / episodes


def demag_aware_index(records: Records, sound: np.ndarray, demag: np.ndarray) -> np.ndarray:
    """The slow wear index with each joint's sensitivity (``sound`` or ``demag``, per joint)
    taken by its true demagnetisation (a joint whose sensitivity is 0 is left out, as in
    :func:`agents.engineered_features.wear_index`)."""
    scale = np.where(records.demag > 0, demag, sound)
    used = scale > 0
    per_joint = np.divide(
        records.features["peak_ratio"], scale, where=used, out=np.zeros(scale.shape)
    )
    return per_joint.max(axis=1)


def linear_readout(columns: np.ndarray, wear: np.ndarray) -> np.ndarray:
    """Per joint, the least-squares coefficients (joints, n) of its true wear (periods, joints)
    on its read-out ``columns`` (periods, joints, n; the constant last) over the periods whose
    references are complete: the read-out before the boosted trees of
    :mod:`agents.wear_readout`."""
    columns, wear = np.asarray(columns), np.asarray(wear)
    if columns.ndim != 3 or wear.shape != columns.shape[:2]:
        raise ValueError(
            f"columns must be (periods, joints, n) and wear (periods, joints), got "
            f"{columns.shape} and {wear.shape}"
        )
    out = np.zeros(columns.shape[1:])
    for j in range(columns.shape[1]):
        ready = readout_ready(columns[:, j])
        if ready.any():
            out[j] = np.linalg.lstsq(columns[ready, j], wear[ready, j], rcond=None)[0]
    return out


__all__ = [
    "RENEWAL_EPISODES",
    "Records",
    "demag_aware_index",
    "first_maintain",
    "linear_readout",
    "renewal_return",
]
