"""What a maintenance agent sees: compact per-period features of the currents (and estimator).

An MLP policy cannot use 240 x C raw samples per step well, and it has no memory. The
:class:`PolicyFeatures` wrapper turns each step's observation into a few numbers, computed from
the observation alone (never from ``info``):

* ``level`` (4,): log of each joint's EMI-filtered current RMS [log A] over the last
  ``ema_steps`` periods at the same speed (an exponential average of the mean square: a
  period is not a whole number of cycles, so one period's RMS depends on where in the cycle
  it falls, while the RMS over several cycles does not);
* ``level_ratio`` (4,): log of that level over the joint's own reference, its RMS over the
  first ``reference_steps`` periods at this speed after the last maintenance (0 until then):
  a self-calibration across robots of the class, as the RMS-threshold baseline does; floored
  at :data:`RATIO_FLOOR`, as are all the ratios below (a dead sensor is no evidence);
* ``level_ratio_fast`` (4,): the same ratio over the last ``fast_ema_steps`` periods: a worn
  joint's wear speeds up as its friction grows (the last 15 % of a wrist's life can pass in
  a few periods), which a level averaged over ``ema_steps`` shows too late; the two ratios
  together also give the trend;
* ``peak_ratio`` and ``peak_ratio_fast`` (4,) each: log of the ``peak_quantile`` of each
  joint's filtered absolute current, pooled over the last ``ema_steps`` (``fast_ema_steps``)
  periods at the same speed, over the same quantile pooled over its reference periods: the
  current of the moves. Wear raises friction, which acts while a joint moves; the RMS over a
  period also weighs the dwells and the payload's holding or inertial share, which differ
  from robot to robot. At a wear of 0.9 the wrist's log-ratio of the RMS lies between 0.35
  and 1.7 over robots of the class, that of its 95th percentile between 1.3 and 1.7, and the
  spread over robots falls to a third on the vertical axis too
  (``studies/wear_signatures.py``);
* ``current_rise`` (4 x len(``rise_quantiles``),), only with ``rise_quantiles`` set (none by
  default: agents trained with it did worse, see ``docs/maintenance_agent_runs.md``): by joint,
  then quantile, how much each ``rise_quantiles`` quantile of the joint's filtered absolute
  current, pooled over the last ``ema_steps`` periods at the same speed, exceeds the same
  quantile pooled over its reference periods [A]. Friction and a bearing defect's ripple (an
  absolute share of the rated torque, periodic in the motor angle) add current at the dwells and
  slow stretches, while demagnetisation scales every current of the joint: the low quantiles
  move unlike the peak, which tells the two apart. At a wear of 0.9 the wrist's median rises by
  0.14 ± 0.02 A over robots of the class; a shoulder's median falls by 0.04 A when its motor is
  sound and rises by 0.18 A when it demagnetises (``studies/wear_signatures.py``);
* ``wear_index`` (2,), with ``peak_sensitivity`` set (the warm start fits it on its teacher's
  runs, :func:`agents.pretrain.fit_peak_sensitivity`): the largest over the joints of each
  peak ratio over that joint's log-ratio per unit of wear, slow and fast, so about the wear
  of the most worn joint. One threshold then serves all four joints, and a policy learns it
  from every joint's maintenances, though the shoulder rarely wears out first;
* ``fitted_wear`` (1,), with a ``readout`` (the warm start fits it on its teacher's runs
  when ``readout_quantiles`` is set, :func:`agents.wear_readout.fit_wear_readout`; without a
  warm start there is no read-out, as there is no wear index): the largest over the joints of
  each joint's wear as boosted trees read it from the joint's own columns
  (:func:`wear_readout`): its peak and level ratios, slow and fast, and the rise of each
  ``readout_quantiles`` quantile as ``current_rise`` defines it, whether or not the policy
  sees ``current_rise``, each floored (:data:`RATIO_FLOOR`, :data:`READOUT_RISE_FLOOR_A`: a
  sensor fault is no evidence of wear). The rise tells friction from demagnetisation, which the peak ratio alone
  cannot; one number keeps the policy's inputs few. A joint whose channel has dropped out (its
  recent periods read far below its reference, :data:`DEAD_CHANNEL_RATIO`) reads
  :data:`UNSEEN_WEAR`: its wear cannot be seen, and a maintenance clears the fault (the warm
  start's teacher maintains on a dropout too); its level and ratio features hold their last
  live values meanwhile (:data:`HELD_WHEN_DEAD`). So does a joint whose reference, taken at the
  nominal speed, lies above ``reference_bound`` (the warm start fits it on its teacher's runs,
  :func:`agents.pretrain.fit_reference_bound`): an obstruction acted through its reference
  periods (:func:`tainted_references`);
* with ``drag`` (a ``"dq"`` sensor and the environment's ``command_observation``):
  ``drag_ratio`` (4,), the log-ratio of each joint's friction current
  (:func:`friction_current`, fitted on its q current and the commanded motion over the last
  ``ema_steps`` periods) to the same fitted on its reference periods, floored
  (:data:`RATIO_FLOOR`); the read-out reads it too. The peak and the RMS weigh the inertia of
  the arm and the payload, which differ from robot to robot, so on J1-J3 they read a joint's
  wear less well than its friction does (``studies/wear_signatures.py``);
* with ``ripple`` (as ``drag``): ``ripple_rise`` and ``ripple_rise_fast`` (4,) each, how much
  the :data:`RIPPLE_QUANTILE` of each joint's absolute sample-to-sample change of its raw q
  current where the joint moves (:func:`moving_changes`), pooled over the last ``ema_steps``
  (``fast_ema_steps``) periods at the same speed, exceeds the same pooled over its reference
  periods [A]; the read-out reads them too. A bearing defect's torque ripple (periodic in the
  motor angle, an absolute share of the rated torque that grows with the wear) makes the q
  current of a turning motor jitter from sample to sample, which the EMI filter of the other
  features averages away and the RMS transducer's averaging hides. It reads the wear itself,
  not a ratio to the robot's own friction or inertia: at a wear of 0.9 its rise spreads over
  robots of the class by 0.02-0.03 of its mean on J1-J4, the drag ratio by 0.08-0.18 and the
  RMS sensor's peak ratio by 0.13-0.39 (``studies/wear_signatures.py``, rows ``ripple``);
* with a ``"dq"`` sensor, every feature reads each joint's q channel alone: field-oriented
  control holds the d current near 0, so it carries no torque, and pooled with the q samples
  it would lower every quantile and dilute the RMS (at a wear of 0.9 the elbow's 95th
  percentile of the pooled samples reads a log-ratio of 0.02 ± 0.21 over robots of the
  class, that of the q channel alone 0.15 ± 0.12: ``studies/wear_signatures.py --robots
  24``, rows ``peak, dq``);
* ``operating`` (2,): periods run at nominal and at slow speed since the last maintenance,
  over ``horizon_steps``;
* ``speed`` (1,): the speed setting over the nominal speed; ``maintenance`` (1,): the
  downtime left over the downtime of a stop;
* with an estimator (:class:`predictors.wrappers.EstimatorObservation` inside):
  ``state_probs`` (K,) as given and ``state_probs_ema`` (K,) smoothed over ``ema_steps``;
  ``anomaly`` (2,): log(1 + anomaly score), now and smoothed.

:class:`ObservationPipeline` applies the same wrappers' transforms to raw observations, so a
trained agent can act in an environment that is not wrapped (evaluation, recording).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from typing import Any, Generic, TypeVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from agents.baselines import joint_samples
from agents.wear_readout import WearReadout
from predictors.filters import anti_pulse_average, validate_filter_n
from predictors.reference import (
    LEVEL_FLOOR_A,
    ReferenceLevels,
    channel_levels,
    speed_key,
    usual_periods,
)

N_JOINTS = 4
Period, Reference = TypeVar("Period"), TypeVar("Reference")
#: The ratio features a joint's wear read-out reads first, in this order (:func:`wear_readout`).
READOUT_RATIOS = ("peak_ratio", "peak_ratio_fast", "level_ratio", "level_ratio_fast")
#: The drag feature (with ``FeatureConfig.drag``), read by the read-out after ``READOUT_RATIOS``.
DRAG_RATIOS = ("drag_ratio",)
#: The ripple features (with ``FeatureConfig.ripple``), read by the read-out after the drag's.
RIPPLE_RISES = ("ripple_rise", "ripple_rise_fast")
#: The features an estimator inside adds (:class:`~predictors.wrappers.EstimatorObservation`);
#: an agent without one sees the others alone.
ESTIMATOR_FEATURES = ("state_probs", "state_probs_ema", "anomaly")
#: A joint moves (:func:`moving_samples`, for the drag and the ripple) where its commanded
#: speed exceeds this share of its top commanded speed over the periods read.
MOVING_SHARE = 0.05
#: Periods after a maintenance (or a start) before the drag's reference periods: the
#: program's first cycles from rest differ (from the second period on, a sound elbow's drag
#: ratio reads 0.13 high over 12 robots; from the fourth on, within 0.05; ad hoc).
DRAG_REFERENCE_SKIP = 3
#: The quantile of the absolute sample-to-sample change of the raw q current where the joint
#: moves, behind the ripple features: an EMI spike (two changes in a period) barely moves it.
#: Over 16 randomised robots at a wear of 0.9 its rise spreads by 0.02-0.03 of a unit of wear
#: on J1-J4 at 0.75, 0.03-0.04 at the median, 0.12-0.79 for the median over all samples,
#: whose dwells hold it near the noise (ad hoc).
RIPPLE_QUANTILE = 0.75
#: The floor of the ratio features [log-ratio] (the policy's and the read-out's) and of the
#: read-out's rises [A]. Wear only adds current (friction, ripple, a weaker magnet); a joint
#: far below its reference has a sensor fault (a dropout reads a log-ratio near -4). Unfloored,
#: a fit takes that for evidence, and a policy cloned from runs that rarely had one met inputs
#: it had never seen and stopped maintaining the other joints (a held-out episode whose elbow
#: sensor dropped out ran its wrist to failure; floored, it maintained three times).
RATIO_FLOOR, READOUT_RISE_FLOOR_A = -0.5, -0.5
#: A joint whose periods read below this log-ratio to its reference, in the median of the last
#: :data:`DEAD_CHANNEL_PERIODS`, has a dead channel [log of 0.4]. Wear only adds current, and a
#: dropout reads the sensor's noise floor: a shoulder's log-ratio near -4.8, a wrist's (a few
#: ADC steps when sound) between -1.5 and -1.0. A sound joint's single period reads at least
#: -1.2 and one in a thousand below -0.62 (80 randomised episodes, 165,000 joint periods); the
#: median over three periods also passes over an EMI spike through the dead channel.
DEAD_CHANNEL_RATIO = math.log(0.4)
DEAD_CHANNEL_PERIODS = 3
#: The per-joint features that hold a joint's last live values while its channel is dead: a
#: dropout's level (a log-ratio of -5 on a shoulder) is far outside what a policy learns from,
#: and an agent that met it ran another joint to failure with ``fitted_wear`` at 1.
HELD_WHEN_DEAD = ("level", "level_ratio", "level_ratio_fast", "peak_ratio", "peak_ratio_fast")
#: ``fitted_wear`` of a joint with a dead channel: its wear cannot be seen, so it counts as worn
#: out, and a maintenance (which clears the fault) is due.
UNSEEN_WEAR = 1.0
#: What a policy without an estimator reads (:attr:`FeatureConfig.inputs`): the engineered
#: features of :class:`PolicyFeatures`, or the generic per-period summaries of the health
#: estimator's input streams (:class:`agents.current_inputs.CurrentSummaryInputs`), which a
#: health config's agent reads without its estimator (the ablation).
POLICY_INPUTS = ("engineered", "current_summaries")


@dataclass(frozen=True)
class FeatureConfig:
    """Settings of :class:`PolicyFeatures` (``ema_steps`` and the counts are in periods).

    ``inputs`` (:data:`POLICY_INPUTS`) picks what a policy without an estimator reads:
    ``"engineered"`` (these features) or ``"current_summaries"``
    (:class:`agents.current_inputs.CurrentSummaryInputs`, with ``filter_n``,
    ``reference_steps``, ``ema_steps`` and ``horizon_steps``; the other settings unused)."""

    filter_n: int = 12
    ema_steps: float = 8.0
    fast_ema_steps: float = 2.0
    reference_steps: int = 5
    horizon_steps: int = 600
    peak_quantile: float = 0.95
    rise_quantiles: tuple[float, ...] = ()
    reference_skip: int = 0
    peak_sensitivity: tuple[float, ...] | None = None
    readout_quantiles: tuple[float, ...] | None = None
    readout: WearReadout | None = None
    reference_bound: tuple[float, ...] | None = None
    drag: bool = False
    ripple: bool = False
    inputs: str = "engineered"

    @property
    def readout_ratios(self) -> tuple[str, ...]:
        """The ratio (and ripple) features the read-out reads, in its column order."""
        return (
            READOUT_RATIOS
            + (DRAG_RATIOS if self.drag else ())
            + (RIPPLE_RISES if self.ripple else ())
        )

    @property
    def readout_increasing(self) -> tuple[int, ...]:
        """The read-out columns along which it never falls (:func:`~agents.wear_readout.
        fit_wear_readout` ``increasing``): the ripple's, which only wear raises."""
        return tuple(i for i, k in enumerate(self.readout_ratios) if k in RIPPLE_RISES)

    @property
    def readout_columns(self) -> int:
        """Columns of a joint's read-out (:func:`wear_readout`); 0 without a read-out."""
        if self.readout_quantiles is None:
            return 0
        return len(self.readout_ratios) + len(self.readout_quantiles) + 1

    def __post_init__(self) -> None:
        validate_filter_n(self.filter_n)
        if self.inputs not in POLICY_INPUTS:
            raise ValueError(f"inputs must be one of {POLICY_INPUTS}, got {self.inputs!r}")
        for name in ("ema_steps", "fast_ema_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and 1.0 <= v <= 1000.0):
                raise ValueError(f"{name} must be a number in [1, 1000] periods, got {v!r}")
        for name in ("reference_steps", "horizon_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
        for name in ("drag", "ripple"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be true or false, got {getattr(self, name)!r}")
        v = self.reference_skip
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ValueError(f"reference_skip must be an integer >= 0 (periods), got {v!r}")
        q = self.peak_quantile
        if isinstance(q, bool) or not (isinstance(q, (int, float)) and 0.5 <= q <= 1.0):
            raise ValueError(f"peak_quantile must be a number in [0.5, 1], got {q!r}")
        object.__setattr__(
            self,
            "rise_quantiles",
            _quantiles("rise_quantiles", self.rise_quantiles, "none: no current_rise feature"),
        )
        if self.readout_quantiles is not None:
            object.__setattr__(
                self,
                "readout_quantiles",
                _quantiles("readout_quantiles", self.readout_quantiles, "none: the ratios only"),
            )
        if self.readout is not None:
            n = self.readout_columns
            if not n:
                raise ValueError(
                    "a readout needs readout_quantiles (a list of quantiles whose rise the "
                    "read-out reads, [] for the ratios only)"
                )
            readout = WearReadout.from_dict(self.readout, N_JOINTS)
            if readout.n_columns != n:
                raise ValueError(
                    f"the readout reads {readout.n_columns} columns per joint, but "
                    f"readout_quantiles={list(self.readout_quantiles or ())} give {n} (the "
                    "ratios, the rise of each quantile, a constant)"
                )
            object.__setattr__(self, "readout", readout)
        if self.peak_sensitivity is not None:
            values = tuple(self.peak_sensitivity)
            if len(values) != N_JOINTS or not all(_is_number(v) and v >= 0.0 for v in values):
                raise ValueError(
                    f"peak_sensitivity must be {N_JOINTS} finite numbers >= 0 (log-ratio per "
                    f"unit of wear; 0 leaves a joint out), got {self.peak_sensitivity!r}"
                )
            object.__setattr__(self, "peak_sensitivity", tuple(float(v) for v in values))
        if self.reference_bound is not None:
            values = tuple(self.reference_bound)
            if len(values) != N_JOINTS or not all(_is_number(v) for v in values):
                raise ValueError(
                    f"reference_bound must be {N_JOINTS} finite numbers (the log of a sound "
                    f"joint's largest reference RMS [log A]), got {self.reference_bound!r}"
                )
            object.__setattr__(self, "reference_bound", tuple(float(v) for v in values))

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        d = asdict(replace(self, readout=None))
        d["rise_quantiles"] = list(self.rise_quantiles)
        for key in ("peak_sensitivity", "reference_bound"):
            if getattr(self, key) is not None:
                d[key] = list(getattr(self, key))
        if self.readout_quantiles is not None:
            d["readout_quantiles"] = list(self.readout_quantiles)
        if self.readout is not None:
            d["readout"] = self.readout.to_dict()
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FeatureConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise ValueError."""
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown feature settings {unknown}; known: {sorted(known)}")
        data = dict(data)
        for key in ("peak_sensitivity", "reference_bound", "rise_quantiles", "readout_quantiles"):
            if data.get(key) is not None:
                data[key] = tuple(data[key])
        return cls(**data)


def moving_samples(command_velocity: np.ndarray) -> np.ndarray:
    """Where each joint moves (joints, n): its commanded speed above :data:`MOVING_SHARE` of
    its top commanded speed over ``command_velocity`` (joints, n); nowhere if it stands."""
    speed = np.abs(np.asarray(command_velocity, dtype=np.float64))
    top = speed.max(axis=-1, keepdims=True)
    return (speed > MOVING_SHARE * top) & (top > 0.0)


def moving_changes(current_q: np.ndarray, command_velocity: np.ndarray) -> list[np.ndarray]:
    """Per joint, the absolute sample-to-sample changes of ``current_q`` (joints, n) [A] where
    the joint moves at both samples (:func:`moving_samples` of ``command_velocity`` (joints,
    n), sampled alike): what the ripple features take their quantile of."""
    moving = moving_samples(command_velocity)
    both = moving[:, 1:] & moving[:, :-1]
    changes = np.abs(np.diff(np.asarray(current_q, dtype=np.float64), axis=1))
    return [c[m] for c, m in zip(changes, both, strict=True)]


def friction_current(
    current_q: np.ndarray, command_velocity: np.ndarray, typical_speed: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Per joint, the q current that friction draws at the joint's typical speed [A], and that
    speed: a least-squares fit of ``current_q`` (joints, n) [A] on the commanded motion
    ``command_velocity`` (joints, n), sampled alike: a Coulomb term (the direction of motion,
    where the joint moves, :data:`MOVING_SHARE`), a viscous term (the velocity), an inertia term
    (its change per sample) and a constant (gravity, the sensor's offset). The friction
    current is the Coulomb term plus the viscous one at ``typical_speed`` (joints,), by default
    the mean commanded speed where the joint moves.

    The inertia's current, which the payload and the arm make differ from robot to robot, goes
    to its own term, so the friction that wear raises is read apart from it."""
    current_q = np.asarray(current_q, dtype=np.float64)
    command = np.asarray(command_velocity, dtype=np.float64)
    friction, speeds = np.zeros(len(command)), np.zeros(len(command))
    for j, (q, v, moving) in enumerate(
        zip(current_q, command, moving_samples(command), strict=True)
    ):
        if moving.sum() < 4:
            continue
        x = np.column_stack([np.sign(v) * moving, v, np.gradient(v), np.ones_like(v)])
        coef = np.linalg.lstsq(x, q, rcond=None)[0]
        speeds[j] = np.abs(v[moving]).mean() if typical_speed is None else typical_speed[j]
        friction[j] = coef[0] + coef[1] * speeds[j]
    return friction, speeds


def _is_number(v: Any) -> bool:
    """Whether ``v`` is a finite int or float (not a bool)."""
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _quantiles(name: str, values: Any, empty: str) -> tuple[float, ...]:
    """``values`` as a tuple of floats, checked distinct, increasing and in [0, 1]."""
    q = tuple(values)
    if not all(_is_number(v) and 0.0 <= v <= 1.0 for v in q) or list(q) != sorted(set(q)):
        raise ValueError(
            f"{name} must be distinct increasing numbers in [0, 1] ({empty}), got {values!r}"
        )
    return tuple(float(v) for v in q)


def _box(n: int, low: float = -np.inf, high: float = np.inf) -> spaces.Box:
    return spaces.Box(low, high, (n,), np.float32)


def _alpha(steps: float) -> float:
    """The weight of the newest value in an exponential average over ``steps`` values."""
    return 1.0 - math.exp(-1.0 / steps)


class _LevelTracker:
    """One per-joint statistic since the last maintenance: per speed, its RMS over the last
    ``ema_steps`` and ``fast_ema_steps`` periods (exponential averages of its square) and
    its log-ratios to the :class:`ReferenceLevels` reference (0 until that is complete)."""

    def __init__(self, config: FeatureConfig) -> None:
        self.alpha, self.alpha_fast = _alpha(config.ema_steps), _alpha(config.fast_ema_steps)
        self._reference = ReferenceLevels(config.reference_steps)
        self._slow: dict[float, np.ndarray] = {}
        self._fast: dict[float, np.ndarray] = {}

    def update(
        self, value: np.ndarray, speed: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
        """Feed one operating period's ``value`` [A]; returns (level, ratio, fast ratio, this
        period's ratio), the ratios 0 and this period's None until the reference is complete."""
        key, square = speed_key(speed), value * value
        slow = _ema(self._slow.get(key), square, self.alpha)
        fast = _ema(self._fast.get(key), square, self.alpha_fast)
        self._slow[key], self._fast[key] = slow, fast
        level = np.sqrt(slow)
        reference = self._reference.update(value, speed, 0.0)
        if reference is None:
            zero = np.zeros_like(level)
            return level, zero, zero, None
        return (
            level,
            np.log((level + LEVEL_FLOOR_A) / reference),
            np.log((np.sqrt(fast) + LEVEL_FLOOR_A) / reference),
            np.log((value + LEVEL_FLOOR_A) / reference),
        )


class _ReferencePeriods(Generic[Period, Reference]):
    """Per speed, one statistic's last ``window`` periods and its reference: ``summarise`` of
    the ``steps`` periods at this speed after the first ``skip`` since the last maintenance."""

    def __init__(
        self,
        window: int,
        steps: int,
        skip: int,
        summarise: Callable[[list[Period]], Reference],
    ) -> None:
        self.window, self.steps, self.skip, self.summarise = window, steps, skip, summarise
        self._recent: dict[float, deque[Period]] = {}
        self._seen: dict[float, int] = {}
        self._first: dict[float, list[Period]] = {}
        self._reference: dict[float, Reference] = {}

    def update(self, period: Period, speed: float) -> tuple[list[Period], Reference] | None:
        """Feed one operating period's statistic; returns (the recent periods at this speed,
        oldest first, and the reference), None until the reference is complete."""
        key = speed_key(speed)
        recent = self._recent.setdefault(key, deque(maxlen=self.window))
        recent.append(period)
        if key not in self._reference:
            self._seen[key] = self._seen.get(key, 0) + 1
            if self._seen[key] <= self.skip:
                return None
            first = self._first.setdefault(key, [])
            first.append(period)
            if len(first) < self.steps:
                return None
            self._reference[key] = self.summarise(first)
            del self._first[key]
        return list(recent), self._reference[key]


def ripple_level(periods: list[list[np.ndarray]]) -> np.ndarray:
    """(joints,) :data:`RIPPLE_QUANTILE` of each joint's :func:`moving_changes`, given per
    period, pooled over ``periods`` [A]; 0 for a joint that did not move."""
    pooled = [np.concatenate(changes) for changes in zip(*periods, strict=True)]
    return np.array([np.quantile(x, RIPPLE_QUANTILE) if x.size else 0.0 for x in pooled])


class _PooledTracker(Generic[Period]):
    """Per speed, a statistic ``pool`` of the last ``ema_steps`` and ``fast_ema_steps`` periods
    (rounded), and ``reference`` (``pool`` if not given) of the reference periods: the
    ``reference_steps`` periods at this speed since the last maintenance after its first
    ``reference_skip`` (the robot starts from rest, which lowers the low quantiles)."""

    def __init__(
        self,
        config: FeatureConfig,
        pool: Callable[[list[Period]], np.ndarray],
        reference: Callable[[list[Period]], np.ndarray] | None = None,
    ) -> None:
        self.pool = pool
        self.fast_steps = max(1, round(config.fast_ema_steps))
        window = max(self.fast_steps, round(config.ema_steps))
        self._periods = _ReferencePeriods(
            window, config.reference_steps, config.reference_skip, reference or pool
        )

    def update(
        self, period: Period, speed: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Feed one operating period's data; returns the pooled statistic (slow, fast,
        reference), None until the reference is complete."""
        got = self._periods.update(period, speed)
        if got is None:
            return None
        periods, reference = got
        return self.pool(periods), self.pool(periods[-self.fast_steps :]), reference


def _quantile_tracker(config: FeatureConfig, quantiles: tuple[float, ...]) -> _PooledTracker:
    """A tracker of each joint's absolute filtered current (fed as (joints, n) [A]): its
    (joints, quantiles) ``quantiles`` pooled over the periods [A]; the reference leaves out
    the periods :func:`usual_periods` leaves out."""
    q = np.asarray(quantiles, dtype=np.float64)

    def pooled(periods: list[np.ndarray]) -> np.ndarray:
        return np.quantile(np.concatenate(periods, axis=1), q, axis=1).T

    def reference(first: list[np.ndarray]) -> np.ndarray:
        stacked = np.stack(first)  # (periods, joints, n)
        keep = usual_periods(np.stack([channel_levels(period.T) for period in first]))
        return np.stack([np.quantile(stacked[keep[:, j], j], q) for j in range(keep.shape[1])])

    return _PooledTracker(config, pooled, reference)


def wear_index(
    peak_ratio: np.ndarray, peak_ratio_fast: np.ndarray, sensitivity: tuple[float, ...]
) -> np.ndarray:
    """The ``wear_index`` feature: (slow, fast) largest peak ratio over its joint's
    sensitivity, joints with sensitivity 0 left out; ratios stack on the first axes."""
    scale = np.asarray(sensitivity, dtype=np.float64)
    used = scale > 0.0
    if not np.any(used):
        return np.zeros((*np.shape(peak_ratio)[:-1], 2), dtype=np.float32)
    slow = np.max(np.asarray(peak_ratio)[..., used] / scale[used], axis=-1)
    fast = np.max(np.asarray(peak_ratio_fast)[..., used] / scale[used], axis=-1)
    return np.stack([slow, fast], axis=-1).astype(np.float32)


def wear_readout(
    columns: np.ndarray, readout: WearReadout, dead: np.ndarray | None = None
) -> np.ndarray:
    """The ``fitted_wear`` feature: the largest over the joints of the ``readout`` of the
    read-out ``columns`` (..., joints, n) (..., 1); joints whose channel is ``dead`` (...,
    joints) read :data:`UNSEEN_WEAR`."""
    wear = readout.predict(columns)
    if dead is not None:
        wear = np.where(dead, UNSEEN_WEAR, wear)
    return np.max(wear, axis=-1, keepdims=True).astype(np.float32)


def nominal_references(features: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Each joint's log reference RMS [log A] read from the policy ``features`` (``level``,
    ``level_ratio``, ``speed``; (..., n) arrays), and where it is read: (..., joints) each.

    The log reference is the joint's ``level`` less its ``level_ratio``; it is read where that
    ratio is set (exactly 0 until the reference is complete) and the robot runs at the nominal
    speed, which the reference bound is fitted at and applies to."""
    ratio = np.asarray(features["level_ratio"], dtype=np.float64)
    reference = np.asarray(features["level"], dtype=np.float64) - ratio
    nominal = np.asarray(features["speed"], dtype=np.float64)[..., :1] >= 1.0
    return reference, (ratio != 0.0) & nominal


def tainted_references(features: dict[str, np.ndarray], bound: tuple[float, ...]) -> np.ndarray:
    """Which joints' references (:func:`nominal_references`) lie above ``bound`` (joints,)
    [log A] (:func:`agents.pretrain.fit_reference_bound`): (..., joints).

    A reference above every sound joint's of the class was taken under an obstruction: the
    obstruction's current hides the wear's rise, and the work it adds wears the joint fast (a
    wrist can go from new to worn out within the obstruction)."""
    reference, read = nominal_references(features)
    return read & (reference > np.asarray(bound, dtype=np.float64))


def _ema(previous: Any, value: Any, alpha: float) -> Any:
    return value if previous is None else previous + alpha * (value - previous)


class _DragTracker:
    """Per speed, each joint's :func:`friction_current` [A] fitted over the last ``ema_steps``
    periods (rounded) and over its reference: the ``reference_steps`` periods at this speed
    after the first :data:`DRAG_REFERENCE_SKIP` since the last maintenance."""

    def __init__(self, config: FeatureConfig) -> None:
        self._periods = _ReferencePeriods(
            max(1, round(config.ema_steps)), config.reference_steps, DRAG_REFERENCE_SKIP, self._fit
        )

    @staticmethod
    def _fit(periods: list[tuple[np.ndarray, np.ndarray]], speed: np.ndarray | None = None):
        q = np.concatenate([p[0] for p in periods], axis=1)
        v = np.concatenate([p[1] for p in periods], axis=1)
        return friction_current(q, v, speed)

    def update(
        self, current_q: np.ndarray, command: np.ndarray, speed: float
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Feed one operating period's filtered q currents and commanded velocities (joints,
        n); returns the (joints,) friction currents (recent, reference) [A], None until the
        reference is complete."""
        got = self._periods.update((current_q, command), speed)
        if got is None:
            return None
        periods, (reference, typical) = got
        return self._fit(periods, typical)[0], reference


class PolicyFeatures(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Compact, self-calibrating features of a ScaraCurrent-v0 observation (see the module)."""

    def __init__(self, env: gym.Env, config: FeatureConfig | None = None) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, config=config)
        gym.ObservationWrapper.__init__(self, env)
        self.config = config or FeatureConfig()
        space = env.observation_space
        needed = {"currents", "speed", "maintenance"}
        if not isinstance(space, spaces.Dict) or not needed <= set(space.spaces):
            raise ValueError(
                f"PolicyFeatures needs a Dict observation with {sorted(needed)}, got {space}"
            )
        channels = space["currents"].shape[1]
        if channels % N_JOINTS:
            raise ValueError(
                f"currents must have a multiple of {N_JOINTS} channels, got {channels}"
            )
        samples = space["currents"].shape[0]
        if samples < self.config.filter_n:
            raise ValueError(
                f"filter_n={self.config.filter_n} exceeds the {samples} samples of one period"
            )
        if (self.config.drag or self.config.ripple) and (
            channels != 2 * N_JOINTS or "command_velocity" not in space.spaces
        ):
            flags = " and ".join(f"{k}=True" for k in ("drag", "ripple") if getattr(self.config, k))
            raise ValueError(
                f"{flags} needs a signed q current and the commanded motion: a "
                f'sensor_mode="dq" environment ({2 * N_JOINTS} current channels) made with '
                f"command_observation=True; this one has {channels} channels and the "
                f"observation keys {sorted(space.spaces)}"
            )
        #: a joint's channels are its (d, q) currents: the features read q alone (see the module)
        self.q_only = channels == 2 * N_JOINTS
        base = env.unwrapped
        mc = getattr(base, "maintenance_config", None)
        self.nominal_speed = float(getattr(mc, "nominal_speed", 1.0))
        self.downtime_s = float(getattr(mc, "downtime_s", 1.0)) or 1.0
        self.lead_time_s = float(getattr(mc, "lead_time_s", 0.0)) or 1.0
        self.alpha = _alpha(self.config.ema_steps)
        bound = float(np.max(space["currents"].high))
        log_lo, log_hi = math.log(LEVEL_FLOOR_A), math.log(bound + LEVEL_FLOOR_A)
        n_rise = len(self.config.rise_quantiles)
        entries: dict[str, spaces.Space] = {
            "level": _box(N_JOINTS, log_lo, log_hi),
            "level_ratio": _box(N_JOINTS, log_lo - log_hi, log_hi - log_lo),
            "level_ratio_fast": _box(N_JOINTS, log_lo - log_hi, log_hi - log_lo),
            "peak_ratio": _box(N_JOINTS, log_lo - log_hi, log_hi - log_lo),
            "peak_ratio_fast": _box(N_JOINTS, log_lo - log_hi, log_hi - log_lo),
            **({"current_rise": _box(N_JOINTS * n_rise, -bound, bound)} if n_rise else {}),
            **({"wear_index": _box(2)} if self.config.peak_sensitivity else {}),
            **(
                {k: _box(N_JOINTS, log_lo - log_hi, log_hi - log_lo) for k in DRAG_RATIOS}
                if self.config.drag
                else {}
            ),
            **(
                {k: _box(N_JOINTS, -2.0 * bound, 2.0 * bound) for k in RIPPLE_RISES}
                if self.config.ripple
                else {}
            ),
            **({"fitted_wear": _box(1)} if self.config.readout is not None else {}),
            "operating": _box(2, 0.0),
            "speed": _box(1, 0.0, 1.0 / self.nominal_speed),
            "maintenance": _box(1, 0.0, 1.0),
            **(
                {"maintenance_call": _box(1, 0.0, 1.0)}
                if "maintenance_call" in space.spaces
                else {}
            ),
        }
        self.has_probs = "state_probs" in space.spaces
        self.has_anomaly = "anomaly_score" in space.spaces
        if self.has_probs:
            k = space["state_probs"].shape[0]
            entries["state_probs"] = _box(k, 0.0, 1.0)
            entries["state_probs_ema"] = _box(k, 0.0, 1.0)
        if self.has_anomaly:
            entries["anomaly"] = _box(2, 0.0)
        self.observation_space = spaces.Dict(entries)
        self.reset_state()

    def reset_state(self) -> None:
        """Forget the episode: references, smoothed values and operating time.

        ``joint_columns`` (joints, ``config.readout_columns``) holds the last observation's
        read-out columns (:func:`wear_readout`; floored, see the module), which the warm start
        fits the read-out on; ``dead_channels`` (joints,) which joints' channels read dead
        (:data:`DEAD_CHANNEL_RATIO`); ``tainted_references`` (joints,) which joints' references
        lie above the config's ``reference_bound`` (:func:`tainted_references`)."""
        self.joint_columns = np.zeros((N_JOINTS, self.config.readout_columns))
        self.dead_channels = np.zeros(N_JOINTS, dtype=bool)
        self.tainted_references = np.zeros(N_JOINTS, dtype=bool)
        self._since_maintenance()
        self._probs_ema: np.ndarray | None = None
        self._anomaly_ema: float | None = None

    def _since_maintenance(self) -> None:
        self._rms = _LevelTracker(self.config)
        self._quantiles = _quantile_tracker(
            self.config,
            (
                self.config.peak_quantile,
                *self.config.rise_quantiles,
                *(self.config.readout_quantiles or ()),
            ),
        )
        self._drag = _DragTracker(self.config)
        self._ripple = _PooledTracker(self.config, ripple_level)  # of moving_changes
        self._operating = np.zeros(2)
        self._period_ratios: deque[np.ndarray] = deque(maxlen=DEAD_CHANNEL_PERIODS)
        self._held: dict[str, np.ndarray] = {}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset the environment and the features' memory."""
        self.reset_state()
        return super().reset(seed=seed, options=options)

    def observation(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The features of one step's observation (updates the wrapper's memory)."""
        speed = float(observation["speed"][0])
        downtime = float(observation["maintenance"][0])
        samples = joint_samples(observation["currents"], self.config.filter_n)
        if self.q_only:  # a joint's samples are (d, q) pairs
            samples = samples[:, 1::2]
        level = channel_levels(samples.T)
        if downtime > 0.0:  # a maintenance stop: the robot's condition starts afresh
            self._since_maintenance()
            self._probs_ema = None
            self._anomaly_ema = None
        ratio = ratio_fast = peak_ratio = peak_fast = drag_ratio = np.zeros(N_JOINTS)
        ripple = ripple_fast = np.zeros(N_JOINTS)
        self.dead_channels = np.zeros(N_JOINTS, dtype=bool)
        self.tainted_references = np.zeros(N_JOINTS, dtype=bool)
        n_rise = len(self.config.rise_quantiles)
        rise = np.zeros((N_JOINTS, n_rise))
        readout_rise = np.zeros((N_JOINTS, len(self.config.readout_quantiles or ())))
        if speed > 0.0 and downtime <= 0.0:
            self._operating[0 if speed >= self.nominal_speed else 1] += 1.0
            level, ratio, ratio_fast, period_ratio = self._rms.update(level, speed)
            if period_ratio is not None:
                self._period_ratios.append(period_ratio)
            if len(self._period_ratios) == DEAD_CHANNEL_PERIODS:
                recent = np.median(np.stack(self._period_ratios), axis=0)
                self.dead_channels = recent < DEAD_CHANNEL_RATIO
            ratio, ratio_fast = (np.maximum(r, RATIO_FLOOR) for r in (ratio, ratio_fast))
            pooled = self._quantiles.update(np.abs(samples), speed)
            if pooled is not None:
                slow, fast, reference = pooled
                peak_reference = reference[:, 0] + LEVEL_FLOOR_A
                peak_ratio = np.log((slow[:, 0] + LEVEL_FLOOR_A) / peak_reference)
                peak_fast = np.log((fast[:, 0] + LEVEL_FLOOR_A) / peak_reference)
                peak_ratio, peak_fast = (
                    np.maximum(r, RATIO_FLOOR) for r in (peak_ratio, peak_fast)
                )
                rise = slow[:, 1 : 1 + n_rise] - reference[:, 1 : 1 + n_rise]
                readout_rise = slow[:, 1 + n_rise :] - reference[:, 1 + n_rise :]
            if self.config.drag:
                command = anti_pulse_average(
                    np.asarray(observation["command_velocity"], dtype=np.float64),
                    self.config.filter_n,
                )
                drags = self._drag.update(samples, command.T, speed)
                if drags is not None:
                    floor = LEVEL_FLOOR_A
                    drag, reference = (np.maximum(d, 0.0) + floor for d in drags)
                    drag_ratio = np.maximum(np.log(drag / reference), RATIO_FLOOR)
            if self.config.ripple:
                jitter = self._ripple.update(
                    moving_changes(
                        np.asarray(observation["currents"], dtype=np.float64)[:, 1::2].T,
                        np.asarray(observation["command_velocity"], dtype=np.float64).T,
                    ),
                    speed,
                )
                if jitter is not None:
                    slow, fast, reference = jitter
                    ripple, ripple_fast = (
                        np.maximum(x - reference, READOUT_RISE_FLOOR_A) for x in (slow, fast)
                    )
        if self.config.readout_quantiles is not None:
            ratios = {
                "peak_ratio": peak_ratio,
                "peak_ratio_fast": peak_fast,
                "level_ratio": ratio,
                "level_ratio_fast": ratio_fast,
                "drag_ratio": drag_ratio,
                "ripple_rise": ripple,
                "ripple_rise_fast": ripple_fast,
            }
            self.joint_columns = np.column_stack(
                [
                    *(ratios[key] for key in self.config.readout_ratios),
                    np.maximum(readout_rise, READOUT_RISE_FLOOR_A),
                    np.ones(N_JOINTS),
                ]
            )
        out = {
            "level": np.log(level + LEVEL_FLOOR_A).astype(np.float32),
            "level_ratio": ratio.astype(np.float32),
            "level_ratio_fast": ratio_fast.astype(np.float32),
            "peak_ratio": peak_ratio.astype(np.float32),
            "peak_ratio_fast": peak_fast.astype(np.float32),
            **({"drag_ratio": drag_ratio.astype(np.float32)} if self.config.drag else {}),
            **(
                {
                    "ripple_rise": ripple.astype(np.float32),
                    "ripple_rise_fast": ripple_fast.astype(np.float32),
                }
                if self.config.ripple
                else {}
            ),
            **({"current_rise": rise.reshape(-1).astype(np.float32)} if rise.size else {}),
            **(
                {"wear_index": wear_index(peak_ratio, peak_fast, self.config.peak_sensitivity)}
                if self.config.peak_sensitivity
                else {}
            ),
            "operating": (self._operating / self.config.horizon_steps).astype(np.float32),
            "speed": np.array([speed / self.nominal_speed], dtype=np.float32),
            "maintenance": np.array([min(downtime / self.downtime_s, 1.0)], dtype=np.float32),
        }
        if "maintenance_call" in observation:  # the time until the called technician arrives
            out["maintenance_call"] = np.array(
                [min(float(observation["maintenance_call"][0]) / self.lead_time_s, 1.0)],
                dtype=np.float32,
            )
        self._hold_dead_channels(out)
        if self.config.reference_bound is not None:
            self.tainted_references = tainted_references(out, self.config.reference_bound)
        if self.config.readout is not None:
            out["fitted_wear"] = wear_readout(
                self.joint_columns, self.config.readout, self.unseen_joints
            )
        if self.has_probs:
            p = np.asarray(observation["state_probs"], dtype=np.float64)
            self._probs_ema = _ema(self._probs_ema, p, self.alpha)
            out["state_probs"] = p.astype(np.float32)
            out["state_probs_ema"] = self._probs_ema.astype(np.float32)
        if self.has_anomaly:
            a = math.log1p(float(observation["anomaly_score"][0]))
            self._anomaly_ema = _ema(self._anomaly_ema, a, self.alpha)
            out["anomaly"] = np.array([a, self._anomaly_ema], dtype=np.float32)
        return out

    @property
    def unseen_joints(self) -> np.ndarray:
        """Joints (joints,) whose wear the currents cannot show: a dead channel or a tainted
        reference; their ``fitted_wear`` reads :data:`UNSEEN_WEAR`."""
        return self.dead_channels | self.tainted_references

    def _hold_dead_channels(self, out: dict[str, np.ndarray]) -> None:
        """Dead joints' :data:`HELD_WHEN_DEAD`, drag and ripple features take their last live
        values (in place); live joints' values are kept as the last live ones."""
        dead = self.dead_channels
        for key in (k for k in HELD_WHEN_DEAD + DRAG_RATIOS + RIPPLE_RISES if k in out):
            held = self._held.setdefault(key, out[key].copy())
            out[key][dead] = held[dead]
            held[~dead] = out[key][~dead]


class ObservationPipeline:
    """The transforms of a stack of observation wrappers, applied to raw observations.

    ``wrappers`` are innermost first; each must have ``observation(obs)`` and
    ``reset_state()``. Call :meth:`reset` at the start of every episode.
    """

    def __init__(self, wrappers: list[gym.ObservationWrapper]) -> None:
        for w in wrappers:
            if not hasattr(w, "reset_state"):
                raise ValueError(f"{type(w).__name__} has no reset_state(): cannot be replayed")
        self.wrappers = list(wrappers)

    @property
    def observation_space(self) -> spaces.Space:
        """The space of the transformed observations."""
        return self.wrappers[-1].observation_space

    def reset(self) -> None:
        """Forget the episode in every stage."""
        for w in self.wrappers:
            w.reset_state()

    def __call__(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        for w in self.wrappers:
            observation = w.observation(observation)
        return observation


def observation_wrappers(
    env: gym.Env,
    estimators: dict[str, Any] | None = None,
    features: FeatureConfig | None = None,
) -> list[gym.ObservationWrapper]:
    """The agent's observation stack over ``env``, innermost first: an
    :class:`~predictors.wrappers.EstimatorObservation` when ``estimators`` (roles
    ``"classifier"``/``"regressor"`` to estimators or files) are given, then
    :class:`PolicyFeatures`. With a ``"health"`` estimator alone, a
    :class:`~predictors.health.wrapper.HealthObservation` and then
    :class:`~agents.health_inputs.HealthPolicyInputs` (``features.horizon_steps`` its
    horizon): no feature computed from the currents. With ``features.inputs`` of
    ``"current_summaries"`` (no estimator: a health config's ablation), a
    :class:`~agents.current_inputs.CurrentSummaryInputs` alone. ``stack[-1]`` is the
    environment the policy acts in."""
    stack: list[gym.ObservationWrapper] = []
    inner = env
    features = features or FeatureConfig()
    if features.inputs == "current_summaries":
        if estimators:
            raise ValueError(
                "features inputs='current_summaries' are the inputs of a policy without an "
                f"estimator, got estimator roles {sorted(estimators)}"
            )
        from agents.current_inputs import CurrentSummaryInputs

        return [
            CurrentSummaryInputs(
                env,
                filter_n=features.filter_n,
                reference_steps=features.reference_steps,
                ema_steps=features.ema_steps,
                horizon_steps=features.horizon_steps,
            )
        ]
    if estimators and "health" in estimators:
        from agents.health_inputs import HealthPolicyInputs  # torch only with estimators
        from predictors.health.wrapper import HealthObservation

        if set(estimators) != {"health"}:
            raise ValueError(
                f"a health estimator is the policy's only estimator, got roles {sorted(estimators)}"
            )
        inner = HealthObservation(inner, estimators["health"])
        return [inner, HealthPolicyInputs(inner, horizon_steps=features.horizon_steps)]
    if estimators:
        from predictors.wrappers import EstimatorObservation  # torch only with estimators

        unknown = sorted(set(estimators) - {"classifier", "regressor"})
        if unknown:
            raise ValueError(
                "estimator roles must be 'classifier' and/or 'regressor' (or 'health' alone), "
                f"got {unknown}"
            )
        inner = EstimatorObservation(
            inner, estimators.get("classifier"), estimators.get("regressor")
        )
        stack.append(inner)
    stack.append(PolicyFeatures(inner, features))
    return stack


__all__ = [
    "ESTIMATOR_FEATURES",
    "POLICY_INPUTS",
    "FeatureConfig",
    "ObservationPipeline",
    "PolicyFeatures",
    "observation_wrappers",
    "wear_index",
    "wear_readout",
]
