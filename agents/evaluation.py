"""Run policies on ScaraCurrent-v0 episodes and summarise what they earned."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np

from agents.baselines import Policy
from scara_gym.envs.maintenance import ACTION_SLOW
from scara_gym.episodes import play


@dataclass(frozen=True)
class EpisodeStats:
    """One episode's outcome; ``maintenance_wear`` holds, per maintenance the policy called, the
    largest joint wear (0 new .. 1 failed) in the period it was called: how much of a joint's
    life a policy gives away by maintaining early. ``running_periods`` counts the periods the
    robot worked (not stopped for maintenance), ``slow_periods`` those of them at the slow
    speed."""

    seed: int
    episode_return: float
    steps: int
    failed: bool
    failure_reason: str | None
    maintenances: int
    false_alarms: int
    throughput_cycles: float
    downtime_s: float
    maintenance_wear: tuple[float, ...] = ()
    running_periods: int = 0
    slow_periods: int = 0

    @property
    def slow_share(self) -> float:
        """The share of the working periods at the slow speed (0 without one)."""
        return self.slow_periods / self.running_periods if self.running_periods else 0.0

    def as_dict(self) -> dict:
        return asdict(self)


def run_episode(env: gym.Env, policy: Policy, seed: int) -> EpisodeStats:
    """Play one episode of ``policy`` from ``reset(seed=seed)``."""
    policy.reset()
    total, steps, downtime = 0.0, 0, 0.0
    period = env.unwrapped.decision_period
    wear_at: list[float] = []
    running = slow = 0
    for step in play(env, policy.act, seed):
        if int(step.next_info["maintenances"]) > int(step.info["maintenances"]):
            wear_at.append(float(np.max(step.info["health"])))
        total += step.reward
        steps += 1
        if step.next_info["state"] == "maintenance":
            downtime += period
        if float(step.next_obs["speed"][0]) > 0.0:
            running += 1
            slow += int(step.action) == ACTION_SLOW
    info = step.next_info
    return EpisodeStats(
        seed=seed,
        episode_return=float(total),
        steps=steps,
        failed=info["failure_reason"] is not None,
        failure_reason=info["failure_reason"],
        maintenances=int(info["maintenances"]),
        false_alarms=int(info["false_alarms"]),
        throughput_cycles=float(info["cycles_done"]),
        downtime_s=downtime,
        maintenance_wear=tuple(wear_at),
        running_periods=running,
        slow_periods=slow,
    )


def evaluate(env: gym.Env, policy: Policy, seeds: Iterable[int]) -> list[EpisodeStats]:
    """``policy`` on each seed."""
    return [run_episode(env, policy, int(s)) for s in seeds]


def mean_return(stats: list[EpisodeStats]) -> float:
    return float(np.mean([s.episode_return for s in stats]))
