"""The callbacks of a training run: checkpoints, and validation on the validation seeds that
keeps the best agent as ``best.zip`` (:func:`beats`: a margin over the incumbent, paired by
seed). Every file is written atomically.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents import seeds as seed_blocks
from agents.agent_io import AgentPolicy
from agents.config import AgentConfig
from agents.environments import make_env, validation_workers
from agents.evaluation import evaluate
from agents.executors import LocalExecutor
from agents.policy_specs import PolicySpec, run_specs
from predictors.datasets.atomic import atomic_write


def write_json(path: Path, payload: Any) -> None:
    """``payload`` as indented JSON (no NaN) at ``path``, written atomically."""
    with atomic_write(path) as handle:
        handle.write(json.dumps(payload, indent=2, allow_nan=False).encode())


def training_callbacks(
    config: AgentConfig,
    out: Path,
    save: Callable[[Any, Path], Path],
    policy_for: Callable[[Any, gym.Env], AgentPolicy],
    history: list[dict[str, Any]],
    label: str,
) -> list[Any]:
    """The SB3 callbacks of a run written into ``out``: checkpoints every ``checkpoint_freq``
    steps, and validation every ``eval_freq`` steps (and at the start with a warm start, and at
    the end) on the validation seeds, which keeps the best as ``best.zip`` (:func:`beats` by
    ``selection_margin``) and appends to ``history`` (``validation.json``). ``save`` writes an
    agent file, ``policy_for`` makes the in-process policy of a model."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Checkpoints(BaseCallback):
        """Every ``checkpoint_freq`` steps: ``checkpoints/agent_<steps>.zip`` (atomic)."""

        def __init__(self) -> None:
            super().__init__()
            self.next_at = config.checkpoint_freq

        def _on_step(self) -> bool:
            if config.checkpoint_freq and self.num_timesteps >= self.next_at:
                self.next_at += config.checkpoint_freq
                save(self.model, out / "checkpoints" / f"agent_{self.num_timesteps}.zip")
            return True

    class Validation(BaseCallback):
        """Every ``eval_freq`` steps: the agent on the validation seeds; the best is kept."""

        def __init__(self) -> None:
            super().__init__()
            self.next_at = config.eval_freq
            self.best: np.ndarray | None = None  # best.zip's validation returns, by seed
            self.workers = validation_workers(config)
            self.env = make_env(config.env, config.max_episode_steps) if self.workers == 1 else None
            self.seeds = seed_blocks.seeds(seed_blocks.VALIDATION, config.eval_episodes)

        def _on_training_start(self) -> None:
            if config.eval_freq and config.pretrain.enabled:
                self.validate()  # the warm start competes for best.zip: RL must beat it

        def _on_step(self) -> bool:
            if config.eval_freq and self.num_timesteps >= self.next_at:
                self.next_at += config.eval_freq
                self.validate()
            return True

        def play(self) -> tuple[list[Any], Path | None]:
            """The agent's validation episodes, and the file they played (None in-process)."""
            if self.env is not None:
                return evaluate(self.env, policy_for(self.model, self.env), self.seeds), None
            candidate = save(self.model, out / "validation_candidate.zip")
            spec = PolicySpec(label, "agent", path=str(candidate))
            chunk = math.ceil(len(self.seeds) / self.workers)
            stats = run_specs(  # on this machine: the candidate's file is here
                [spec],
                self.seeds,
                config.env,
                config.max_episode_steps,
                workers=self.workers,
                chunk=chunk,
                progress=False,
                executor=LocalExecutor(self.workers),
            )[0]
            return stats, candidate

        def validate(self) -> float:
            stats, candidate = self.play()
            returns = np.array([s.episode_return for s in stats])
            mean = float(np.mean(returns))
            self.logger.record("validation/mean_return", mean)
            self.logger.record("validation/failures", sum(s.failed for s in stats))
            kept = self.best is None or beats(returns, self.best, config.selection_margin)
            if kept:
                self.best = returns
                if candidate is None:
                    save(self.model, out / "best.zip")
                else:
                    os.replace(candidate, out / "best.zip")
            elif candidate is not None:
                candidate.unlink()
            history.append(
                {
                    "timesteps": int(self.num_timesteps),
                    "mean_return": mean,
                    "failures": int(sum(s.failed for s in stats)),
                    "returns": [float(r) for r in returns],
                    "best": bool(kept),
                }
            )
            write_json(out / "validation.json", {"seeds": self.seeds, "history": history})
            return mean

        def _on_training_end(self) -> None:
            if config.eval_freq and (not history or history[-1]["timesteps"] != self.num_timesteps):
                self.validate()  # the final agent competes for best.zip too
            if self.env is not None:
                self.env.close()

    return [Checkpoints(), Validation()]


def beats(returns: np.ndarray, incumbent: np.ndarray, margin: float) -> bool:
    """Whether ``returns`` beat ``incumbent`` (both by the same seeds) by more than ``margin``
    standard errors of their mean paired difference; with ``margin`` 0, any higher mean."""
    diff = np.asarray(returns, dtype=np.float64) - np.asarray(incumbent, dtype=np.float64)
    mean = float(np.mean(diff))
    if mean <= 0.0:
        return False
    se = float(np.std(diff, ddof=1) / math.sqrt(diff.size)) if diff.size > 1 else 0.0
    return mean > margin * se


__all__ = ["beats", "training_callbacks", "write_json"]
