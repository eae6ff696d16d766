"""Cost of a ScaraCurrent-v0 step recorded to a Rerun .rrd file against the bare step.

One run, one core (Rerun's encoder and file writer threads share it, so their work counts):
for each sensor mode a bare environment and a recorded one (same seed, same actions) step
blocks of ``--block`` steps in turn, alternating which goes first (the machines are noisy). A
recorded block ends with ``flush()``, so every row it logged is written before its clock stops.
The figures are medians over repetitions.

    python benchmarks/recording_overhead.py [--block 20] [--repeats 9]

Last line: ``recording_overhead: X`` (recorded / bare wall-clock step time, the worse of the
sensor modes; goal X <= 1.5). The CPU-time ratio is printed beside it.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import scara_gym  # noqa: F401  (registers ScaraCurrent-v0)
from predictors.filters import anti_pulse_average
from scara_gym.recording import RerunRecorder

SENSOR_MODES = ("rms", "abc")


def _block(env: gym.Env, steps: int) -> tuple[float, float]:
    """Wall and process-CPU seconds for ``steps`` nominal-speed steps (resetting where an episode ends)."""
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(0)
        if terminated or truncated:
            env.reset()
    if isinstance(env, RerunRecorder):
        env.flush()
    return time.perf_counter() - t0, time.process_time() - c0


def measure(sensor_mode: str, block: int, repeats: int, folder: Path) -> dict[str, float]:
    bare = gym.make("ScaraCurrent-v0", sensor_mode=sensor_mode)
    path = folder / f"overhead_{sensor_mode}.rrd"
    recorded = RerunRecorder(
        gym.make("ScaraCurrent-v0", sensor_mode=sensor_mode),
        path,
        current_filter=anti_pulse_average,
    )
    bare.reset(seed=0)
    recorded.reset(seed=0)
    _block(bare, 5)  # warm-up: first-call imports and allocations
    _block(recorded, 5)
    bare_s, recorded_s = [], []  # (wall, cpu) seconds per step, one pair per block
    for rep in range(repeats):
        order = ((bare, bare_s), (recorded, recorded_s))
        for env, times in order if rep % 2 == 0 else order[::-1]:
            times.append(np.array(_block(env, block)) / block)
    t0 = time.perf_counter()
    recorded.close()
    close_s = time.perf_counter() - t0
    bare.close()
    steps = 5 + block * repeats + 1
    bare_s, recorded_s = np.array(bare_s), np.array(recorded_s)
    return {
        "bare_ms": 1e3 * float(np.median(bare_s[:, 0])),
        "recorded_ms": 1e3 * float(np.median(recorded_s[:, 0])),
        "ratio": float(np.median(recorded_s[:, 0] / bare_s[:, 0])),
        "cpu_ratio": float(np.median(recorded_s[:, 1] / bare_s[:, 1])),
        "close_s": close_s,
        "mb_per_sim_minute": path.stat().st_size / 1e6 / steps * 60.0,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--block", type=int, default=20, help="steps per timed block")
    parser.add_argument("--repeats", type=int, default=9, help="blocks per environment")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    worst = 0.0
    with tempfile.TemporaryDirectory() as folder:
        for mode in SENSOR_MODES:
            r = measure(mode, args.block, args.repeats, Path(folder))
            worst = max(worst, r["ratio"])
            print(f"[sensor mode {mode}]")
            print(f"  bare step:           {r['bare_ms']:.2f} ms")
            print(f"  recorded step:       {r['recorded_ms']:.2f} ms")
            print(f"  ratio:               {r['ratio']:.3f}")
            print(f"  ratio of CPU time:   {r['cpu_ratio']:.3f} (all threads of the process)")
            print(f"  close (finish file): {r['close_s'] * 1e3:.1f} ms")
            print(f"  file size:           {r['mb_per_sim_minute']:.2f} MB per simulated minute")
    print(f"recording_overhead: {worst:.3f}")


if __name__ == "__main__":
    main()
