"""Record ScaraCurrent-v0 episodes for the Rerun viewer: a baseline, and a trained agent if given.

    python examples/record_episode.py                       # the fixed-interval baseline
    python examples/record_episode.py --model agent.zip     # ... and a trained agent

Each episode goes to ``<out-dir>/<policy>_seed<S>.rrd``; open it with ``rerun FILE`` (or
``scara-pdm replay FILE``). Needs the ``rerun`` extra: ``pip install 'scara-pdm[rerun]'``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym

import scara_gym  # noqa: F401  (registers ScaraCurrent-v0)
from agents.evaluation import run_episode
from agents.policies import resolve_policy
from predictors.filters import anti_pulse_average
from scara_gym.recording import RerunRecorder


def record(policy_spec: str, seed: int, out_dir: Path, max_steps: int, stem: str) -> Path:
    """One episode of ``policy_spec`` recorded to ``out_dir``; returns the file."""
    env = gym.make("ScaraCurrent-v0", max_episode_steps=max_steps)
    try:
        policy = resolve_policy(policy_spec, env)
    except ValueError:
        env.close()
        raise
    path = out_dir / f"{stem}_seed{seed}.rrd"
    with RerunRecorder(
        env, path, recording_name=f"{policy.name} seed {seed}", current_filter=anti_pulse_average
    ) as recorder:
        stats = run_episode(recorder, policy, seed)
    outcome = f"failed ({stats.failure_reason})" if stats.failed else "no failure"
    print(
        f"{policy.name}: {stats.steps} steps, return {stats.episode_return:.1f}, {outcome}, "
        f"{stats.maintenances} maintenance(s) -> {path}"
    )
    return path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--policy", default="fixed_interval", help="the baseline (default fixed_interval)"
    )
    parser.add_argument(
        "--model", default=None, help="a trained agent's file (Stable-Baselines3 .zip)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--max-steps", type=int, default=300, help="episode length limit (default 300)"
    )
    parser.add_argument("--out-dir", type=Path, default=Path("recordings"))
    args = parser.parse_args()

    paths = [
        record(args.policy, args.seed, args.out_dir, args.max_steps, args.policy.split(":")[0])
    ]
    failed = None
    if args.model is not None:
        try:
            paths.append(
                record(args.model, args.seed, args.out_dir, args.max_steps, Path(args.model).stem)
            )
        except ValueError as err:
            failed = f"the trained agent was not recorded: {err}"
    print("open with:")
    for path in paths:
        print(f"  rerun {path}        (or: scara-pdm replay {path})")
    if failed:
        raise SystemExit(failed)


if __name__ == "__main__":
    main()
