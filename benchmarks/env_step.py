"""Cost of ScaraCurrent-v0's step against MuJoCo stepping the same model bare.

One run, one core: for each configuration the environment's step and ``mujoco.mj_step`` with
``nstep`` = the step's physics sub-steps are timed side by side, alternating in repetitions,
in CPU time of the calling thread (the machines are noisy; CPU time does not count the time
other processes hold the core); the figures are medians over repetitions. The bare run starts from the
environment's state at the start of each period, so both integrate the same model through the
same stretch of motion.

    python benchmarks/env_step.py [--steps 100] [--repeats 7]

Last line: ``ratio_to_bare_physics: X`` (the worse of the configurations; goal X <= 1.3).
"""

from __future__ import annotations

import argparse
import os
import time

import mujoco
import numpy as np

from scara_gym import ScaraCurrentEnv

CONFIGS = {
    "default (rms, faults on)": {},
    "faults on + randomize": {"randomize": True},
    "abc sensor mode": {"sensor_mode": "abc"},
}


def measure(kwargs: dict, steps: int, repeats: int) -> dict[str, float]:
    env = ScaraCurrentEnv(**kwargs)
    env.reset(seed=0)
    for _ in range(5):
        env.step(0)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(env.model, spec))
    bare = mujoco.MjData(env.model)
    env_times, bare_times = [], []
    for _ in range(repeats):
        env_s = bare_s = 0.0
        for _ in range(steps):
            # the bare run integrates the same period from the same state, holding the command
            mujoco.mj_getState(env.model, env.data, state, spec)
            t0 = time.thread_time()
            _, _, terminated, _, _ = env.step(0)
            env_s += time.thread_time() - t0
            mujoco.mj_setState(env.model, bare, state, spec)
            bare.ctrl[:] = env.data.ctrl
            t0 = time.thread_time()
            mujoco.mj_step(env.model, bare, nstep=env.physics_steps)
            bare_s += time.thread_time() - t0
            if terminated:
                env.reset()
        env_times.append(env_s)
        bare_times.append(bare_s)
    env.close()
    env_s, bare_s = float(np.median(env_times)), float(np.median(bare_times))
    ratios = np.array(env_times) / np.array(bare_times)
    return {
        "env_steps_per_s": steps / env_s,
        "sim_s_per_wall_s": steps * env.decision_period / env_s,
        "bare_periods_per_s": steps / bare_s,
        "physics_substeps_per_step": env.physics_steps,
        "ratio": float(np.median(ratios)),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    worst = 0.0
    for name, kwargs in CONFIGS.items():
        r = measure(kwargs, args.steps, args.repeats)
        worst = max(worst, r["ratio"])
        print(f"[{name}]")
        print(f"  env steps per second:            {r['env_steps_per_s']:.1f}")
        print(f"  simulated seconds per wall second: {r['sim_s_per_wall_s']:.1f}")
        print(
            f"  bare mj_step periods per second:  {r['bare_periods_per_s']:.1f} ({r['physics_substeps_per_step']} sub-steps each)"
        )
        print(f"  ratio to bare physics:            {r['ratio']:.3f}")
    print(f"ratio_to_bare_physics: {worst:.3f}")


if __name__ == "__main__":
    main()
