"""A behaviour-cloning warm start for the RL agents: a teacher that reads the true wear labels
the agent's own observations, the policy learns them, then RL takes over.

PPO from scratch spends most of a small budget first unlearning a maintenance every third
period and then discovering, through rare failures, when to maintain. The warm start
(``[pretrain]`` in the config, ``teacher = "oracle"``) supplies that knowledge the way the
estimator gets its labels: from ground truth at training time only.

* Behaviour: runs that maintain when the largest true wear reaches ``threshold`` plus an
  overshoot drawn per maintenance cycle from ``overshoot`` (some cycles run to failure), so
  worn and failing robots are visited. With ``obstructed_fraction``, extra runs each meet a
  reaction obstruction drawn from the environment's own distributions, with certainty
  (:func:`scara_gym.faults.obstruction.forced_obstruction`): a strong one on the wrist (28 %
  of its rated torque or more), which can wear it out within a minute, comes in about one
  episode in ten (38 of 400 randomised episodes), too few among a few dozen runs for the
  policy (or the wear read-out's trees) to learn from, yet it decides whether the robot
  fails.
* Labels: the teacher's action in every visited state: maintain when the largest true wear is
  at least ``threshold`` or a sensor channel has dropped out (a joint that cannot be seen; the
  features read it as worn out, :data:`agents.engineered_features.UNSEEN_WEAR`), unless the robot is
  stopped; else run at nominal speed. With ``lead_periods``, also where a joint's wear, rising
  as fast as over the last periods, would reach failure within that many periods
  (:func:`failing_soon`): an obstruction that wears the wrist out in seconds is due for a
  maintenance (which clears it) before the wear itself reaches ``threshold``, and the
  estimator's obstruction states can see it coming. With ``obstruction_lead`` an obstructed
  joint's look-ahead reaches to the obstruction's end (:func:`obstruction_periods`): the
  labels say "maintain" as soon as the joint's wear rate shows that the obstruction would
  wear it out before it ends, periods earlier than ``lead_periods`` alone. Once the read-out
  is fitted, the labels also say "maintain" wherever the features cannot see a joint
  (:func:`relabel_unseen`): its channel reads dead, or its reference lies above the class's
  (:func:`agents.feature_calibration.fit_reference_bound`), which an obstruction through the
  reference periods causes.
* Lead time: where the environment has one (``MaintenanceConfig.lead_time_s`` > 0), the labels
  and the behaviour are those of the lead-aware oracle
  (:meth:`agents.baselines.Oracle.for_env`): "maintain" calls the technician when the wear
  projected to the arrival reaches ``threshold`` (or the rules above say so, while no call is
  pending), and while the call is pending the label is "slow" wherever the nominal speed would
  not carry the worn joint to the arrival; the behaviour is the same oracle at the drawn
  overshooting threshold.
* Calibration: with the runs' true wear, :func:`agents.feature_calibration.fit_peak_sensitivity`
  measures how far each joint's peak ratio rises per unit of wear on robots of the class; the
  agent's features then carry a wear index (:func:`agents.engineered_features.wear_index`) that
  one threshold reads for all joints. Where the features ask for it (``readout_quantiles``),
  :func:`agents.wear_readout.fit_wear_readout` fits boosted trees that read each joint's wear
  from its own features, which the agent then sees as ``fitted_wear``.
* Learning: cross-entropy of the policy on the labels, classes weighted by their frequency to
  the power ``-class_weight_power`` (0: unweighted, the policy maintains once it is more than
  half sure; 1: inverse frequency, it maintains on the slightest doubt; 0.5 between), and a
  regression of the value function on the runs' discounted returns, so that the first RL
  updates start from sensible advantages.
* Sharpening: ``sharpen`` > 1 multiplies the cloned policy's action logits (the action head's
  weights and bias), so the deterministic actions stay the clone's while the stochastic
  policy that RL samples from acts like them. An unsharpened clone is unsure of its rare
  actions: sampled, it calls maintenance at random in a few per cent of ordinary periods,
  and RL then learns from episodes that the deterministic agent never plays.

The agent itself still acts from its observations alone (currents, estimator outputs); the
teacher reads ``info`` only while the training data are collected.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from agents.baselines import Oracle
from scara_gym.envs.maintenance import ACTION_MAINTAIN, ACTION_NOMINAL
from scara_gym.episodes import play
from scara_gym.faults.obstruction import (
    check_obstructed_fraction,
    forced_obstruction,
    joint_index,
)

TEACHERS = ("none", "oracle")
#: The longest ``lead_periods`` [periods] of :class:`PretrainConfig`.
MAX_LEAD = 1000.0
#: The most teacher runs of one warm start (ordinary and obstructed): the training seed block's
#: sub-block of a run, less the 500 seeds before the teacher's.
MAX_EPISODES = 500
#: The largest ``sharpen`` of :class:`PretrainConfig`: beyond it the policy is nearly
#: deterministic and RL's gradients through its probabilities vanish.
MAX_SHARPEN = 20.0
#: The periods over which :func:`collect` averages a joint's wear rise for :func:`failing_soon`.
RATE_PERIODS = 3


@dataclass(frozen=True)
class PretrainConfig:
    """Settings of the warm start (``threshold`` is a wear in (0, 1]; ``overshoot`` its range
    above it; counts are episodes and epochs; ``learning_rate`` per step; ``lead_periods`` a
    number of decision periods, 0: no look-ahead, see :func:`failing_soon`;
    ``obstructed_fraction`` the extra obstructed runs per ordinary one, in [0, 1]: 0.5 adds 15
    to 30 episodes, see :attr:`obstructed_episodes`; ``obstruction_lead``: an obstructed
    joint's look-ahead reaches to the obstruction's end, see :func:`obstruction_periods`;
    ``sharpen``: the factor in [1, MAX_SHARPEN] on the clone's action logits, 1: as fitted)."""

    teacher: str = "none"
    threshold: float = 0.6
    overshoot: tuple[float, float] = (0.25, 0.45)
    episodes: int = 12
    epochs: int = 40
    batch_size: int = 256
    learning_rate: float = 1e-3
    value_weight: float = 0.5
    class_weight_power: float = 0.5
    lead_periods: float = 0.0
    obstructed_fraction: float = 0.0
    obstruction_lead: bool = False
    sharpen: float = 1.0

    def __post_init__(self) -> None:
        if self.teacher not in TEACHERS:
            raise ValueError(f"pretrain teacher must be one of {TEACHERS}, got {self.teacher!r}")
        if not 0.0 < self.threshold <= 1.0:
            raise ValueError(f"pretrain threshold must lie in (0, 1] (wear), got {self.threshold}")
        lo, hi = tuple(self.overshoot)
        if not 0.0 <= lo <= hi:
            raise ValueError(
                f"pretrain overshoot must satisfy 0 <= low <= high, got {self.overshoot}"
            )
        object.__setattr__(self, "overshoot", (float(lo), float(hi)))
        for name, hi in (("episodes", MAX_EPISODES), ("epochs", 10_000), ("batch_size", 1 << 20)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= hi:
                raise ValueError(f"pretrain {name} must be an integer in 1..{hi}, got {v!r}")
        if not 0.0 < self.learning_rate <= 1.0:
            raise ValueError(f"pretrain learning_rate must be in (0, 1], got {self.learning_rate}")
        if not 0.0 <= self.class_weight_power <= 1.0:
            raise ValueError(
                f"pretrain class_weight_power must lie in [0, 1], got {self.class_weight_power}"
            )
        if not self.value_weight >= 0.0:
            raise ValueError(f"pretrain value_weight must be >= 0, got {self.value_weight}")
        v = self.lead_periods
        if isinstance(v, bool) or not isinstance(v, int | float) or not 0.0 <= v <= MAX_LEAD:
            raise ValueError(
                f"pretrain lead_periods must be a number in [0, {MAX_LEAD:g}] (periods), got {v!r}"
            )
        object.__setattr__(self, "lead_periods", float(v))
        v = self.sharpen
        if isinstance(v, bool) or not isinstance(v, int | float) or not 1.0 <= v <= MAX_SHARPEN:
            raise ValueError(
                f"pretrain sharpen must be a number in [1, {MAX_SHARPEN:g}] (a factor on the "
                f"action logits), got {v!r}"
            )
        object.__setattr__(self, "sharpen", float(v))
        if not isinstance(self.obstruction_lead, bool):
            raise ValueError(
                f"pretrain obstruction_lead must be true or false, got {self.obstruction_lead!r}"
            )
        fraction = check_obstructed_fraction(
            "pretrain obstructed_fraction", self.obstructed_fraction
        )
        object.__setattr__(self, "obstructed_fraction", fraction)
        if self.episodes + self.obstructed_episodes > MAX_EPISODES:
            raise ValueError(
                f"pretrain episodes plus obstructed episodes must be at most {MAX_EPISODES}, got "
                f"{self.episodes} + {self.obstructed_episodes}"
            )

    @property
    def obstructed_episodes(self) -> int:
        """The extra runs with a certain reaction obstruction: ``obstructed_fraction`` of
        ``episodes``, rounded."""
        return round(self.obstructed_fraction * self.episodes)

    @property
    def enabled(self) -> bool:
        """Whether a warm start runs."""
        return self.teacher != "none"

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        d = asdict(self)
        d["overshoot"] = list(self.overshoot)
        return d

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PretrainConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise ValueError."""
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown pretrain settings {unknown}; known: {sorted(known)}")
        data = dict(data)
        if "overshoot" in data:
            data["overshoot"] = tuple(data["overshoot"])
        return cls(**data)


def sensor_dropout(info: dict[str, Any]) -> bool:
    """Whether a channel has dropped out (``info["sensor_fault"]``): a joint whose wear cannot be
    seen, and a fault that a maintenance clears."""
    fault = info.get("sensor_fault")
    return bool(fault) and fault.get("kind") == "dropout"


def failing_soon(
    wear: np.ndarray, rate: np.ndarray, lead_periods: float | np.ndarray, failure_wear: float
) -> bool:
    """Whether a joint, its wear rising at ``rate`` [wear / period], would reach failure
    within ``lead_periods`` periods (one for all joints or one per joint; 0: never asked)."""
    lead = np.broadcast_to(np.asarray(lead_periods, dtype=np.float64), np.shape(wear))
    return bool(np.any((lead > 0.0) & (wear + lead * rate >= failure_wear)))


def obstruction_periods(info: dict[str, Any], period_s: float, n_joints: int) -> np.ndarray:
    """Per joint, the decision periods an active reaction obstruction on it still lasts (0 for
    the others; at most :data:`MAX_LEAD`): until then it keeps wearing the joint, unless a
    maintenance clears it."""
    left = np.zeros(n_joints)
    obstruction = info.get("obstruction") or {}
    if obstruction.get("active") and obstruction.get("kind") == "reaction":
        now_s = float(info["sim_time_s"]) - period_s  # the time the info describes
        j = joint_index(obstruction["joint"])
        left[j] = min(max(float(obstruction["end_s"]) - now_s, 0.0) / period_s, MAX_LEAD)
    return left


#: The stream of a teacher run's overshoot draws: its reset seed, this, and 1 if obstructed.
TEACHER_STREAM = 11


def _teacher_run(
    env: Any,
    config: PretrainConfig,
    seed: int,
    options: dict[str, Any] | None,
    gamma: float,
    reward_scale: float,
) -> dict[str, Any]:
    """One teacher-labelled run in ``env``: per period the observation, the label, the true
    wear (and the read-out's columns and dead channels), and the discounted returns; the
    overshoots come from the run's own stream, seeded by its reset seed."""
    stream = [int(seed), TEACHER_STREAM, int(options is not None)]
    rng = np.random.default_rng(np.random.SeedSequence(stream))
    readout = np.size(getattr(env, "joint_columns", ())) > 0
    failure_wear = float(env.unwrapped.wear.config.failure_threshold)
    period_s = float(env.unwrapped.decision_period)
    rows: dict[str, list[Any]] = {"actions": [], "wear": [], "columns": [], "dead": []}
    obs_rows: dict[str, list[np.ndarray]] = {}
    at = config.threshold + rng.uniform(*config.overshoot)  # drawn per run and maintenance
    recent: list[np.ndarray] = []  # the wear of the last periods since a maintenance
    # with a lead time the labels and the behaviour are the lead-aware oracle's: it calls the
    # technician ahead and slows a worn joint while it waits (Oracle.for_env)
    ahead = float(env.unwrapped.maintenance_config.lead_time_s) > 0.0
    labeller = Oracle.for_env(config.threshold, env) if ahead else None
    behaviour = Oracle.for_env(min(at, 1.0), env) if ahead else None

    def teach(obs: dict[str, Any], info: dict[str, Any]) -> int:
        """The teacher's action in one state; records the state and its label."""
        nonlocal at, recent
        stopped = float(obs["maintenance"][0]) > 0.0
        health = np.asarray(info["health"], dtype=np.float64)
        if recent and np.any(health < recent[-1]):
            recent = []  # a maintenance restored the wear
        recent = [*recent, health][-(RATE_PERIODS + 1) :]
        rate = (recent[-1] - recent[0]) / max(len(recent) - 1, 1)
        wear = float(np.max(health))
        lead = config.lead_periods
        if config.obstruction_lead:
            lead = np.maximum(lead, obstruction_periods(info, period_s, health.size))
        due = (
            wear >= config.threshold
            or sensor_dropout(info)
            or failing_soon(health, rate, lead, failure_wear)
        )
        if ahead:
            label, act = _lead_aware(labeller, behaviour, obs, info, due and not stopped)
        else:
            label = ACTION_MAINTAIN if not stopped and due else ACTION_NOMINAL
            act = ACTION_MAINTAIN if not stopped and wear >= at else ACTION_NOMINAL
        if act == ACTION_MAINTAIN:
            at = config.threshold + rng.uniform(*config.overshoot)
            if behaviour is not None:
                behaviour.threshold = min(at, 1.0)
        for key, value in obs.items():
            obs_rows.setdefault(key, []).append(np.asarray(value, dtype=np.float32))
        rows["actions"].append(label)
        rows["wear"].append(np.asarray(info["health"], dtype=np.float32))
        if readout:
            rows["columns"].append(np.array(env.joint_columns))
            rows["dead"].append(np.array(env.dead_channels))
        return act

    rewards = [step.reward * reward_scale for step in play(env, teach, seed, options)]
    g, back = 0.0, []
    for r in reversed(rewards):
        g = r + gamma * g
        back.append(g)
    return {"obs": obs_rows, "returns": list(reversed(back)), **rows}


def _lead_aware(
    labeller: Oracle, behaviour: Oracle, obs: dict[str, Any], info: dict[str, Any], due: bool
) -> tuple[int, int]:
    """The label and the action of one state under a maintenance lead time: the label is the
    lead-aware oracle's at the teacher's threshold ("maintain" also wherever ``due``, while no
    call is pending), the action the same oracle's at the overshooting threshold."""
    pending = float(info.get("maintenance_call_s", 0.0)) > 0.0
    label = labeller.act(obs, info)
    if due and not pending:
        label = ACTION_MAINTAIN
    act = behaviour.act(obs, info)
    labeller.ran(act)
    return label, act


def _teacher_run_in_worker(
    make_env: Callable[[], Any],
    config: PretrainConfig,
    seed: int,
    options: dict[str, Any] | None,
    gamma: float,
    reward_scale: float,
) -> dict[str, Any]:
    """:func:`_teacher_run` in an environment of ``make_env`` built for it (a worker's)."""
    env = make_env()
    try:
        return _teacher_run(env, config, seed, options, gamma, reward_scale)
    finally:
        env.close()


def collect(
    env: Any,
    config: PretrainConfig,
    seeds: list[int],
    gamma: float,
    reward_scale: float,
    progress: bool = False,
    obstructed_seeds: Sequence[int] = (),
    *,
    make_env: Callable[[], Any] | None = None,
    executor: Any = None,
) -> dict[str, Any]:
    """Teacher-labelled runs in ``env`` (the agent's observation stack), one per seed of
    ``seeds`` and then one per seed of ``obstructed_seeds`` with a
    :func:`~scara_gym.faults.obstruction.forced_obstruction`:
    observations stacked per key, the teacher's actions, the discounted returns of the scaled
    rewards, the true per-joint wear that came with each observation (``wear``, for
    calibration only) and, where the features have a wear read-out
    (:class:`agents.engineered_features.PolicyFeatures` ``joint_columns``), its columns
    (``columns``, (periods, joints, n)) and which joints' channels read dead (``dead``, (periods,
    joints)).

    With ``make_env`` (a picklable function that builds the same stack), the runs go to
    ``executor`` (else the one :func:`agents.executors.active` set, else this process); each
    run draws from a stream of its own, so the runs are the same on any executor."""
    from tqdm.auto import tqdm

    runs = [(int(s), None) for s in seeds]
    runs += [(int(s), forced_obstruction(env, int(s))) for s in obstructed_seeds]
    limit = getattr(env.spec, "max_episode_steps", None) or 600
    done: list[dict[str, Any] | None] = [None] * len(runs)
    bar = tqdm(total=len(runs) * limit, unit="step", desc="teacher runs", disable=not progress)
    with bar:
        if make_env is None:
            for i, (seed, options) in enumerate(runs):
                done[i] = _teacher_run(env, config, seed, options, gamma, reward_scale)
                bar.update(limit)
        else:
            from agents.executors import LocalExecutor, current

            runner = executor or current() or LocalExecutor(1)
            calls = [(make_env, config, s, o, gamma, reward_scale) for s, o in runs]
            for i, run in runner.run(_teacher_run_in_worker, calls):
                done[i] = run
                bar.update(limit)
    keys = list(done[0]["obs"]) if done else []
    readout = bool(done and done[0]["columns"])
    return {
        "obs": {k: np.stack([row for run in done for row in run["obs"][k]]) for k in keys},
        "actions": np.asarray([a for run in done for a in run["actions"]], dtype=np.int64),
        "returns": np.asarray([g for run in done for g in run["returns"]], dtype=np.float32),
        "wear": np.stack([w for run in done for w in run["wear"]]),
        **(
            {
                "columns": np.stack([c for run in done for c in run["columns"]]),
                "dead": np.stack([d for run in done for d in run["dead"]]),
            }
            if readout
            else {}
        ),
    }


def relabel_unseen(
    actions: np.ndarray, features: dict[str, np.ndarray], unseen: np.ndarray
) -> np.ndarray:
    """The teacher's labels (periods,) with "maintain" wherever a joint is ``unseen``
    (periods, joints) and the robot is not stopped (``features["maintenance"]``)."""
    stopped = np.asarray(features["maintenance"])[:, 0] > 0.0
    return np.where(np.any(unseen, axis=1) & ~stopped, ACTION_MAINTAIN, actions)


def clone(
    model: Any, data: dict[str, Any], config: PretrainConfig, seed: int = 0
) -> dict[str, Any]:
    """Fit the SB3 policy (and its value function) to the teacher's data, then sharpen its
    action logits by ``config.sharpen``; returns the fit's losses on all of it and the policy's
    agreement with the teacher per action."""
    import torch

    policy = model.policy
    policy.set_training_mode(True)
    gen = torch.Generator().manual_seed(seed)
    n = data["actions"].shape[0]
    obs = {k: torch.as_tensor(v) for k, v in data["obs"].items()}
    actions = torch.as_tensor(data["actions"])
    returns = torch.as_tensor(data["returns"])
    counts = np.bincount(data["actions"], minlength=3).astype(np.float64)
    present = counts > 0
    freq = counts / counts.sum()
    weights = np.where(present, np.maximum(freq, 1e-12) ** -config.class_weight_power, 0.0)
    weights = weights / (weights * freq).sum()  # the mean weight over the samples is 1
    class_weight = torch.as_tensor(weights, dtype=torch.float32)
    optimizer = torch.optim.Adam(policy.parameters(), lr=config.learning_rate)

    def losses(batch: dict[str, Any], b: Any) -> tuple[Any, Any, Any]:
        logits = policy.get_distribution(batch).distribution.logits
        ce = torch.nn.functional.cross_entropy(logits, actions[b], weight=class_weight)
        values = policy.predict_values(batch).flatten()
        return logits, ce, torch.nn.functional.mse_loss(values, returns[b])

    for _ in range(config.epochs):
        perm = torch.randperm(n, generator=gen)
        for i in range(0, n, config.batch_size):
            b = perm[i : i + config.batch_size]
            _, ce, vf = losses({k: v[b] for k, v in obs.items()}, b)
            loss = ce + config.value_weight * vf
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(policy.parameters(), 1.0)
            optimizer.step()
    policy.set_training_mode(False)
    with torch.no_grad():
        logits, ce, vf = losses(obs, slice(None))
        pred = logits.argmax(dim=1).numpy()
        policy.action_net.weight.mul_(config.sharpen)  # after the report: it scores the fit
        policy.action_net.bias.mul_(config.sharpen)
    agree = {
        name: float(np.mean(pred[data["actions"] == a] == a))
        if np.any(data["actions"] == a)
        else math.nan
        for a, name in ((ACTION_NOMINAL, "nominal"), (ACTION_MAINTAIN, "maintain"))
    }
    return {
        "cross_entropy": float(ce),
        "value_mse": float(vf),
        "samples": int(n),
        "maintain_share": float(np.mean(data["actions"] == ACTION_MAINTAIN)),
        "agreement": {k: v for k, v in agree.items() if not math.isnan(v)},
    }


__all__ = [
    "TEACHERS",
    "PretrainConfig",
    "clone",
    "MAX_EPISODES",
    "MAX_LEAD",
    "MAX_SHARPEN",
    "RATE_PERIODS",
    "collect",
    "failing_soon",
    "relabel_unseen",
    "sensor_dropout",
]
