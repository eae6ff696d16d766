"""Compile the step's Numba kernels into their on-disk cache: ``python -m scara_gym.envs.compile_kernels``.

A new process loads the cached kernels in about a second; without the cache the first step of
each sensor mode compiles them (about 20 s on a 2-core machine). ``make`` runs this once after
installing; a kernel whose source changed later is compiled again on first use.
"""

from __future__ import annotations

import time

from scara_gym.envs.scara_current import ScaraCurrentEnv
from scara_gym.sensors.current_sensor import SENSOR_MODES


def compile_kernels() -> float:
    """Step one period of every sensor mode, with and without ``randomize``; returns the wall
    time [s] it took."""
    start = time.perf_counter()
    for mode in SENSOR_MODES:
        for randomize in (False, True):
            env = ScaraCurrentEnv(sensor_mode=mode, randomize=randomize)
            env.reset(seed=0)
            env.step(0)
            env.close()
    return time.perf_counter() - start


if __name__ == "__main__":
    print(f"scara_gym: the step's kernels are compiled and cached ({compile_kernels():.1f} s)")
