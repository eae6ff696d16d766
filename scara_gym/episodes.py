"""The one episode loop: reset, then step a policy until the episode ends, one transition at a time.

Evaluation, the warm start's teacher runs, the maintenance and study recordings all play
episodes the same way and differ only in what they keep of each step; :func:`play` is that
shared loop, so that a change to how an episode is played reaches all of them at once.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import gymnasium as gym


@dataclass(frozen=True)
class Transition:
    """One step: the observation and ``info`` it acted on, its action, the reward, the
    observation and ``info`` it led to, and whether the episode ended there (``terminated``:
    failure; ``truncated``: time limit)."""

    obs: Any
    info: dict[str, Any]
    action: Any
    reward: float
    next_obs: Any
    next_info: dict[str, Any]
    terminated: bool
    truncated: bool

    @property
    def done(self) -> bool:
        """Whether the episode ended with this step."""
        return self.terminated or self.truncated


def play(
    env: gym.Env,
    act: Callable[[Any, dict[str, Any]], Any],
    seed: int | None,
    options: dict[str, Any] | None = None,
) -> Iterator[Transition]:
    """Reset ``env`` with ``seed`` and ``options``, then step ``act(obs, info)`` until the
    episode is terminated or truncated, yielding each :class:`Transition` after its step.

    The loop is lazy: ``act`` is called for a step only once the caller asks for it, so a
    caller that leaves the loop early (a step cap, enough samples) steps no further."""
    obs, info = env.reset(seed=seed, options=options)
    while True:
        action = act(obs, info)
        next_obs, reward, terminated, truncated, next_info = env.step(action)
        yield Transition(
            obs, info, action, reward, next_obs, next_info, bool(terminated), bool(truncated)
        )
        if terminated or truncated:
            return
        obs, info = next_obs, next_info


__all__ = ["Transition", "play"]
