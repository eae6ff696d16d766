"""The health estimator's data set: randomised robots run to failure and maintained at random
wears, recorded period by period (:class:`predictors.health.HealthDataset`).

The behaviour policy is the maintenance data set's (:class:`agents.maintenance_data.BehaviourConfig`):
per episode a share of slow periods and a true largest wear at which it maintains (above 1:
run to failure), so that every wear level, both speeds and the lives after a maintenance are
visited. Each period keeps the anti-pulse filtered currents (with the block jitter of the
channels :func:`agents.maintenance_data.jitter_channels` picks, and the commanded joint
velocity averaged per block where ``command_observation=True``), the speed setting and the maintenance status of the observation, and, as labels
only, ``info["health"]`` (per-joint wear) and ``info["obstruction"]``; the remaining useful
life label follows :func:`predictors.health.rul_labels`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.maintenance_data import BehaviourConfig, _Behaviour, jitter_channels
from agents.seeds import DATASET
from predictors.datasets.container import json_safe, package_version
from predictors.filters import (
    STUDY_FILTER_N,
    estimator_channel_names,
    estimator_inputs,
    validate_filter_n,
)
from predictors.health.dataset import JOINTS, HealthDataset, life_ids, rul_labels
from predictors.health.inputs import COMMAND_CHANNELS, command_inputs
from scara_gym.episodes import play
from scara_gym.faults.obstruction import check_obstructed_fraction, forced_obstruction

#: The environment the data set is recorded from.
DEFAULT_ENV_ID = "ScaraCurrent-v0"
#: The environment's arguments by default: randomised robots seen as the recommended agent
#: sees them, through signed dq currents with the program's commanded joint velocity.
DEFAULT_ENV_KWARGS: dict[str, Any] = {
    "randomize": True,
    "sensor_mode": "dq",
    "command_observation": True,
}
#: The recording's behaviour: the maintenance data set's, maintaining at a true largest wear
#: of 0.5 to 1.3 (above 1: run to failure), so that about a third of the lives fail.
HEALTH_BEHAVIOUR = BehaviourConfig(maintain_wear=(0.5, 1.3))


@dataclass(frozen=True)
class HealthRecording:
    """What one recording holds: ``n_episodes`` episodes from reset seed ``first_seed`` on,
    each capped at ``max_steps`` periods (None: the environment's time limit), anti-pulse
    filtered with block length ``filter_n``; ``obstructed_fraction`` of ``n_episodes`` again
    meet one reaction obstruction for certain (the environment's own are rare)."""

    n_episodes: int = 40
    first_seed: int = DATASET
    filter_n: int = STUDY_FILTER_N
    max_steps: int | None = None
    obstructed_fraction: float = 0.25
    jitter: bool = True

    def __post_init__(self) -> None:
        for name, minimum in (("n_episodes", 1), ("first_seed", 0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < minimum:
                raise ValueError(f"{name} must be an integer >= {minimum}, got {v!r}")
        if self.max_steps is not None and (
            isinstance(self.max_steps, bool)
            or not isinstance(self.max_steps, int)
            or self.max_steps < 2
        ):
            raise ValueError(f"max_steps must be None or an integer >= 2, got {self.max_steps!r}")
        validate_filter_n(self.filter_n)
        check_obstructed_fraction("obstructed_fraction", self.obstructed_fraction)
        if not isinstance(self.jitter, bool):
            raise ValueError(f"jitter must be a bool, got {self.jitter!r}")


def _obstruction_flags(info: dict[str, Any]) -> np.ndarray:
    flags = np.zeros(len(JOINTS), bool)
    ob = info.get("obstruction") or {}
    if ob.get("active") and ob.get("joint") in JOINTS:
        flags[JOINTS.index(ob["joint"])] = True
    return flags


def record_health_dataset(
    recording: HealthRecording = HealthRecording(),
    *,
    behaviour: BehaviourConfig = HEALTH_BEHAVIOUR,
    env_id: str = DEFAULT_ENV_ID,
    env_kwargs: dict[str, Any] | None = None,
    progress: bool = True,
) -> HealthDataset:
    """Record :class:`HealthRecording`'s episodes into one :class:`HealthDataset`, from the
    environment made with :data:`DEFAULT_ENV_KWARGS` updated by ``env_kwargs``."""
    import gymnasium
    from tqdm.auto import tqdm

    import scara_gym  # noqa: F401  (registers ScaraCurrent-v0)

    if not isinstance(recording, HealthRecording):
        raise ValueError(f"recording must be a HealthRecording, got {type(recording).__name__}")
    if env_kwargs is not None and not isinstance(env_kwargs, dict):
        raise ValueError(f"env_kwargs must be a dict or None, got {type(env_kwargs).__name__}")
    kwargs = {**DEFAULT_ENV_KWARGS, **(env_kwargs or {})}
    env = gymnasium.make(env_id, **kwargs)
    base = env.unwrapped
    n = recording.filter_n
    samples = int(base.samples_per_step)
    if samples % n:
        env.close()
        raise ValueError(
            f"filter_n={n} must divide the {samples} ADC samples of one period "
            "(decision_period * adc_rate)"
        )
    raw_channels = tuple(str(c) for c in base.channel_names)
    spread = jitter_channels(raw_channels, str(base.sensor_mode)) if recording.jitter else ()
    channels = estimator_channel_names(raw_channels, spread)
    command = "command_velocity" in env.observation_space.spaces
    if command:
        channels = channels + COMMAND_CHANNELS
    period = float(base.decision_period)
    limit = recording.max_steps or (env.spec.max_episode_steps if env.spec else None) or 600
    rng = np.random.default_rng(np.random.SeedSequence([recording.first_seed, 41]))
    n_obstructed = round(recording.obstructed_fraction * recording.n_episodes)
    extra = recording.first_seed + recording.n_episodes
    columns: dict[str, list] = {k: [] for k in ("x", "speed", "stop", "wear", "ob", "ep")}
    episodes_meta = []
    try:
        runs = [(recording.first_seed + k, None) for k in range(recording.n_episodes)]
        runs += [(extra + j, forced_obstruction(env, extra + j)) for j in range(n_obstructed)]
        bar = tqdm(total=len(runs) * limit, unit="step", disable=not progress, desc="recording")
        with bar:
            for index, (seed, options) in enumerate(runs):
                slow_share = rng.uniform(*behaviour.slow_share)
                maintain_at = rng.uniform(*behaviour.maintain_wear)
                behave = _Behaviour(behaviour.run_steps, slow_share, maintain_at, rng)
                steps, ended = 0, "time_limit"
                for step in play(env, behave, seed, options):
                    obs, info = step.next_obs, step.next_info
                    x = estimator_inputs(obs["currents"], n, spread)
                    if command:
                        x = np.concatenate([x, command_inputs(obs["command_velocity"], n)], 1)
                    columns["x"].append(x)
                    columns["speed"].append(float(obs["speed"][0]))
                    columns["stop"].append(float(obs["maintenance"][0]) > 0.0)
                    columns["wear"].append(np.asarray(info["health"], np.float32))
                    columns["ob"].append(_obstruction_flags(info))
                    columns["ep"].append(index)
                    steps += 1
                    bar.update(1)
                    if step.done:
                        ended = "failure" if step.terminated else "truncated"
                    elif steps >= limit:
                        break
                bar.update(limit - steps)
                episodes_meta.append(
                    {
                        "reset_seed": seed,
                        "steps": steps,
                        "end": ended,
                        "slow_share": round(float(slow_share), 4),
                        "maintain_wear": round(float(maintain_at), 4),
                        "forced_obstruction": None if options is None else options["obstruction"],
                    }
                )
    finally:
        env.close()
    episode = np.asarray(columns["ep"], np.int64)
    stop = np.asarray(columns["stop"], bool)
    speed = np.asarray(columns["speed"], np.float32)
    wear = np.stack(columns["wear"])
    meta = {
        "source": "simulator",
        "protocol": "maintenance",
        "env_id": env_id,
        "env_kwargs": json_safe(kwargs),
        "sensor_mode": str(base.sensor_mode),
        "adc_rate_hz": float(base.adc_rate),
        "raw_channel_names": list(raw_channels),
        "jitter": [raw_channels[i] for i in spread],
        "command": command,
        "recording": json_safe(recording.__dict__),
        "behaviour": json_safe(behaviour.__dict__),
        "package_version": package_version(),
        "rul_label": "(1 - wear) / wear rate at the present speed (predictors.health.rul_labels)",
        "episodes": episodes_meta,
    }
    return HealthDataset(
        x=np.stack(columns["x"]),
        speed=speed,
        stop=stop,
        wear=wear,
        rul_s=rul_labels(wear, speed, life_ids(episode, stop), period),
        obstruction=np.stack(columns["ob"]),
        episode=episode,
        channel_names=channels,
        period_s=period,
        filter_n=n,
        meta=meta,
    )


__all__ = [
    "DEFAULT_ENV_ID",
    "DEFAULT_ENV_KWARGS",
    "HEALTH_BEHAVIOUR",
    "HealthRecording",
    "record_health_dataset",
]
