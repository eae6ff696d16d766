"""Throughput of ScaraCurrent-v0 in 2 asynchronous workers over 1 (Gymnasium AsyncVectorEnv).

    python benchmarks/vector_scaling.py [--steps 200]

Last line: ``vector_speedup_2: X`` (steps per second of 2 workers over 1 worker; at most 2 on 2 cores).
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np


def throughput(n_envs: int, steps: int) -> float:
    """Environment steps per second summed over ``n_envs`` worker processes."""
    envs = gym.vector.AsyncVectorEnv(
        [lambda: gym.make("scara_gym:ScaraCurrent-v0", randomize=True)] * n_envs
    )
    envs.reset(seed=list(range(n_envs)))
    actions = np.zeros(n_envs, dtype=np.int64)
    for _ in range(5):
        envs.step(actions)
    t0 = time.perf_counter()
    for _ in range(steps):
        envs.step(actions)
    elapsed = time.perf_counter() - t0
    envs.close()
    return n_envs * steps / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    one, two = [], []
    for _ in range(args.repeats):
        one.append(throughput(1, args.steps))
        two.append(throughput(2, args.steps))
    one_s, two_s = float(np.median(one)), float(np.median(two))
    print(f"1 worker:  {one_s:.1f} env steps/s ({one_s:.1f} simulated s per wall s)")
    print(f"2 workers: {two_s:.1f} env steps/s")
    print(f"vector_speedup_2: {two_s / one_s:.2f}")


if __name__ == "__main__":
    main()
