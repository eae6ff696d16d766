"""The whole chain in a few lines: environment, estimator wrapper, trained agent, evaluation,
recording. Runs on the files ``scara-pdm demo`` (``make demo``) writes under ``runs/demo``.

    python examples/walkthrough.py [--run runs/demo] [--episodes 3] [--out episode.rrd]
"""

from __future__ import annotations

import argparse
from pathlib import Path


def main(run: Path, episodes: int, out: Path) -> None:
    """Walk through the chain on a finished pipeline run's estimator and agent files."""
    classifier = run / "estimator" / "best-lstm-classification.safetensors"
    agent_file = run / "agents" / "ppo_estimator" / "best.zip"
    for path in (classifier, agent_file):
        if not path.is_file():
            raise SystemExit(f"{path} not found: run `make demo` first (or pass --run)")
    # --8<-- [start:walkthrough]
    import gymnasium as gym

    import scara_gym  # noqa: F401  (registers ScaraCurrent-v0)
    from agents.agent_io import load_policy
    from agents.evaluation import evaluate, mean_return
    from agents.seeds import HELD_OUT
    from predictors.wrappers import EstimatorObservation
    from scara_gym.recording import RerunRecorder

    # a new robot of the class per episode; the stop at the flag, as the demo's agent was trained
    env = gym.make("ScaraCurrent-v0", randomize=True, maintenance={"lead_time_s": 0.0})
    wrapped = EstimatorObservation(env, classifier=classifier)
    obs, info = wrapped.reset(seed=0)  # obs["currents"]: (240, 4) A, obs["state_probs"]
    obs, reward, terminated, truncated, info = wrapped.step(0)  # truth: info["health"]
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
