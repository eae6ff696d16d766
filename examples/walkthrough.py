"""The whole chain in a few lines: environment, health estimator wrapper, trained agent,
evaluation, recording. Runs on the files ``scara-pdm demo`` (``make demo``) writes under
``runs/demo``.

    python examples/walkthrough.py [--run runs/demo] [--episodes 3] [--out episode.rrd]
"""

from __future__ import annotations

import argparse
from pathlib import Path


def main(run: Path, episodes: int, out: Path) -> None:
    """Walk through the chain on a finished pipeline run's estimator and agent files."""
    health = run / "estimator" / "best-health.safetensors"
    agent_file = run / "agents" / "ppo_estimator" / "best.zip"
    for path in (health, agent_file):
        if not path.is_file():
            raise SystemExit(f"{path} not found: run `make demo` first (or pass --run)")
    # --8<-- [start:walkthrough]
    import gymnasium as gym

    import scara_gym  # noqa: F401  (registers ScaraCurrent-v0)
    from agents.agent_io import load_policy
    from agents.evaluation import evaluate, mean_return
    from agents.seeds import HELD_OUT
    from predictors.health import HealthObservation
    from scara_gym.recording import RerunRecorder

    # a new robot of the class per episode, sensed as the demo's agent was trained: dq currents
    # and the commanded motion, which the health estimator reads
    env = gym.make("ScaraCurrent-v0", randomize=True, sensor_mode="dq", command_observation=True)
    wrapped = HealthObservation(env, health)
    obs, info = wrapped.reset(seed=0)
    obs, reward, terminated, truncated, info = wrapped.step(0)  # truth: info["health"]
    print("estimated wear", obs["wear"], "RUL [s]", obs["rul_s"])  # and its 90 % interval
    agent = load_policy(agent_file, env)  # the agent builds its own observation stack
    stats = evaluate(env, agent, seeds=range(HELD_OUT, HELD_OUT + episodes))
    print(f"mean return {mean_return(stats):.1f}, failures {sum(s.failed for s in stats)}")
    with RerunRecorder(env, out) as recorder:  # then: rerun episode.rrd
        evaluate(recorder, agent, seeds=[HELD_OUT])
    # --8<-- [end:walkthrough]
    print(f"recorded {out}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, default=Path("runs/demo"))
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path("episode.rrd"))
    args = parser.parse_args()
    main(args.run, args.episodes, args.out)
