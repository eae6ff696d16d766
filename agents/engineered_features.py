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
  runs, :func:`agents.feature_calibration.fit_peak_sensitivity`): the largest over the joints of
  each peak ratio over that joint's log-ratio per unit of wear, slow and fast, so about the wear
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
  :func:`agents.feature_calibration.fit_reference_bound`): an obstruction acted through its
  reference periods (:func:`tainted_references`);
* with ``drag`` (a ``"dq"`` sensor and the environment's ``command_observation``):
  ``drag_ratio`` (4,), the log-ratio of each joint's friction current
  (:func:`agents.current_trackers.friction_current`, fitted on its q current and the commanded
  motion over the last ``ema_steps`` periods) to the same fitted on its reference periods, floored
  (:data:`RATIO_FLOOR`); the read-out reads it too. The peak and the RMS weigh the inertia of
  the arm and the payload, which differ from robot to robot, so on J1-J3 they read a joint's
  wear less well than its friction does (``studies/wear_signatures.py``);
* with ``ripple`` (as ``drag``): ``ripple_rise`` and ``ripple_rise_fast`` (4,) each, how much
  the :data:`agents.current_trackers.RIPPLE_QUANTILE` of each joint's absolute sample-to-sample
  change of its raw q current where the joint moves
  (:func:`agents.current_trackers.moving_changes`), pooled over the last ``ema_steps``
  (``fast_ema_steps``) periods at the same speed, exceeds the same pooled over its reference periods
  [A]; the read-out reads them too. A bearing defect's torque ripple (periodic in the motor angle,
  an absolute share of the rated torque that grows with the wear) makes the q current of a turning
  motor jitter from sample to sample, which the EMI filter of the other features averages away and
  the RMS transducer's averaging hides. It reads the wear itself, not a ratio to the robot's own
  friction or inertia: at a wear of 0.9 its rise spreads over robots of the class by 0.02-0.03 of
  its mean on J1-J4, the drag ratio by 0.08-0.18 and the RMS sensor's peak ratio by 0.13-0.39
  (``studies/wear_signatures.py``, rows ``ripple``);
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

The settings are :class:`agents.feature_config.FeatureConfig`; the per-joint statistics and
their references are kept by the trackers of :mod:`agents.current_trackers`, and
:mod:`agents.observation_stack` puts the wrapper over an estimator.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from agents.baselines import joint_samples
from agents.current_trackers import (
    DragTracker,
    LevelTracker,
    PooledTracker,
    ema_alpha,
    ema_update,
    moving_changes,
    quantile_tracker,
    ripple_level,
)
from agents.feature_config import DRAG_RATIOS, N_JOINTS, RIPPLE_RISES, FeatureConfig
from agents.wear_readout import WearReadout
from predictors.filters import anti_pulse_average
from predictors.reference import LEVEL_FLOOR_A, channel_levels

#: The features an estimator inside adds (:class:`~predictors.wrappers.EstimatorObservation`);
#: an agent without one sees the others alone.
ESTIMATOR_FEATURES = ("state_probs", "state_probs_ema", "anomaly")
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


def _box(n: int, low: float = -np.inf, high: float = np.inf) -> spaces.Box:
    return spaces.Box(low, high, (n,), np.float32)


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
    [log A] (:func:`agents.feature_calibration.fit_reference_bound`): (..., joints).

    A reference above every sound joint's of the class was taken under an obstruction: the
    obstruction's current hides the wear's rise, and the work it adds wears the joint fast (a
    wrist can go from new to worn out within the obstruction)."""
    reference, read = nominal_references(features)
    return read & (reference > np.asarray(bound, dtype=np.float64))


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
        self.alpha = ema_alpha(self.config.ema_steps)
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
        self._rms = LevelTracker(self.config)
        self._quantiles = quantile_tracker(
            self.config,
            (
                self.config.peak_quantile,
                *self.config.rise_quantiles,
                *(self.config.readout_quantiles or ()),
            ),
        )
        self._drag = DragTracker(self.config)
        self._ripple = PooledTracker(self.config, ripple_level)  # of moving_changes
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
            self._probs_ema = ema_update(self._probs_ema, p, self.alpha)
            out["state_probs"] = p.astype(np.float32)
            out["state_probs_ema"] = self._probs_ema.astype(np.float32)
        if self.has_anomaly:
            a = math.log1p(float(observation["anomaly_score"][0]))
            self._anomaly_ema = ema_update(self._anomaly_ema, a, self.alpha)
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


__all__ = [
    "DEAD_CHANNEL_PERIODS",
    "DEAD_CHANNEL_RATIO",
    "ESTIMATOR_FEATURES",
    "HELD_WHEN_DEAD",
    "RATIO_FLOOR",
    "READOUT_RISE_FLOOR_A",
    "UNSEEN_WEAR",
    "PolicyFeatures",
    "nominal_references",
    "tainted_references",
    "wear_index",
    "wear_readout",
]
