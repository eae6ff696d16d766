"""The study's data protocol, recorded from the simulator.

Six states S1-S6 = {no reaction force, reaction force on J2, on J4} x {V = 3 %, V = 6 %};
per state the raw ADC currents (240 Hz) pass the anti-pulse filter (N = 12) to 20 Hz, and
10,000 filtered samples are kept, split chronologically 8,000 train / 2,000 test.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence

import numpy as np

from predictors.datasets.container import (
    CurrentDataset,
    chronological_split,
    json_safe,
    package_version,
)
from predictors.filters import STUDY_FILTER_N, anti_pulse_average, validate_filter_n
from predictors.limits import MAX_SAMPLES_PER_STATE

#: The scenario names of ``ScaraCurrent-v0`` that make the study's six states, in label order.
STUDY_SCENARIOS: tuple[str, ...] = ("S1", "S2", "S3", "S4", "S5", "S6")
#: The environment the protocol records from.
DEFAULT_ENV_ID = "ScaraCurrent-v0"
#: Action 0 of ``ScaraCurrent-v0``: run at the scenario's speed.
RUN_ACTION = 0
#: An episode that yields no filtered sample this many times in a row means a broken setup.
_MAX_EMPTY_EPISODES = 20
#: What the recording reads from ``env.unwrapped`` (ScaraCurrent-v0 reports all three).
_ENV_FACTS = ("adc_rate", "decision_period", "channel_names")


def episode_seed(seed: int, state_index: int, episode: int) -> int:
    """The reset seed of one episode: independent streams per (seed, state, episode)."""
    return int(np.random.SeedSequence([seed, state_index, episode]).generate_state(1)[0])


def _run(obs: dict, info: dict) -> int:
    """The protocol's policy: always run at the scenario's speed."""
    return RUN_ACTION


def _make_env(env_id: str, env_kwargs: dict | None):
    import gymnasium

    try:
        import scara_gym  # noqa: F401  (registers ScaraCurrent-v0; its loop plays the episodes)
    except ImportError as err:
        raise RuntimeError(f"the simulator scara_gym cannot be imported: {err}") from err
    if env_id not in gymnasium.registry:
        raise ValueError(f"env_id {env_id!r} is not a registered Gymnasium environment")
    kwargs = {"sensor_mode": "rms", **(env_kwargs or {})}
    try:
        env = gymnasium.make(env_id, **kwargs)
    except TypeError as err:
        reason = str(err).split(" was raised from the environment creator")[0]
        raise ValueError(
            f"env_id {env_id!r} does not take the arguments {kwargs!r} ({reason}); the study "
            "protocol records from ScaraCurrent-v0 or an environment with its arguments"
        ) from err
    _check_current_env(env, env_id)
    return env, kwargs


def _check_current_env(env, env_id: str) -> None:
    """Refuse (closing it) an environment that lacks what the recording reads: the facts of
    :data:`_ENV_FACTS` and a Dict observation with ``"currents"``."""
    missing = [a for a in _ENV_FACTS if not hasattr(env.unwrapped, a)]
    space = env.observation_space
    if not missing and hasattr(space, "spaces") and "currents" in space.spaces:
        return
    env.close()
    lacks = f"it reports no {missing}" if missing else "its observation has no 'currents'"
    raise ValueError(
        f"env_id {env_id!r} is not a ScaraCurrent-v0 environment ({type(env.unwrapped).__name__}"
        f"): {lacks}; the study protocol records from ScaraCurrent-v0"
    )


def _env_facts(env) -> tuple[float, float, tuple[str, ...]]:
    base = env.unwrapped
    adc_rate = float(base.adc_rate)
    decision_period = float(base.decision_period)
    channels = tuple(str(c) for c in base.channel_names)
    if not (adc_rate > 0 and decision_period > 0 and channels):
        raise RuntimeError(
            f"environment reports adc_rate={adc_rate}, decision_period={decision_period}, "
            f"channel_names={channels}: expected positive rates and at least one channel"
        )
    return adc_rate, decision_period, channels


def _currents(obs: dict, n_channels: int) -> np.ndarray:
    cur = np.asarray(obs["currents"], dtype=np.float32)
    if cur.ndim != 2 or cur.shape[1] != n_channels:
        raise RuntimeError(
            f"obs['currents'] has shape {cur.shape}; expected (samples, {n_channels})"
        )
    return cur


def _check_seed(seed: object) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    return int(seed)


def record_study_dataset(
    seed: int = 0,
    samples_per_state: int = 10_000,
    filter_n: int = STUDY_FILTER_N,
    env_kwargs: dict | None = None,
    progress: bool = True,
    *,
    env_id: str = DEFAULT_ENV_ID,
    scenarios: Sequence[str] = STUDY_SCENARIOS,
    test_fraction: float = 0.2,
) -> CurrentDataset:
    """Record the study's states from the simulator into one filtered, labelled, split data set.

    Each state is its own recording (a new segment; an episode that ends early continues on
    a fresh reset with the next seed, as a new segment). Samples are filtered per segment,
    so no filter block spans a reset. ``t`` is the time at which each filtered sample is
    complete (the end of its block) on one clock running through the whole recording.
    ``samples_per_state`` is at most :data:`~predictors.limits.MAX_SAMPLES_PER_STATE`, and
    ``env_id`` must name a ScaraCurrent-v0-like environment (ValueError otherwise, before any
    recording).
    """
    seed = _check_seed(seed)
    if (
        isinstance(samples_per_state, bool)
        or not isinstance(samples_per_state, (int, np.integer))
        or not 1 <= samples_per_state <= MAX_SAMPLES_PER_STATE
    ):
        raise ValueError(
            f"samples_per_state must be an integer in 1..{MAX_SAMPLES_PER_STATE:,}, "
            f"got {samples_per_state!r}"
        )
    samples_per_state = int(samples_per_state)
    filter_n = validate_filter_n(filter_n)
    scenarios = tuple(str(s) for s in scenarios)
    if not scenarios or len(set(scenarios)) != len(scenarios):
        raise ValueError(f"scenarios must be distinct names, at least one, got {scenarios!r}")
    if env_kwargs is not None and not isinstance(env_kwargs, dict):
        raise ValueError(f"env_kwargs must be a dict or None, got {type(env_kwargs).__name__}")
    chronological_split(np.zeros(1), test_fraction)  # validates test_fraction before recording

    from tqdm.auto import tqdm

    env, kwargs = _make_env(env_id, env_kwargs)
    from scara_gym.episodes import play  # predictors.datasets loads without the simulator

    try:
        adc_rate, decision_period, channels = _env_facts(env)
        step_raw = max(1, round(decision_period * adc_rate))
        steps_per_state = math.ceil(samples_per_state * filter_n / step_raw)
        out_rate = adc_rate / filter_n
        xs, ys, ts, segs, segments_meta = [], [], [], [], []
        states_seen: dict[str, list[str]] = {}
        mismatch_steps = 0
        clock = 0.0
        bar = tqdm(
            total=steps_per_state * len(scenarios),
            unit="step",
            disable=not progress,
            desc="recording study states",
        )
        with bar:
            for k, scenario in enumerate(scenarios):
                bar.set_postfix(state=scenario)
                collected, episode, empty_in_a_row = 0, 0, 0
                seen = states_seen.setdefault(scenario, [])
                while collected < samples_per_state:
                    s = episode_seed(seed, k, episode)
                    chunks, n_raw, ended = [], 0, None
                    for step in play(env, _run, s, {"scenario": scenario}):
                        cur = _currents(step.next_obs, len(channels))
                        chunks.append(cur)
                        n_raw += cur.shape[0]
                        bar.update(1)
                        state = str(step.next_info.get("state", scenario))
                        if state not in seen:
                            seen.append(state)
                        if state != scenario:
                            mismatch_steps += 1
                        if collected + n_raw // filter_n >= samples_per_state:
                            break
                        if step.done:
                            ended = "terminated" if step.terminated else "truncated"
                    take = 0
                    if n_raw >= filter_n:
                        filtered = anti_pulse_average(np.concatenate(chunks), filter_n)
                        take = min(filtered.shape[0], samples_per_state - collected)
                    if take:
                        seg_id = len(segments_meta)
                        xs.append(filtered[:take])
                        ys.append(np.full(take, k, dtype=np.int64))
                        ts.append(clock + np.arange(1, take + 1) * (filter_n / adc_rate))
                        segs.append(np.full(take, seg_id, dtype=np.int64))
                        clock += take * filter_n / adc_rate + decision_period
                        segments_meta.append(
                            {
                                "segment": seg_id,
                                "state": scenario,
                                "reset_seed": s,
                                "samples": take,
                                "episode_end": ended,
                            }
                        )
                        collected += take
                        empty_in_a_row = 0
                    else:
                        empty_in_a_row += 1
                        if empty_in_a_row >= _MAX_EMPTY_EPISODES:
                            raise RuntimeError(
                                f"{_MAX_EMPTY_EPISODES} episodes of {scenario} in a row ended "
                                f"before one filter block of {filter_n} samples"
                            )
                    episode += 1
    finally:
        env.close()

    if mismatch_steps:
        warnings.warn(
            f"{mismatch_steps} steps reported info['state'] different from their scenario; "
            "samples are labelled by scenario (see meta['states_reported'])",
            stacklevel=2,
        )
    y = np.concatenate(ys)
    meta = {
        "source": "simulator",
        "protocol": "study",
        "env_id": env_id,
        "env_kwargs": json_safe(kwargs),
        "env_config": {
            "adc_rate_hz": adc_rate,
            "decision_period_s": decision_period,
            "sensor_mode": kwargs.get("sensor_mode"),
            "spec_kwargs": json_safe(dict(getattr(env.spec, "kwargs", {}) or {})),
        },
        "seed": seed,
        "package_version": package_version(),
        "raw_sample_rate_hz": adc_rate,
        "sample_rate_hz": out_rate,
        "filter": {"name": "anti_pulse_average", "n": filter_n},
        "samples_per_state": samples_per_state,
        "test_fraction": test_fraction,
        "split_rule": "chronological within each state",
        "scenarios": list(scenarios),
        "states_reported": states_seen,
        "state_mismatch_steps": mismatch_steps,
        "segments": segments_meta,
        "channel_names": list(channels),
        "label_names": list(scenarios),
        "dropped_rows": 0,
    }
    return CurrentDataset(
        x=np.concatenate(xs),
        y=y,
        t=np.concatenate(ts),
        segment=np.concatenate(segs),
        split=chronological_split(y, test_fraction),
        channel_names=channels,
        label_names=scenarios,
        sample_rate_hz=out_rate,
        meta=meta,
    )


def record_raw_currents(
    scenario: str = "S1",
    n_steps: int = 5,
    seed: int = 0,
    env_kwargs: dict | None = None,
    *,
    env_id: str = DEFAULT_ENV_ID,
) -> tuple[np.ndarray, float, tuple[str, ...]]:
    """Raw ADC samples (T, C) of one scenario, unfiltered, with the ADC rate [Hz] and channels.

    For showing what the filter removes (the study's Fig. 4); recording stops early if the
    episode ends.
    """
    seed = _check_seed(seed)
    if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
        raise ValueError(f"n_steps must be an integer >= 1, got {n_steps!r}")
    env, _ = _make_env(env_id, env_kwargs)
    from scara_gym.episodes import play  # predictors.datasets loads without the simulator

    try:
        adc_rate, _, channels = _env_facts(env)
        chunks = []
        for step in play(env, _run, seed, {"scenario": str(scenario)}):
            chunks.append(_currents(step.next_obs, len(channels)))
            if len(chunks) >= n_steps:
                break
    finally:
        env.close()
    return np.concatenate(chunks), adc_rate, channels
