"""What a policy without the health estimator reads: generic summaries of the estimator's input.

:class:`CurrentSummaryInputs` is the no-estimator ablation of the policy on the health
estimator (:class:`agents.health_inputs.HealthPolicyInputs`): it reads, each decision period,
exactly the streams that :class:`~predictors.health.wrapper.HealthObservation` feeds the
estimator, built by the same functions — the anti-pulse filtered channels with the block
jitter of the channels :func:`agents.maintenance_data.jitter_channels` picks
(:func:`predictors.filters.estimator_inputs`), the commanded joint velocity averaged per block
where the environment gives it (:func:`predictors.health.inputs.command_inputs`), and their
self-calibrated copies, each channel over its RMS just after the last maintenance
(:func:`predictors.health.inputs.period_inputs`) — and summarises each of those channels
(``channel_names``: per joint, as the estimator names them) over the period:

* ``"level"`` (C,): the channel's RMS over its full scale (the observation space's bound: the
  sensor's full scale for a current and its jitter, the joint's top speed for the command), on
  a log scale, ``1 + log10(share) / 4`` clipped to [0, 1] (1: the full scale, 0: 1e-4 of it);
* ``"mean"`` (C,): the channel's mean over its RMS, in [-1, 1] (the self-calibrated copy's
  mean is ``mean`` times ``level_ratio``, so it is not repeated);
* ``"level_ratio"`` (C,): the RMS of the self-calibrated copy, so 1 reads "as after the last
  maintenance" (until the reference is complete, the periods seen so far stand in, as for
  the estimator), clipped to [0, :data:`RATIO_CAP`];
* ``"level_ratio_ema"`` (C,): the root of an exponential average, over ``ema_steps``
  periods since the last maintenance, of ``level_ratio`` squared: a period is not a whole
  number of cycles, and where the estimator's recurrent layer carries the periods before, an
  MLP policy has no memory;
* the status entries of :class:`~agents.policy_status.OperatingStatus`: ``"speed"``,
  ``"maintenance"``, ``"maintenance_call"`` (with a lead time) and ``"operating"``.

Nothing here models a fault: no ripple at the motor angle, no friction fit, no wear
read-out; the comparison with the estimator's agent isolates what the learned estimator adds.
The estimator never reads the reset's observation (a period at rest) nor a maintenance stop's
(its state restarts); there every summary reads 0, and a stop restarts the references and the
average.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from agents.maintenance_data import jitter_channels
from agents.policy_status import DEFAULT_HORIZON_STEPS, OperatingStatus
from predictors.filters import estimator_channel_names, estimator_inputs, validate_filter_n
from predictors.health.inputs import COMMAND_CHANNELS, command_inputs, period_inputs
from predictors.reference import ReferenceLevels, channel_levels

#: The summaries per channel, in the observation's keys.
SUMMARY_KEYS = ("level", "mean", "level_ratio", "level_ratio_ema")
#: ``"level"`` reads 0 at this share of the full scale and below (four decades under it).
LEVEL_FLOOR_SHARE = 1e-4
#: The largest ``"level_ratio"`` (and its average): an obstruction's period can read louder.
RATIO_CAP = 10.0


def _check_steps(name: str, value: object, low: float, high: float) -> float:
    if isinstance(value, bool) or not (isinstance(value, int | float) and low <= value <= high):
        raise ValueError(f"{name} must be a number in [{low:g}, {high:g}] periods, got {value!r}")
    return float(value)


class CurrentSummaryInputs(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Per-period summaries of the health estimator's input streams, with the operating status
    (see the module), from a raw ``ScaraCurrent-v0`` Dict observation.

    :param env: the environment (its observation holds ``"currents"``, ``"speed"`` and
        ``"maintenance"``; ``"command_velocity"`` is read where it is there).
    :param filter_n: the anti-pulse filter's block length (3..14; it must divide a period's
        samples).
    :param reference_steps: periods after a maintenance whose RMS is the self-calibration's
        reference (as the estimator's ``reference_steps``).
    :param ema_steps: periods of ``"level_ratio_ema"``'s average, in [1, 1000].
    :param horizon_steps: periods since maintenance at which ``"operating"`` reads 1.
    """

    def __init__(
        self,
        env: gym.Env,
        filter_n: int = 12,
        reference_steps: int = 5,
        ema_steps: float = 8.0,
        horizon_steps: int = DEFAULT_HORIZON_STEPS,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self,
            filter_n=filter_n,
            reference_steps=reference_steps,
            ema_steps=ema_steps,
            horizon_steps=horizon_steps,
        )
        gym.ObservationWrapper.__init__(self, env)
        space = env.observation_space
        needed = {"currents", "speed", "maintenance"}
        if not isinstance(space, spaces.Dict) or not needed <= set(space.spaces):
            raise ValueError(
                f"CurrentSummaryInputs needs a Dict observation with {sorted(needed)}, got {space}"
            )
        try:
            self.filter_n = validate_filter_n(filter_n)
        except ValueError as err:
            raise ValueError(f"filter_n: {err}") from err
        samples = space["currents"].shape[0]
        if samples % self.filter_n:
            raise ValueError(
                f"filter_n={filter_n} must divide the {samples} current samples of one period"
            )
        ReferenceLevels(reference_steps)  # raises naming reference_steps
        self.reference_steps = int(reference_steps)
        self.ema_steps = _check_steps("ema_steps", ema_steps, 1.0, 1000.0)
        self.alpha = 1.0 - math.exp(-1.0 / self.ema_steps)
        self.status = OperatingStatus(env, horizon_steps)
        base = env.unwrapped
        raw = tuple(str(c) for c in base.channel_names)
        self.jitter = jitter_channels(raw, str(base.sensor_mode))
        self.command = "command_velocity" in space.spaces
        names = estimator_channel_names(raw, self.jitter)
        bound = np.asarray(space["currents"].high[0], np.float64)
        scales = [bound, bound[list(self.jitter)]]
        if self.command:
            names += COMMAND_CHANNELS
            scales.append(np.asarray(space["command_velocity"].high[0], np.float64))
        #: the summarised channels, in the order of every summary's entries
        self.channel_names: tuple[str, ...] = names
        self.full_scale = np.concatenate(scales)
        c = len(names)
        self.observation_space = spaces.Dict(
            {
                "level": spaces.Box(0.0, 1.0, (c,), np.float32),
                "mean": spaces.Box(-1.0, 1.0, (c,), np.float32),
                "level_ratio": spaces.Box(0.0, RATIO_CAP, (c,), np.float32),
                "level_ratio_ema": spaces.Box(0.0, RATIO_CAP, (c,), np.float32),
                **self.status.spaces,
            }
        )
        self.reset_state()

    def reset_state(self) -> None:
        """Forget the episode: the references, the average and the operating count; the next
        observation (a reset's) reads no summary."""
        self._levels = ReferenceLevels(self.reference_steps)
        self._mean_square: np.ndarray | None = None
        self._pending_reset = True
        self.status.reset()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """Reset the environment and the inputs' memory."""
        self.reset_state()
        return super().reset(seed=seed, options=options)

    def streams(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        """One period's streams as the estimator reads them (blocks, C): the filtered channels,
        their jitter and the commanded velocity, before the self-calibration."""
        n = self.filter_n
        x = estimator_inputs(np.asarray(observation["currents"], np.float32), n, self.jitter)
        if self.command:
            x = np.concatenate([x, command_inputs(observation["command_velocity"], n)], axis=1)
        return x

    def observation(self, observation: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The summaries and the status of one step (updates the references and the average)."""
        c = len(self.channel_names)
        out = {key: np.zeros(c, np.float32) for key in SUMMARY_KEYS}
        speed = float(observation["speed"][0])
        stop = float(observation["maintenance"][0]) > 0.0
        if self._pending_reset:
            self._pending_reset = False
        else:
            x = self.streams(observation)
            z = period_inputs(x, speed, stop, self._levels)  # the estimator's own inputs
            if stop or speed <= 0.0:
                self._mean_square = None
            else:
                out.update(self._summaries(np.asarray(z, np.float64), c))
        return {**out, **self.status(observation)}

    def _summaries(self, z: np.ndarray, c: int) -> dict[str, np.ndarray]:
        """The summaries of one operating period's inputs ``z`` (blocks, 2 C)."""
        rms = channel_levels(z[:, :c])
        share = np.maximum(rms / self.full_scale, LEVEL_FLOOR_SHARE)
        level = 1.0 + np.log10(share) / -math.log10(LEVEL_FLOOR_SHARE)
        mean = np.divide(z[:, :c].mean(axis=0), rms, out=np.zeros(c), where=rms > 0.0)
        ratio = np.minimum(channel_levels(z[:, c:]), RATIO_CAP)
        square = ratio * ratio
        previous = self._mean_square
        self._mean_square = (
            square if previous is None else previous + self.alpha * (square - previous)
        )
        return {
            "level": np.clip(level, 0.0, 1.0).astype(np.float32),
            "mean": np.clip(mean, -1.0, 1.0).astype(np.float32),
            "level_ratio": ratio.astype(np.float32),
            "level_ratio_ema": np.minimum(np.sqrt(self._mean_square), RATIO_CAP).astype(np.float32),
        }


__all__ = ["LEVEL_FLOOR_SHARE", "RATIO_CAP", "SUMMARY_KEYS", "CurrentSummaryInputs"]
