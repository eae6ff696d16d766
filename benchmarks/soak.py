"""Soak: many steps with random actions, every fault process and randomisation on.

Checks that no observation or reward is NaN or infinite, that MuJoCo raises no instability
warning, and that resident memory stays flat.

    python benchmarks/soak.py [--steps 200000]

Last line: ``soak_ok: true|false``.
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np
import psutil

from scara_gym import MAX_EPISODE_STEPS, ScaraCurrentEnv

MEMORY_GROWTH_LIMIT_MB = 50.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--maintain-probability",
        type=float,
        default=1 / 3,
        help="chance of the maintenance action per step (the other two share the "
        "rest); small values let wear run to failure",
    )
    args = parser.parse_args()
    if not 0.0 <= args.maintain_probability <= 1.0:
        parser.error(f"--maintain-probability must lie in [0, 1], got {args.maintain_probability}")
    p_other = (1.0 - args.maintain_probability) / 2
    action_p = [p_other, p_other, args.maintain_probability]
    process = psutil.Process()
    env = ScaraCurrentEnv(randomize=True)
    rng = np.random.default_rng(args.seed)
    env.reset(seed=args.seed)
    bad_values = episodes = failures = warnings = 0
    baseline_mb = None
    t0 = time.perf_counter()
    steps_in_episode = 0
    for step in range(args.steps):
        obs, reward, terminated, _, info = env.step(int(rng.choice(3, p=action_p)))
        steps_in_episode += 1
        if not (np.all(np.isfinite(obs["currents"])) and np.isfinite(reward)):
            bad_values += 1
        warnings += int(sum(w.number for w in env.data.warning))
        if terminated or steps_in_episode >= MAX_EPISODE_STEPS:
            failures += int(terminated)
            episodes += 1
            steps_in_episode = 0
            env.reset()
        if step == min(2_000, args.steps // 10):
            baseline_mb = process.memory_info().rss / 2**20
        if step and step % 20_000 == 0:
            print(
                f"  {step} steps, {time.perf_counter() - t0:.0f} s, rss {process.memory_info().rss / 2**20:.1f} MB",
                flush=True,
            )
    growth = process.memory_info().rss / 2**20 - (baseline_mb or 0.0)
    env.close()
    ok = bad_values == 0 and warnings == 0 and growth < MEMORY_GROWTH_LIMIT_MB
    print(
        f"steps: {args.steps} in {time.perf_counter() - t0:.0f} s ({episodes} episodes, {failures} failures)"
    )
    print(f"non-finite observations or rewards: {bad_values}")
    print(
        f"MuJoCo warnings: {warnings} ({', '.join(str(mujoco.mjtWarning(i)) for i, w in enumerate(env.data.warning) if w.number) or 'none'})"
    )
    print(
        f"resident memory growth after warm-up: {growth:.1f} MB (limit {MEMORY_GROWTH_LIMIT_MB:.0f} MB)"
    )
    print(f"soak_ok: {str(ok).lower()}")


if __name__ == "__main__":
    main()
