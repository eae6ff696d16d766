"""The maintenance problem's labels and data set: wear bands and obstructions of randomised robots.

The study's estimator classifies motion states; the maintenance agent needs one that tells a
robot's *condition* from its currents. Its labels come from the environment's ground truth
(``info``), which only the recorder reads:

* ``critical``: the largest joint wear ``max(info["health"])`` is at least
  :attr:`WearBands.critical`, obstructed or not: a strong obstruction wears a joint out within
  a minute, and a label that named the obstruction then would hide the wear that calls for
  maintenance;
* ``obstructed_J1`` .. ``obstructed_J4``: otherwise, an obstruction (reaction force or contact)
  is active this period, on that joint (``info["obstruction"]["joint"]``): where the current
  rises tells an obstruction from wear, and which joint to look at;
* otherwise a band of the largest joint wear: ``healthy`` below :attr:`WearBands.worn`,
  ``worn`` above.

The recording drives randomised robots (``randomize=True``: payload, friction, motor
constants, sensor errors) with a heuristic behaviour policy that reads the true wear, so that
every band is visited: per episode it draws a share of slow periods and a wear at which it
maintains (above 1: run to failure), from a stream of its own seeded by its reset seed, so
that episodes can be recorded in any order and on any executor. Raw ADC samples pass the anti-pulse filter per step; each
filtered sample carries its step's label. Whole episodes are split chronologically (the last
``test_fraction`` of the episodes are the test part: robots never seen in training).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.executors import Executor
from agents.seeds import DATASET
from predictors.datasets.container import CurrentDataset, json_safe, package_version
from predictors.filters import (
    STUDY_FILTER_N,
    estimator_channel_names,
    estimator_inputs,
    validate_filter_n,
)
from predictors.reference import ReferenceLevels, self_calibrate
from scara_gym.envs.maintenance import ACTION_MAINTAIN, ACTION_NOMINAL, ACTION_SLOW
from scara_gym.episodes import play
from scara_gym.faults.obstruction import (
    JOINT_NAMES,
    check_obstructed_fraction,
    forced_obstruction,
)

#: The joints an obstruction label names, in label order.
OBSTRUCTION_JOINTS: tuple[str, ...] = JOINT_NAMES
#: Label names of the maintenance estimator, in output order: the wear bands, then an
#: obstruction per joint.
MAINTENANCE_LABELS: tuple[str, ...] = ("healthy", "worn", "critical") + tuple(
    f"obstructed_{joint}" for joint in OBSTRUCTION_JOINTS
)
#: The environment the data set is recorded from.
DEFAULT_ENV_ID = "ScaraCurrent-v0"
#: The first reset seed of the recording: the estimator's data set block of :mod:`agents.seeds`.
DEFAULT_FIRST_SEED = DATASET


@dataclass(frozen=True)
class WearBands:
    """Largest-joint wear (dimensionless, 0 new .. 1 failed) where the bands start."""

    worn: float = 0.3
    critical: float = 0.7

    def __post_init__(self) -> None:
        if not 0.0 < self.worn < self.critical < 1.0:
            raise ValueError(
                f"wear bands must satisfy 0 < worn < critical < 1, got worn={self.worn}, "
                f"critical={self.critical}"
            )


def maintenance_label(info: dict[str, Any], bands: WearBands = WearBands()) -> int:
    """The label index (into :data:`MAINTENANCE_LABELS`) of one step's ``info``: critical wear
    first, then an active obstruction, then the lower wear bands."""
    health = info.get("health")
    if health is None:
        raise ValueError("info must hold 'health' (per-joint wear) to label a step")
    wear = float(np.max(health))
    if wear >= bands.critical:
        return MAINTENANCE_LABELS.index("critical")
    obstruction = info.get("obstruction") or {}
    if obstruction.get("active"):
        joint = obstruction.get("joint")
        if joint not in OBSTRUCTION_JOINTS:
            raise ValueError(
                f"an active obstruction's info must name its joint, one of {OBSTRUCTION_JOINTS}, "
                f"got {joint!r}"
            )
        return MAINTENANCE_LABELS.index(f"obstructed_{joint}")
    if wear >= bands.worn:
        return MAINTENANCE_LABELS.index("worn")
    return MAINTENANCE_LABELS.index("healthy")


@dataclass(frozen=True)
class BehaviourConfig:
    """The recording's behaviour policy, drawn per episode.

    ``slow_share``: range of the share of periods run slow (switched in runs of
    ``run_steps`` periods); ``maintain_wear``: range of the true largest wear at which the policy
    maintains (values above 1 never trigger: run to failure).
    """

    slow_share: tuple[float, float] = (0.0, 0.5)
    run_steps: int = 20
    maintain_wear: tuple[float, float] = (0.75, 1.15)

    def __post_init__(self) -> None:
        lo, hi = self.slow_share
        if not 0.0 <= lo <= hi <= 1.0:
            raise ValueError(
                f"slow_share must satisfy 0 <= low <= high <= 1, got {self.slow_share}"
            )
        if (
            isinstance(self.run_steps, bool)
            or not isinstance(self.run_steps, int)
            or (self.run_steps < 1)
        ):
            raise ValueError(f"run_steps must be an integer >= 1, got {self.run_steps!r}")
        lo, hi = self.maintain_wear
        if not 0.0 < lo <= hi:
            raise ValueError(
                f"maintain_wear must satisfy 0 < low <= high, got {self.maintain_wear}"
            )


def check_int(name: str, value: object, minimum: int) -> int:
    """``value`` as an int, checked to be an integer >= ``minimum`` (``name`` in the error)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def jitter_channels(channel_names: tuple[str, ...], sensor_mode: str) -> tuple[int, ...]:
    """The channels whose jitter a bearing's torque ripple drives: in the ``"dq"`` mode the
    q currents (the d current carries no torque and is held at 0), else every channel."""
    if sensor_mode == "dq":
        return tuple(i for i, c in enumerate(channel_names) if c.endswith("_q"))
    return tuple(range(len(channel_names)))


def _period_inputs(
    obs: dict[str, np.ndarray],
    filter_n: int,
    levels: ReferenceLevels | None,
    jitter: tuple[int, ...],
) -> np.ndarray:
    """One period's filtered samples (and their jitter), self-calibrated when ``levels`` is
    given (as :class:`predictors.wrappers.EstimatorObservation` does)."""
    x = estimator_inputs(obs["currents"], filter_n, jitter)
    if levels is None:
        return x
    return self_calibrate(x, float(obs["speed"][0]), float(obs["maintenance"][0]), levels)


class _Behaviour:
    """The recording's behaviour policy in one episode: runs slow in runs of ``run_steps``
    periods, each slow with probability ``slow_share``, and maintains once the true largest
    wear reaches ``maintain_at`` (unless the robot is already stopped)."""

    def __init__(
        self, run_steps: int, slow_share: float, maintain_at: float, rng: np.random.Generator
    ) -> None:
        self.run_steps, self.slow_share, self.maintain_at = run_steps, slow_share, maintain_at
        self.rng = rng
        self.steps = 0
        self.slow = False

    def __call__(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> int:
        if self.steps % self.run_steps == 0:
            self.slow = bool(self.rng.random() < self.slow_share)
        self.steps += 1
        in_stop = float(obs["maintenance"][0]) > 0.0
        if not in_stop and float(np.max(info["health"])) >= self.maintain_at:
            return ACTION_MAINTAIN
        return ACTION_SLOW if self.slow else ACTION_NOMINAL


#: Draws of the behaviour policy's stream of one episode: its reset seed, then this.
BEHAVIOUR_STREAM = 7


@dataclass(frozen=True)
class _RunSettings:
    """What every recorded episode shares (sent to the worker that records it)."""

    env_id: str
    env_kwargs: dict[str, Any]
    limit: int
    filter_n: int
    reference_steps: int | None
    jitter: tuple[int, ...]
    bands: WearBands
    behaviour: BehaviourConfig


_ENVS: dict[str, Any] = {}


def _record_run(
    settings: _RunSettings, seed: int, options: dict[str, Any] | None
) -> dict[str, Any]:
    """One episode of the behaviour policy: its filtered samples, its labels per period, its
    length and end, and the behaviour drawn for it (from the stream of its ``seed``)."""
    import json

    import gymnasium

    import scara_gym  # noqa: F401  (registers ScaraCurrent-v0)

    key = json.dumps([settings.env_id, settings.env_kwargs], sort_keys=True, default=str)
    if key not in _ENVS:
        _ENVS[key] = gymnasium.make(settings.env_id, **settings.env_kwargs)
    env = _ENVS[key]
    b = settings.behaviour
    rng = np.random.default_rng(np.random.SeedSequence([seed, BEHAVIOUR_STREAM]))
    slow_share = float(rng.uniform(*b.slow_share))
    maintain_at = float(rng.uniform(*b.maintain_wear))
    levels = ReferenceLevels(settings.reference_steps) if settings.reference_steps else None
    behave = _Behaviour(b.run_steps, slow_share, maintain_at, rng)
    steps, ended = 0, "time_limit"
    labels: list[int] = []
    chunks: list[np.ndarray] = []
    n, spread = settings.filter_n, settings.jitter
    for step in play(env, behave, seed, options):
        if steps == 0:
            _period_inputs(step.obs, n, levels, spread)  # as the wrappers do
        chunks.append(_period_inputs(step.next_obs, n, levels, spread))
        labels.append(maintenance_label(step.next_info, settings.bands))
        steps += 1
        if step.done:
            ended = "failure" if step.terminated else "truncated"
        elif steps >= settings.limit:
            break
    return {
        "x": np.concatenate(chunks),
        "labels": np.asarray(labels, dtype=np.int64),
        "steps": steps,
        "end": ended,
        "slow_share": slow_share,
        "maintain_wear": maintain_at,
    }


def _record_runs(
    settings: _RunSettings,
    runs: list[tuple[int, dict[str, Any] | None, bool]],
    executor: Executor | None,
    progress: bool,
) -> list[dict[str, Any]]:
    """Every run of ``runs`` (seed, reset options, test part) recorded, in their order."""
    from tqdm.auto import tqdm

    from agents.executors import LocalExecutor, current

    runner = executor or current() or LocalExecutor(1)
    calls = [(settings, seed, options) for seed, options, _ in runs]
    recorded: list[dict[str, Any] | None] = [None] * len(runs)
    bar = tqdm(
        total=len(runs) * settings.limit,
        unit="step",
        disable=not progress,
        desc="recording maintenance data",
    )
    with bar:
        for i, run in runner.run(_record_run, calls):
            recorded[i] = run
            bar.update(settings.limit)
    return recorded


def record_maintenance_dataset(
    n_episodes: int = 40,
    *,
    first_seed: int = DEFAULT_FIRST_SEED,
    filter_n: int = STUDY_FILTER_N,
    max_steps: int | None = None,
    segment_steps: int = 100,
    test_fraction: float = 0.2,
    bands: WearBands = WearBands(),
    behaviour: BehaviourConfig = BehaviourConfig(),
    env_id: str = DEFAULT_ENV_ID,
    env_kwargs: dict[str, Any] | None = None,
    reference_steps: int | None = None,
    jitter: bool = False,
    obstructed_fraction: float = 0.0,
    progress: bool = True,
    executor: Executor | None = None,
) -> CurrentDataset:
    """Record ``n_episodes`` episodes (reset seeds ``first_seed``, ``first_seed + 1``, ...) of
    randomised robots into one filtered, labelled :class:`CurrentDataset`.

    ``obstructed_fraction`` (in [0, 1]) adds that share of ``n_episodes`` again (rounded),
    each meeting one reaction obstruction for certain
    (:func:`scara_gym.faults.obstruction.forced_obstruction`; seeds right after the ordinary
    ones): the environment puts one in about a third of its episodes, and a strong one on the
    wrist, which wears it out within a minute, in about one in ten, too few for the estimator
    to learn the obstruction states and the critical wear they cause. They are split as the
    ordinary episodes are, and each part keeps its ordinary episodes first.

    ``max_steps`` caps an episode (default: the environment's time limit); ``segment_steps``
    cuts each episode into segments of that many periods, so that the training's validation
    tails (the last part of every segment) span all wear levels. A segment must keep enough
    windows for a validation tail after ``max_windows`` subsampling: the training leaves a gap
    of ``window - 1`` (subsampled) windows before it. Labels follow :func:`maintenance_label`.
    ``reference_steps`` (None: absolute currents [A]) self-calibrates the samples
    (:func:`predictors.reference.self_calibrate`): each channel over its level in the first
    that many periods after the last maintenance, so that the estimator learns wear as a
    change of the robot's own level rather than a level that payload and friction also move.
    ``jitter`` adds the sample-to-sample change within the filter's blocks of the channels
    :func:`jitter_channels` picks (:func:`predictors.filters.block_jitter`, channels
    ``<name>_jitter``): the ripple a worn bearing puts on the current, which the average
    removes.

    The episodes run on ``executor`` (else the one :func:`agents.executors.active` set, else
    one after another in this process); each draws its behaviour from its own stream, seeded by
    its reset seed, so the data set is the same on any executor.
    """
    n_episodes = check_int("n_episodes", n_episodes, 2)
    first_seed = check_int("first_seed", first_seed, 0)
    filter_n = validate_filter_n(filter_n)
    segment_steps = check_int("segment_steps", segment_steps, 1)
    if max_steps is not None:
        max_steps = check_int("max_steps", max_steps, 1)
    if reference_steps is not None:
        reference_steps = check_int("reference_steps", reference_steps, 1)
    if not (isinstance(test_fraction, (int, float)) and 0.0 < float(test_fraction) < 1.0):
        raise ValueError(f"test_fraction must be in (0, 1), got {test_fraction!r}")
    n_test = max(1, int(round(n_episodes * float(test_fraction))))
    if n_test >= n_episodes:
        raise ValueError(
            f"test_fraction={test_fraction} leaves no training episode of {n_episodes}"
        )
    if not isinstance(jitter, bool):
        raise ValueError(f"jitter must be a bool, got {jitter!r}")
    obstructed_fraction = check_obstructed_fraction("obstructed_fraction", obstructed_fraction)
    n_obstructed = round(obstructed_fraction * n_episodes)
    n_obstructed_test = round(n_obstructed * n_test / n_episodes)
    if env_kwargs is not None and not isinstance(env_kwargs, dict):
        raise ValueError(f"env_kwargs must be a dict or None, got {type(env_kwargs).__name__}")

    import gymnasium

    import scara_gym  # noqa: F401  (registers ScaraCurrent-v0)

    kwargs = {"randomize": True, **(env_kwargs or {})}
    env = gymnasium.make(env_id, **kwargs)
    base = env.unwrapped
    adc_rate, period = float(base.adc_rate), float(base.decision_period)
    samples = int(base.samples_per_step)
    if samples % filter_n:
        env.close()
        raise ValueError(
            f"filter_n={filter_n} must divide the {samples} ADC samples of one period "
            f"(decision_period * adc_rate) so that no filter block spans two periods"
        )
    per_step = samples // filter_n
    raw_channels = tuple(str(c) for c in base.channel_names)
    spread = jitter_channels(raw_channels, str(base.sensor_mode)) if jitter else ()
    channels = estimator_channel_names(raw_channels, spread)
    limit = max_steps or (env.spec.max_episode_steps if env.spec else None) or 600
    try:
        # (seed, reset options, test part): per part the ordinary episodes, then the obstructed
        ordinary = [(first_seed + k, None, k >= n_episodes - n_test) for k in range(n_episodes)]
        extra = first_seed + n_episodes
        obstructed = [
            (extra + j, forced_obstruction(env, extra + j), j >= n_obstructed - n_obstructed_test)
            for j in range(n_obstructed)
        ]
    finally:
        env.close()
    runs = sorted(ordinary + obstructed, key=lambda run: run[2])  # stable: train first
    settings = _RunSettings(
        env_id, kwargs, limit, filter_n, reference_steps, spread, bands, behaviour
    )
    recorded = _record_runs(settings, runs, executor, progress)
    xs, ys, ts, segs, splits, episodes_meta = [], [], [], [], [], []
    seg_id, clock = 0, 0.0
    for (seed, options, is_test), run in zip(runs, recorded, strict=True):
        x, steps = run["x"], run["steps"]
        y = np.repeat(run["labels"], per_step)
        t = clock + np.arange(1, x.shape[0] + 1) * (filter_n / adc_rate)
        seg = seg_id + np.repeat(np.arange(steps) // segment_steps, per_step)
        seg_id = int(seg[-1]) + 1
        clock = float(t[-1]) + period
        xs.append(x)
        ys.append(y)
        ts.append(t)
        segs.append(seg)
        splits.append(np.full(x.shape[0], int(is_test), np.uint8))
        episodes_meta.append(
            {
                "reset_seed": seed,
                "steps": steps,
                "end": run["end"],
                "slow_share": round(run["slow_share"], 4),
                "maintain_wear": round(run["maintain_wear"], 4),
                "split": "test" if is_test else "train",
                "forced_obstruction": None if options is None else options["obstruction"],
            }
        )

    meta = {
        "source": "simulator",
        "protocol": "maintenance",
        "env_id": env_id,
        "env_kwargs": json_safe(kwargs),
        "env_config": {
            "adc_rate_hz": adc_rate,
            "decision_period_s": period,
            "sensor_mode": str(base.sensor_mode),
        },
        "first_seed": first_seed,
        "package_version": package_version(),
        "raw_sample_rate_hz": adc_rate,
        "sample_rate_hz": adc_rate / filter_n,
        "filter": {
            "name": "anti_pulse_average",
            "n": filter_n,
            "jitter": [raw_channels[i] for i in spread],
        },
        "self_calibration": (
            None if reference_steps is None else {"reference_steps": reference_steps}
        ),
        "wear_bands": {"worn": bands.worn, "critical": bands.critical},
        "behaviour": json_safe(behaviour.__dict__),
        "behaviour_stream": f"per episode: SeedSequence([reset_seed, {BEHAVIOUR_STREAM}])",
        "test_fraction": float(test_fraction),
        "obstructed_fraction": obstructed_fraction,
        "split_rule": "whole episodes, chronological: the last episodes are the test part",
        "episodes": episodes_meta,
        "channel_names": list(channels),
        "label_names": list(MAINTENANCE_LABELS),
        "dropped_rows": 0,
    }
    return CurrentDataset(
        x=np.concatenate(xs),
        y=np.concatenate(ys),
        t=np.concatenate(ts),
        segment=np.concatenate(segs),
        split=np.concatenate(splits),
        channel_names=channels,
        label_names=MAINTENANCE_LABELS,
        sample_rate_hz=adc_rate / filter_n,
        meta=meta,
    )


__all__ = [
    "MAINTENANCE_LABELS",
    "OBSTRUCTION_JOINTS",
    "BehaviourConfig",
    "WearBands",
    "check_int",
    "jitter_channels",
    "maintenance_label",
    "record_maintenance_dataset",
]
